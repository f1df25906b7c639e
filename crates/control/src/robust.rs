//! The robust fuzzy law of the paper, (4.8) with the bound estimators (4.21)–(4.24), as a
//! registered law (`controller.law = "robust"`, table `[controller.robust]`): its parameters,
//! its FLS (3.1)–(3.5) and (5.6)–(5.8) built from `[controller.robust.fls]`, and its
//! [`LawFamily`] impl. The arithmetic is [`RobustFuzzyLaw`]'s.

use crate::family::{
    control_param_error, gains_from, ControlLaw, LawContext, LawFamily, LawWarning,
};
use crate::{
    validate_nominal_weights, BoundEstimation, ControlError, ControlInput, ControlOutput,
    EstimatorParams, FuzzyApproximator, GridFls, KnownModel, PerJointFls, RobustFuzzyLaw,
};
use alloc::format;
use alloc::vec::Vec;
use fuzzyloop_fls::{FlsError, FuzzyBasis, PerJointBasis, Rule};
use fuzzyloop_params::ParamError;
use nalgebra::{SMatrix, SVector};

/// The bounds of the robust law's adaptation keys (issue 24: every key that sets work in the
/// real-time path is bounded; `gamma1 = 1e300` was accepted and overflowed the estimates).
pub mod bounds {
    /// |gamma1|, gamma2, sigma1, sigma2, rho0, eps0, rho_w, eps_n: adaptation gains and bound
    /// estimates of (4.21)-(4.22); larger ones overflow the estimates.
    pub const ADAPTATION: f64 = 1e6;
    /// delta1, delta2 of (4.19): rho^2/delta1 must stay a finite gain.
    pub const DELTA: (f64, f64) = (1e-9, 1e9);
}

/// Most rules an FLS may have (the compile-time capacity of the controller).
pub const MAX_RULES: usize = 16;

/// How ρ_W and ε_N are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum BoundsKind {
    /// Estimated on line, (4.21)–(4.24).
    Adaptive,
    /// Given as `rho_w`, `eps_n`, (4.9)–(4.10).
    Known,
}

/// The robust law's table `[controller.robust]` (paper.md §5 defaults).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct RobustParams {
    /// Λ per joint [1/s]: s = q̃̇ + Λ q̃ (4.1).
    pub lambda: Vec<f64>,
    /// K per joint [Nm·s/rad]: the −K s term of (4.8).
    pub k: Vec<f64>,
    /// adaptive: ρ̂, ε̂ estimated on line (4.21)–(4.24); known: fixed ρ_W, ε_N in (4.9)–(4.10).
    pub bounds: BoundsKind,
    /// γ1, adaptation gain of ρ̂ in dρ̂/dt = γ1 (‖ξ‖ ‖s‖ − σ1 ρ̂) (4.21) [Nm/rad]; > 0.
    #[cfg_attr(feature = "schema", schemars(range(max = bounds::ADAPTATION)))]
    pub gamma1: f64,
    /// γ2, adaptation gain of ε̂ in dε̂/dt = γ2 (‖s‖ − σ2 ε̂) (4.22) [Nm/rad]; > 0.
    #[cfg_attr(feature = "schema", schemars(range(max = bounds::ADAPTATION)))]
    pub gamma2: f64,
    /// σ1, leakage of ρ̂ (4.21) [rad/(Nm·s)]; > 0. Not the plant's LuGre σ1
    /// (`plant.motor.friction.sigma1`).
    #[cfg_attr(feature = "schema", schemars(range(max = bounds::ADAPTATION)))]
    pub sigma1: f64,
    /// σ2, leakage of ε̂ (4.22) [rad/(Nm·s)]; > 0. Not the plant's LuGre σ2.
    #[cfg_attr(feature = "schema", schemars(range(max = bounds::ADAPTATION)))]
    pub sigma2: f64,
    /// δ1, the boundary layer of u_W = −ρ̂² ‖ξ‖² s / (ρ̂ ‖ξ‖ ‖s‖ + δ1) (4.9)/(4.23)
    /// [Nm·rad/s]. Enters the discrete-time gain bound (`config check` warns).
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::DELTA.0, max = bounds::DELTA.1)))]
    pub delta1: f64,
    /// δ2, the boundary layer of u_ε = −ε̂² s / (ε̂ ‖s‖ + δ2) (4.10)/(4.24) [Nm·rad/s].
    /// Enters the discrete-time gain bound.
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::DELTA.0, max = bounds::DELTA.1)))]
    pub delta2: f64,
    /// ρ̂(0), the initial estimate of the FLS approximation bound ρ_W (4.7) [Nm].
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::ADAPTATION)))]
    pub rho0: f64,
    /// ε̂(0), the initial estimate of the residual bound ε_N (4.6) [Nm].
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::ADAPTATION)))]
    pub eps0: f64,
    /// ρ_W, the known FLS approximation bound (4.7), used by (4.9) when `bounds = "known"`
    /// [Nm].
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::ADAPTATION)))]
    pub rho_w: f64,
    /// ε_N, the known residual bound (4.6), used by (4.10) when `bounds = "known"` [Nm].
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::ADAPTATION)))]
    pub eps_n: f64,
    /// Freeze the bound estimators (4.21)–(4.22) while the plant reports that it did not apply
    /// the previous command (deadline miss, safe state): anti-windup for HIL use. No effect
    /// on a run without misses (and so none on `fuzzyloop sim`).
    pub freeze_adaptation_on_miss: bool,
    /// The FLS.
    pub fls: FlsConfig,
}

impl Default for RobustParams {
    /// [`Gains::default`](crate::Gains), [`EstimatorParams::default`],
    /// [`BoundEstimation::known_defaults`] for one joint (the Sec. V motor).
    fn default() -> Self {
        let g = crate::Gains::<1>::default();
        let e = EstimatorParams::default();
        let (rho_w, eps_n) = match BoundEstimation::known_defaults() {
            BoundEstimation::Known { rho_w, eps_n, .. } => (rho_w, eps_n),
            BoundEstimation::Adaptive(p) => (p.rho0, p.eps0),
        };
        Self {
            lambda: g.lambda.iter().copied().collect(),
            k: g.k.iter().copied().collect(),
            bounds: BoundsKind::Adaptive,
            gamma1: e.gamma1,
            gamma2: e.gamma2,
            sigma1: e.sigma1,
            sigma2: e.sigma2,
            delta1: e.delta1,
            delta2: e.delta2,
            rho0: e.rho0,
            eps0: e.eps0,
            rho_w,
            eps_n,
            freeze_adaptation_on_miss: true,
            fls: FlsConfig::default(),
        }
    }
}

impl RobustParams {
    /// The adaptation gains, bound estimates and δ within [`bounds`] (finite values of the
    /// wrong sign are left to [`EstimatorParams::validate`]'s rules).
    pub fn check_bounds(&self) -> Result<(), ParamError> {
        for (key, v) in [
            ("gamma1", self.gamma1),
            ("gamma2", self.gamma2),
            ("sigma1", self.sigma1),
            ("sigma2", self.sigma2),
            ("rho0", self.rho0),
            ("eps0", self.eps0),
            ("rho_w", self.rho_w),
            ("eps_n", self.eps_n),
        ] {
            if v.is_finite() && libm::fabs(v) > bounds::ADAPTATION {
                return Err(ParamError::new(
                    key,
                    v,
                    format!("must be at most {:e}", bounds::ADAPTATION),
                ));
            }
        }
        for (key, v) in [("delta1", self.delta1), ("delta2", self.delta2)] {
            if v.is_finite() && v > 0.0 && !(bounds::DELTA.0..=bounds::DELTA.1).contains(&v) {
                return Err(ParamError::new(
                    key,
                    v,
                    format!(
                        "must be within [{:e}, {:e}]",
                        bounds::DELTA.0,
                        bounds::DELTA.1
                    ),
                ));
            }
        }
        Ok(())
    }

    /// γ, σ, δ, ρ̂(0), ε̂(0), checked by [`EstimatorParams::validate`].
    pub fn estimator_params(&self) -> Result<EstimatorParams, ParamError> {
        let p = EstimatorParams {
            gamma1: self.gamma1,
            gamma2: self.gamma2,
            sigma1: self.sigma1,
            sigma2: self.sigma2,
            delta1: self.delta1,
            delta2: self.delta2,
            rho0: self.rho0,
            eps0: self.eps0,
        };
        p.validate().map_err(control_param_error)?;
        Ok(p)
    }

    /// The configured [`BoundEstimation`] (`bounds`), checked by its `validate`. Both the
    /// adaptive and the known parameters are checked, whichever `bounds` selects.
    pub fn bound_estimation(&self) -> Result<BoundEstimation, ParamError> {
        let adaptive = BoundEstimation::Adaptive(self.estimator_params()?);
        let known = BoundEstimation::Known {
            rho_w: self.rho_w,
            eps_n: self.eps_n,
            delta1: self.delta1,
            delta2: self.delta2,
        };
        known.validate().map_err(control_param_error)?;
        Ok(match self.bounds {
            BoundsKind::Adaptive => adaptive,
            BoundsKind::Known => known,
        })
    }
}

/// How the FLS's rules cover the joints (docs/arm.md, "FLS structure").
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum FlsStructure {
    /// Every rule is over the whole input vector (3.1–3.5 as written): rule l has one centre
    /// and width per input, W0 one column per rule. For n = 1 the same as `per_joint`.
    #[default]
    Grid,
    /// One rule base per joint on that joint's own input(s): rule l of joint j has centre
    /// `centres[l][j]` (input `velocity`) or (`centres[l][j]`, `centres[l][n + j]`) on
    /// (qⱼ, q̇ⱼ) (input `position_velocity`); W0 row j weighs joint j's rules only (a
    /// block-diagonal W over the concatenated per-joint bases).
    PerJoint,
}

/// What the FLS reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum FlsInput {
    /// x = q̇ (n inputs; the Sec. V example).
    #[default]
    Velocity,
    /// x = (q, q̇): each rule's centre and width lists are [q1 … qn, q̇1 … q̇n] (2n inputs).
    /// Only with `structure = "per_joint"` (a grid over (qⱼ, q̇ⱼ) per joint); a whole-vector
    /// grid over 2n inputs is not offered (2 sets per input would be 4ⁿ rules).
    PositionVelocity,
}

/// The fuzzy logic system (5.6)–(5.8): one Gaussian set per rule and input, the rules over
/// the whole input vector (`structure = "grid"`) or one rule base per joint (`"per_joint"`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct FlsConfig {
    /// grid | per_joint.
    pub structure: FlsStructure,
    /// velocity | position_velocity.
    pub input: FlsInput,
    /// Centres x̄ˡ of the Gaussian memberships (3.2), one list (per input) per rule [rad/s]
    /// (rad for the q inputs of `position_velocity`).
    pub centres: Vec<Vec<f64>>,
    /// Widths σˡ of the Gaussian memberships (3.2), same shape as `centres` [rad/s] (rad for
    /// the q inputs); > 0.
    pub widths: Vec<Vec<f64>>,
    /// W0, one row per joint, one column per rule [Nm].
    pub nominal_weights: Vec<Vec<f64>>,
}

impl Default for FlsConfig {
    /// The rules P, N on q̇ and W0 of `fuzzyloop_control::defaults`.
    fn default() -> Self {
        let rules = crate::defaults::FLS_RULES;
        Self {
            structure: FlsStructure::Grid,
            input: FlsInput::Velocity,
            centres: rules.iter().map(|r| r.centre.to_vec()).collect(),
            widths: rules.iter().map(|r| r.width.to_vec()).collect(),
            nominal_weights: alloc::vec![crate::defaults::NOMINAL_WEIGHTS.to_vec()],
        }
    }
}

impl FlsConfig {
    /// Inputs per rule of a plant with n joints: n (q̇) or 2n (q, q̇).
    pub fn inputs(&self, n: usize) -> usize {
        match self.input {
            FlsInput::Velocity => n,
            FlsInput::PositionVelocity => 2 * n,
        }
    }

    /// Check the whole FLS for n = N, whichever structure it has.
    pub fn check<const N: usize>(&self) -> Result<(), ParamError> {
        match (self.structure, self.input) {
            (FlsStructure::Grid, FlsInput::Velocity) => {
                self.rules::<N>()?;
            }
            (FlsStructure::Grid, FlsInput::PositionVelocity) => {
                return Err(ParamError::new(
                    "fls.input",
                    self.input,
                    "position_velocity needs controller.robust.fls.structure = \"per_joint\" (a grid over (q_j, q̇_j) per joint); a whole-vector grid over 2n inputs is not offered",
                ))
            }
            (FlsStructure::PerJoint, FlsInput::Velocity) => {
                self.per_joint_basis::<N, 1>()?;
            }
            (FlsStructure::PerJoint, FlsInput::PositionVelocity) => {
                self.per_joint_basis::<N, 2>()?;
            }
        }
        self.nominal_weights::<N>()?;
        Ok(())
    }

    /// The per-joint rule bases (`structure = "per_joint"`) with `I` inputs per joint (1 for
    /// `input = "velocity"`, 2 for `"position_velocity"`): rule l of joint j from
    /// `centres[l]`, `widths[l]` at index j (and n + j), each checked by [`Rule::new`]; an
    /// error names the key.
    pub fn per_joint_basis<const N: usize, const I: usize>(
        &self,
    ) -> Result<PerJointBasis<N, I, MAX_RULES>, ParamError> {
        let rules = self.centres.len();
        FuzzyBasis::<I, MAX_RULES>::check_rule_count(rules).map_err(|e| fls_error(e, self, 0))?;
        if I != self.inputs(N) / N {
            return Err(ParamError::new(
                "fls.input",
                self.input,
                format!("this code reads {I} input(s) per joint"),
            ));
        }
        self.check_shape(N * I)?;
        // Placeholders, each replaced below (a basis is never empty).
        let filler = Rule {
            centre: [0.0; I],
            width: [1.0; I],
        };
        let mut joints =
            [FuzzyBasis::<I, MAX_RULES>::new(&[filler]).map_err(|e| fls_error(e, self, 0))?; N];
        for (j, basis) in joints.iter_mut().enumerate() {
            // Input i of joint j is column j (q̇ⱼ, or qⱼ) or n + j (q̇ⱼ) of the rule's lists.
            let col = |i: usize| if I == 1 { j } else { i * N + j };
            let mut rs = [filler; MAX_RULES];
            for (l, r) in rs.iter_mut().take(rules).enumerate() {
                let centre: [f64; I] = core::array::from_fn(|i| self.centres[l][col(i)]);
                let width: [f64; I] = core::array::from_fn(|i| self.widths[l][col(i)]);
                *r = Rule::new(centre, width).map_err(|e| {
                    let e = match e {
                        FlsError::NonPositiveWidth { input, value } => FlsError::NonPositiveWidth {
                            input: col(input),
                            value,
                        },
                        FlsError::NonFiniteCentre { input, value } => FlsError::NonFiniteCentre {
                            input: col(input),
                            value,
                        },
                        e => e,
                    };
                    fls_error(e, self, l)
                })?;
            }
            *basis = FuzzyBasis::new(&rs[..rules]).map_err(|e| fls_error(e, self, 0))?;
        }
        Ok(PerJointBasis::new(joints))
    }

    /// One width list per centre list, each `inputs` long.
    fn check_shape(&self, inputs: usize) -> Result<(), ParamError> {
        let rules = self.centres.len();
        if self.widths.len() != rules {
            return Err(ParamError::new(
                "fls.widths",
                &self.widths,
                format!(
                    "needs one entry per rule: {rules} rules, {} given",
                    self.widths.len()
                ),
            ));
        }
        for l in 0..rules {
            inputs_per_rule(&format!("fls.centres[{l}]"), &self.centres[l], inputs)?;
            inputs_per_rule(&format!("fls.widths[{l}]"), &self.widths[l], inputs)?;
        }
        Ok(())
    }

    /// The rules of `structure = "grid"`, each checked by [`Rule::new`], their number by
    /// [`FuzzyBasis::check_rule_count`] (capacity [`MAX_RULES`]); an error names the key.
    pub fn rules<const N: usize>(&self) -> Result<Vec<Rule<N>>, ParamError> {
        let rules = self.centres.len();
        FuzzyBasis::<N, MAX_RULES>::check_rule_count(rules).map_err(|e| fls_error(e, self, 0))?;
        if self.widths.len() != rules {
            return Err(ParamError::new(
                "fls.widths",
                &self.widths,
                format!(
                    "needs one entry per rule: {rules} rules, {} given",
                    self.widths.len()
                ),
            ));
        }
        let mut out = Vec::with_capacity(rules);
        for l in 0..rules {
            inputs_per_rule(&format!("fls.centres[{l}]"), &self.centres[l], N)?;
            inputs_per_rule(&format!("fls.widths[{l}]"), &self.widths[l], N)?;
            let centre: [f64; N] = core::array::from_fn(|i| self.centres[l][i]);
            let width: [f64; N] = core::array::from_fn(|i| self.widths[l][i]);
            out.push(Rule::new(centre, width).map_err(|e| fls_error(e, self, l))?);
        }
        Ok(out)
    }

    /// W0 with one row per joint and one column per rule (unused columns 0), checked by
    /// `fuzzyloop_control::validate_nominal_weights`; an error names the key.
    pub fn nominal_weights<const N: usize>(
        &self,
    ) -> Result<SMatrix<f64, N, MAX_RULES>, ParamError> {
        let rules = self.centres.len();
        FuzzyBasis::<N, MAX_RULES>::check_rule_count(rules).map_err(|e| fls_error(e, self, 0))?;
        if self.nominal_weights.len() != N {
            return Err(ParamError::new(
                "fls.nominal_weights",
                &self.nominal_weights,
                format!(
                    "needs one row per joint: n = {N}, {} given",
                    self.nominal_weights.len()
                ),
            ));
        }
        let mut w0 = SMatrix::<f64, N, MAX_RULES>::zeros();
        for (j, row) in self.nominal_weights.iter().enumerate() {
            if row.len() != rules {
                return Err(ParamError::new(
                    format!("fls.nominal_weights[{j}]"),
                    row,
                    format!(
                        "needs one weight per rule: {rules} rules, {} given",
                        row.len()
                    ),
                ));
            }
            for (l, w) in row.iter().enumerate() {
                w0[(j, l)] = *w;
            }
        }
        validate_nominal_weights(&w0).map_err(control_param_error)?;
        Ok(w0)
    }
}

/// The shape rule of an FLS rule's centre or width list: one value per input.
fn inputs_per_rule(key: &str, v: &[f64], inputs: usize) -> Result<(), ParamError> {
    if v.len() == inputs {
        Ok(())
    } else {
        Err(ParamError::new(
            key,
            v,
            format!(
                "needs one value per FLS input: {inputs} inputs (controller.robust.fls.input and the plant's n), {} given",
                v.len()
            ),
        ))
    }
}

/// A rejected rule (rule `l` of `f`) or rule count, under its `fls.` key.
fn fls_error(e: FlsError, f: &FlsConfig, l: usize) -> ParamError {
    use fuzzyloop_params::{RULE_FINITE, RULE_POSITIVE};
    match e {
        FlsError::NonPositiveWidth { input, value } => {
            ParamError::new(format!("fls.widths[{l}][{input}]"), value, RULE_POSITIVE)
        }
        FlsError::NonFiniteCentre { input, value } => {
            ParamError::new(format!("fls.centres[{l}][{input}]"), value, RULE_FINITE)
        }
        FlsError::NoRules => ParamError::new(
            "fls.centres",
            &f.centres,
            format!("needs 1 to {MAX_RULES} rules, 0 given"),
        ),
        FlsError::TooManyRules { given, capacity } => ParamError::new(
            "fls.centres",
            &f.centres,
            format!("needs 1 to {capacity} rules, {given} given"),
        ),
    }
}

/// The configured FLS structure (`fls.structure`, `.input`), as an enum so that the law holds
/// it by value (no allocation, no vtable in the loop); the motor's grid path is the Sec. V
/// arithmetic unchanged.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Fls<const N: usize> {
    /// Rules over the whole q̇ vector.
    Grid(GridFls<N, MAX_RULES>),
    /// One rule base per joint on q̇ⱼ.
    PerJoint(PerJointFls<N, 1, MAX_RULES>),
    /// One rule base per joint on (qⱼ, q̇ⱼ).
    PerJointPositionVelocity(PerJointFls<N, 2, MAX_RULES>),
}

impl<const N: usize> Fls<N> {
    /// The FLS the table asks for, for n = N.
    pub fn from_config(f: &FlsConfig) -> Result<Self, ParamError> {
        let w0 = f.nominal_weights::<N>()?;
        Ok(match (f.structure, f.input) {
            (FlsStructure::Grid, _) => {
                // check() refuses a grid over (q, q̇) with its key.
                f.check::<N>()?;
                let basis = FuzzyBasis::new(&f.rules::<N>()?).map_err(|e| fls_error(e, f, 0))?;
                Self::Grid(GridFls::new(basis, w0))
            }
            (FlsStructure::PerJoint, FlsInput::Velocity) => Self::PerJoint(
                PerJointFls::new(f.per_joint_basis::<N, 1>()?, w0).map_err(control_param_error)?,
            ),
            (FlsStructure::PerJoint, FlsInput::PositionVelocity) => Self::PerJointPositionVelocity(
                PerJointFls::new(f.per_joint_basis::<N, 2>()?, w0).map_err(control_param_error)?,
            ),
        })
    }
}

impl<const N: usize> FuzzyApproximator<N> for Fls<N> {
    #[inline]
    fn evaluate(
        &self,
        position: &SVector<f64, N>,
        velocity: &SVector<f64, N>,
    ) -> (SVector<f64, N>, f64) {
        match self {
            Self::Grid(f) => f.evaluate(position, velocity),
            Self::PerJoint(f) => f.evaluate(position, velocity),
            Self::PerJointPositionVelocity(f) => f.evaluate(position, velocity),
        }
    }

    fn validate(&self) -> Result<(), ControlError> {
        match self {
            Self::Grid(f) => f.validate(),
            Self::PerJoint(f) => f.validate(),
            Self::PerJointPositionVelocity(f) => f.validate(),
        }
    }
}

/// The robust law as the controller holds it: [`RobustFuzzyLaw`] with the configured FLS and
/// known model, and its anti-windup setting.
#[derive(Debug, Clone, Copy)]
pub struct RobustLaw<const N: usize, K: KnownModel<N>> {
    law: RobustFuzzyLaw<N, Fls<N>, K>,
    freeze_on_miss: bool,
}

impl<const N: usize, K: KnownModel<N>> core::ops::Deref for RobustLaw<N, K> {
    type Target = RobustFuzzyLaw<N, Fls<N>, K>;
    fn deref(&self) -> &Self::Target {
        &self.law
    }
}

impl<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send> ControlLaw<N>
    for RobustLaw<N, K>
{
    #[inline]
    fn update(&mut self, input: &ControlInput<N>, adapt: bool) -> ControlOutput<N> {
        self.law.update_with(input, adapt)
    }

    fn bound_estimates(&self) -> (f64, f64) {
        self.law.bound_estimates()
    }

    fn freezes_adaptation_on_miss(&self) -> bool {
        self.freeze_on_miss
    }
}

/// The robust fuzzy law (4.8), (4.21)–(4.24): `controller.law = "robust"`.
#[derive(Debug, Clone, Copy)]
pub struct Robust;

impl LawFamily for Robust {
    const NAME: &'static str = "robust";
    const DESCRIPTION: &'static str =
        "the paper's robust fuzzy law (4.8) with adaptive (4.21)-(4.24) or known (4.9)-(4.10) bounds";
    const TITLE: &'static str = "robust fuzzy law (4.8)";
    const LOGS: &'static [&'static str] = &["s", "rho_hat", "eps_hat", "u_w", "u_eps"];
    const USES_KNOWN_MODEL: bool = true;
    type Params = RobustParams;
    type Law<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send + 'static> =
        RobustLaw<N, K>;

    fn validate<const N: usize>(p: &RobustParams) -> Result<(), ParamError> {
        p.check_bounds()?;
        gains_from::<N>(&p.lambda, &p.k)?;
        p.bound_estimation()?;
        p.fls.check::<N>()
    }

    fn build<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send + 'static>(
        p: &RobustParams,
        ctx: LawContext<N, K>,
    ) -> Result<RobustLaw<N, K>, ParamError> {
        let gains = gains_from::<N>(&p.lambda, &p.k)?;
        let fls = Fls::<N>::from_config(&p.fls)?;
        let bounds = p.bound_estimation()?;
        let law = RobustFuzzyLaw::new(gains, fls, bounds, ctx.known, ctx.u_limit, ctx.period)
            .map_err(control_param_error)?;
        Ok(RobustLaw {
            law,
            freeze_on_miss: p.freeze_adaptation_on_miss,
        })
    }

    /// The initial loop gain near s = 0 with the largest possible ‖ξ‖² (paper.md §4: 1 for
    /// rules over the whole input, n for one basis per joint) against 2·m1/Ts.
    fn warnings(p: &RobustParams, dof: usize, m1: f64, period: f64) -> Vec<LawWarning> {
        let (rho, eps) = match p.bounds {
            BoundsKind::Adaptive => (p.rho0, p.eps0),
            BoundsKind::Known => (p.rho_w, p.eps_n),
        };
        let xi_sq_max = match p.fls.structure {
            FlsStructure::Grid => 1.0,
            FlsStructure::PerJoint => dof as f64,
        };
        let kmax = p.k.iter().cloned().fold(0.0, f64::max);
        let gain = kmax + rho * rho * xi_sq_max / p.delta1 + eps * eps / p.delta2;
        let limit = crate::discrete_gain_limit(m1, period);
        if gain > limit {
            // Every key that enters the bound (any of them may be the one just changed).
            let (rho_key, eps_key) = match p.bounds {
                BoundsKind::Adaptive => ("rho0", "eps0"),
                BoundsKind::Known => ("rho_w", "eps_n"),
            };
            alloc::vec![LawWarning {
                keys: ["k", rho_key, eps_key, "delta1", "delta2"]
                    .map(alloc::string::String::from)
                    .to_vec(),
                run_keys: alloc::vec!["timing.period"],
                message: format!(
                    "initial loop gain near s = 0, K + rho^2*max|xi|^2/delta1 + eps^2/delta2 = {gain:.3}, exceeds the discrete-time limit 2*m1/Ts = {limit:.3}: \
                     the loop will chatter and the bound estimates grow; raise delta1/delta2, lower rho0/eps0 (or rho_w/eps_n) or shorten timing.period"
                ),
            }]
        } else {
            Vec::new()
        }
    }
}
