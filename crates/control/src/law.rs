use fuzzyloop_fls::{FuzzyBasis, PerJointBasis, PerJointSystem};
use nalgebra::{SMatrix, SVector};

/// Why a law or one of its parameter sets was rejected. Each variant names the parameter
/// (the field name: `gamma1`, `delta1`, `lambda`, …) and, for per-joint values, the joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlError {
    /// A gain or estimator parameter that must be finite and > 0 was not.
    NotPositive { name: &'static str, value: f64 },
    /// A parameter that must be finite and ≥ 0 was not.
    Negative { name: &'static str, value: f64 },
    /// A per-joint parameter (`lambda`, `k`, `u_limit`, `known_inertia`) that must be finite
    /// and > 0 was not.
    JointNotPositive {
        name: &'static str,
        joint: usize,
        value: f64,
    },
    /// A nominal weight W0 (4.7) was not finite (row `joint`, column `rule`).
    NonFiniteWeight {
        joint: usize,
        rule: usize,
        value: f64,
    },
    /// A per-joint FLS was built with `inputs` inputs per joint; only 1 (q̇ⱼ) and 2
    /// (qⱼ, q̇ⱼ) are defined ([`PerJointFls`]).
    FlsInputs { inputs: usize },
}

impl ControlError {
    /// The parameter it concerns (`"nominal_weights"` for
    /// [`NonFiniteWeight`](Self::NonFiniteWeight)).
    pub fn parameter(&self) -> &'static str {
        match *self {
            Self::NotPositive { name, .. }
            | Self::Negative { name, .. }
            | Self::JointNotPositive { name, .. } => name,
            Self::NonFiniteWeight { .. } => "nominal_weights",
            Self::FlsInputs { .. } => "fls_inputs",
        }
    }

    /// The offending value.
    pub fn value(&self) -> f64 {
        match *self {
            Self::NotPositive { value, .. }
            | Self::Negative { value, .. }
            | Self::JointNotPositive { value, .. }
            | Self::NonFiniteWeight { value, .. } => value,
            Self::FlsInputs { inputs } => inputs as f64,
        }
    }
}

impl core::fmt::Display for ControlError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NotPositive { name, value } => {
                write!(f, "{name} = {value} must be finite and > 0")
            }
            Self::Negative { name, value } => write!(f, "{name} = {value} must be finite and >= 0"),
            Self::JointNotPositive { name, joint, value } => {
                write!(f, "{name}[{joint}] = {value} must be finite and > 0")
            }
            Self::NonFiniteWeight { joint, rule, value } => {
                write!(
                    f,
                    "nominal_weights[{joint}][{rule}] = {value} must be finite"
                )
            }
            Self::FlsInputs { inputs } => write!(
                f,
                "a per-joint FLS reads 1 input (q̇ⱼ) or 2 inputs (qⱼ, q̇ⱼ) per joint, not {inputs}"
            ),
        }
    }
}

impl core::error::Error for ControlError {}

fn positive(name: &'static str, value: f64) -> Result<(), ControlError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ControlError::NotPositive { name, value })
    }
}

fn non_negative(name: &'static str, value: f64) -> Result<(), ControlError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ControlError::Negative { name, value })
    }
}

fn positive_per_joint<const N: usize>(
    name: &'static str,
    values: &SVector<f64, N>,
) -> Result<(), ControlError> {
    for (joint, &value) in values.iter().enumerate() {
        if !(value.is_finite() && value > 0.0) {
            return Err(ControlError::JointNotPositive { name, joint, value });
        }
    }
    Ok(())
}

/// The discrete-time stability limit 2·m1/Ts of the loop gain near s = 0 (paper.md §4), for
/// m1 of m1·I ≤ M(q) [kg·m²] and the period Ts [s]. Above it the sampled loop chatters.
#[inline]
pub fn discrete_gain_limit(inertia_lower_bound: f64, period: f64) -> f64 {
    2.0 * inertia_lower_bound / period
}

/// Check the symmetric output limit of a law: every joint's finite and > 0
/// ([`ControlError::JointNotPositive`] `u_limit`).
pub fn validate_output_limit<const N: usize>(limit: &SVector<f64, N>) -> Result<(), ControlError> {
    positive_per_joint("u_limit", limit)
}

/// Check nominal weights W0 (4.7): every entry finite ([`ControlError::NonFiniteWeight`]).
pub fn validate_nominal_weights<const N: usize, const CAP: usize>(
    weights: &SMatrix<f64, N, CAP>,
) -> Result<(), ControlError> {
    for joint in 0..N {
        for rule in 0..CAP {
            let value = weights[(joint, rule)];
            if !value.is_finite() {
                return Err(ControlError::NonFiniteWeight { joint, rule, value });
            }
        }
    }
    Ok(())
}

/// Diagonal Λ and K of (4.1) and (4.8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains<const N: usize> {
    /// Λ: s = q̃̇ + Λ q̃ (4.1) [1/s].
    pub lambda: SVector<f64, N>,
    /// K: the −K s term of (4.8) [Nm·s/rad].
    pub k: SVector<f64, N>,
}

impl<const N: usize> Gains<N> {
    /// The same Λ and K on every joint.
    pub fn uniform(lambda: f64, k: f64) -> Self {
        Self {
            lambda: SVector::repeat(lambda),
            k: SVector::repeat(k),
        }
    }

    /// Check Λ and K: every joint's finite and > 0 ([`ControlError::JointNotPositive`]).
    pub fn validate(&self) -> Result<(), ControlError> {
        positive_per_joint("lambda", &self.lambda)?;
        positive_per_joint("k", &self.k)
    }
}

impl<const N: usize> Default for Gains<N> {
    /// paper.md §5: Λ = [`defaults::LAMBDA`](crate::defaults::LAMBDA), K =
    /// [`defaults::K`](crate::defaults::K) on every joint.
    fn default() -> Self {
        Self::uniform(crate::defaults::LAMBDA, crate::defaults::K)
    }
}

/// γ, σ, δ and initial values of the bound estimators (4.21)–(4.24).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorParams {
    /// γ1, adaptation gain of ρ̂ (4.21).
    pub gamma1: f64,
    /// γ2, adaptation gain of ε̂ (4.22).
    pub gamma2: f64,
    /// σ1, leakage of ρ̂ (4.21).
    pub sigma1: f64,
    /// σ2, leakage of ε̂ (4.22).
    pub sigma2: f64,
    /// δ1 of u_W (4.23).
    pub delta1: f64,
    /// δ2 of u_ε (4.24).
    pub delta2: f64,
    /// ρ̂(0).
    pub rho0: f64,
    /// ε̂(0).
    pub eps0: f64,
}

impl EstimatorParams {
    /// paper.md §5 defaults: γ = 2, σ = 0.1, δ = 0.1, ρ̂(0) = ε̂(0) = 0.
    pub const fn paper_defaults() -> Self {
        Self {
            gamma1: 2.0,
            gamma2: 2.0,
            sigma1: 0.1,
            sigma2: 0.1,
            delta1: 0.1,
            delta2: 0.1,
            rho0: 0.0,
            eps0: 0.0,
        }
    }

    /// Check every parameter: γ, σ, δ finite and > 0, ρ̂(0), ε̂(0) finite and ≥ 0.
    pub fn validate(&self) -> Result<(), ControlError> {
        positive("gamma1", self.gamma1)?;
        positive("gamma2", self.gamma2)?;
        positive("sigma1", self.sigma1)?;
        positive("sigma2", self.sigma2)?;
        positive("delta1", self.delta1)?;
        positive("delta2", self.delta2)?;
        non_negative("rho0", self.rho0)?;
        non_negative("eps0", self.eps0)
    }
}

impl Default for EstimatorParams {
    /// [`EstimatorParams::paper_defaults`].
    fn default() -> Self {
        Self::paper_defaults()
    }
}

/// How the bounds ρ_W (4.7) and ε_N (4.6) enter the law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BoundEstimation {
    /// Unknown bounds, estimated on line: (4.21)–(4.24).
    Adaptive(EstimatorParams),
    /// Known bounds: (4.9)–(4.10) with fixed ρ_W, ε_N.
    Known {
        /// ρ_W ≥ ‖W* − W0‖.
        rho_w: f64,
        /// ε_N ≥ ‖ε(x)‖.
        eps_n: f64,
        /// δ1 of (4.9).
        delta1: f64,
        /// δ2 of (4.10).
        delta2: f64,
    },
}

impl BoundEstimation {
    /// Known bounds at the paper's defaults: ρ_W = [`defaults::RHO_W`](crate::defaults::RHO_W),
    /// ε_N = [`defaults::EPS_N`](crate::defaults::EPS_N), δ1, δ2 of
    /// [`EstimatorParams::paper_defaults`].
    pub const fn known_defaults() -> Self {
        let p = EstimatorParams::paper_defaults();
        Self::Known {
            rho_w: crate::defaults::RHO_W,
            eps_n: crate::defaults::EPS_N,
            delta1: p.delta1,
            delta2: p.delta2,
        }
    }

    /// Check the parameters: [`EstimatorParams::validate`] for `Adaptive`; ρ_W, ε_N finite and
    /// ≥ 0, δ1, δ2 finite and > 0 for `Known`.
    pub fn validate(&self) -> Result<(), ControlError> {
        match self {
            Self::Adaptive(p) => p.validate(),
            Self::Known {
                rho_w,
                eps_n,
                delta1,
                delta2,
            } => {
                non_negative("rho_w", *rho_w)?;
                non_negative("eps_n", *eps_n)?;
                positive("delta1", *delta1)?;
                positive("delta2", *delta2)
            }
        }
    }

    fn deltas(&self) -> (f64, f64) {
        match self {
            Self::Adaptive(p) => (p.delta1, p.delta2),
            Self::Known { delta1, delta2, .. } => (*delta1, *delta2),
        }
    }

    fn initial(&self) -> (f64, f64) {
        match self {
            Self::Adaptive(p) => (p.rho0, p.eps0),
            Self::Known { rho_w, eps_n, .. } => (*rho_w, *eps_n),
        }
    }
}

/// The part of f(x) (4.4) the controller knows and adds explicitly (paper.md §3): the plant
/// model side of the law. The FLS approximates only the rest.
pub trait KnownModel<const N: usize> {
    /// Known part of f = M q̈_r + C q̇_r + g + F, evaluated at the current state.
    fn known_part(
        &self,
        position: &SVector<f64, N>,
        velocity: &SVector<f64, N>,
        reference_velocity: &SVector<f64, N>,
        reference_acceleration: &SVector<f64, N>,
    ) -> SVector<f64, N>;

    /// m1 of m1·I ≤ M(q), for the discrete-time gain limit 2·m1/Ts (paper.md §4).
    fn inertia_lower_bound(&self) -> f64;

    /// Check the model's parameters (called by the laws' constructors). Default: nothing to
    /// check.
    fn validate(&self) -> Result<(), ControlError> {
        Ok(())
    }
}

/// A known constant diagonal inertia: known part = M q̈_r (the Sec. V example, M = J).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownInertia<const N: usize> {
    /// diag(M) [kg·m²].
    pub inertia: SVector<f64, N>,
}

impl<const N: usize> KnownInertia<N> {
    /// M = diag(inertia).
    pub fn new(inertia: SVector<f64, N>) -> Self {
        Self { inertia }
    }
}

impl<const N: usize> KnownModel<N> for KnownInertia<N> {
    fn known_part(
        &self,
        _q: &SVector<f64, N>,
        _qdot: &SVector<f64, N>,
        _qdot_r: &SVector<f64, N>,
        qddot_r: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        self.inertia.component_mul(qddot_r)
    }

    fn inertia_lower_bound(&self) -> f64 {
        self.inertia.min()
    }

    /// Every diagonal entry finite and > 0 ([`ControlError::JointNotPositive`]
    /// `known_inertia`).
    fn validate(&self) -> Result<(), ControlError> {
        positive_per_joint("known_inertia", &self.inertia)
    }
}

/// No known model (`controller.known_model = "none"`): known part 0, so W0 ξ, −K s and the
/// robust terms carry all of f(x) (4.4). The law still needs m1 of m1·I ≤ M(q) for its
/// gain limit 2·m1/Ts (paper.md §4); with no model it is a number the designer supplies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoKnownModel {
    /// m1 [kg·m²] (finite, > 0).
    pub inertia_lower_bound: f64,
}

impl<const N: usize> KnownModel<N> for NoKnownModel {
    #[inline]
    fn known_part(
        &self,
        _q: &SVector<f64, N>,
        _qdot: &SVector<f64, N>,
        _qdot_r: &SVector<f64, N>,
        _qddot_r: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        SVector::zeros()
    }

    fn inertia_lower_bound(&self) -> f64 {
        self.inertia_lower_bound
    }

    /// m1 finite and > 0 ([`ControlError::NotPositive`] `inertia_lower_bound`).
    fn validate(&self) -> Result<(), ControlError> {
        positive("inertia_lower_bound", self.inertia_lower_bound)
    }
}

/// The fuzzy part of the law: W0 ξ(x) (3.5) and ‖ξ(x)‖ for the robust term (4.9) and the
/// estimator (4.21), at the measured state. One trait, so that the same law code runs the
/// whole-vector rule grid ([`GridFls`], the Sec. V form) and one rule base per joint
/// ([`PerJointFls`]); both are `Copy` and allocation-free.
pub trait FuzzyApproximator<const N: usize> {
    /// (W0 ξ(x), ‖ξ(x)‖) at (q, q̇).
    fn evaluate(
        &self,
        position: &SVector<f64, N>,
        velocity: &SVector<f64, N>,
    ) -> (SVector<f64, N>, f64);

    /// Check the weights (called by the law's constructor).
    fn validate(&self) -> Result<(), ControlError>;
}

/// Rules over the whole velocity vector, x = q̇ ∈ Rⁿ (3.1–3.5 as written; the Sec. V motor's
/// form, n = 1): ξ ∈ R^CAP, W0 ∈ R^{n×CAP}.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridFls<const N: usize, const CAP: usize> {
    /// The rules on q̇.
    pub basis: FuzzyBasis<N, CAP>,
    /// W0 (4.7): one row per joint, one column per rule.
    pub nominal_weights: SMatrix<f64, N, CAP>,
}

impl<const N: usize, const CAP: usize> GridFls<N, CAP> {
    /// Rules on q̇ with nominal weights W0.
    pub fn new(basis: FuzzyBasis<N, CAP>, nominal_weights: SMatrix<f64, N, CAP>) -> Self {
        Self {
            basis,
            nominal_weights,
        }
    }
}

impl<const N: usize, const CAP: usize> FuzzyApproximator<N> for GridFls<N, CAP> {
    #[inline]
    fn evaluate(
        &self,
        _position: &SVector<f64, N>,
        velocity: &SVector<f64, N>,
    ) -> (SVector<f64, N>, f64) {
        let xi = self.basis.basis(velocity); // (3.4)
                                             // W0 ξ (3.5) and ‖ξ‖ over the rules in use (the same bits as over the capacity).
        (
            self.basis.weigh(&self.nominal_weights, &xi),
            self.basis.norm(&xi),
        )
    }

    fn validate(&self) -> Result<(), ControlError> {
        validate_nominal_weights(&self.nominal_weights)
    }
}

/// One rule base per joint on that joint's own input: xⱼ = q̇ⱼ (`I = 1`, the paper's "P/N per
/// joint") or xⱼ = (qⱼ, q̇ⱼ) (`I = 2`, e.g. a grid over (qⱼ, q̇ⱼ)). The paper's ξ is the
/// concatenation (ξ¹; …; ξⁿ) with a block-diagonal W ([`PerJointBasis`]): joint j's fuzzy term
/// is w0ⱼᵀ ξʲ(xⱼ), and ‖ξ‖² = Σⱼ ‖ξʲ‖².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJointFls<const N: usize, const I: usize, const R: usize> {
    /// The bases and W0 rows (row j = w0ⱼᵀ).
    pub system: PerJointSystem<N, I, R>,
}

impl<const N: usize, const I: usize, const R: usize> PerJointFls<N, I, R> {
    /// Per-joint rule bases with W0 rows; `I` must be 1 or 2 ([`ControlError::FlsInputs`]).
    pub fn new(
        basis: PerJointBasis<N, I, R>,
        nominal_weights: SMatrix<f64, N, R>,
    ) -> Result<Self, ControlError> {
        if !(I == 1 || I == 2) {
            return Err(ControlError::FlsInputs { inputs: I });
        }
        Ok(Self {
            system: PerJointSystem::new(basis, nominal_weights),
        })
    }
}

impl<const N: usize, const I: usize, const R: usize> FuzzyApproximator<N> for PerJointFls<N, I, R> {
    #[inline]
    fn evaluate(
        &self,
        position: &SVector<f64, N>,
        velocity: &SVector<f64, N>,
    ) -> (SVector<f64, N>, f64) {
        // Column j = xⱼ: (q̇ⱼ) for I = 1, (qⱼ, q̇ⱼ) for I = 2 (checked in `new`).
        let inputs = SMatrix::<f64, I, N>::from_fn(|i, j| {
            if I == 1 || i == 1 {
                velocity[j]
            } else {
                position[j]
            }
        });
        self.system.output_and_norm(&inputs)
    }

    fn validate(&self) -> Result<(), ControlError> {
        if !(I == 1 || I == 2) {
            return Err(ControlError::FlsInputs { inputs: I });
        }
        validate_nominal_weights(&self.system.weights)
    }
}

/// q_d, q̇_d, q̈_d of every joint at t_k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesiredJoints<const N: usize> {
    /// q_d
    pub position: SVector<f64, N>,
    /// q̇_d
    pub velocity: SVector<f64, N>,
    /// q̈_d
    pub acceleration: SVector<f64, N>,
}

impl<const N: usize> DesiredJoints<N> {
    /// All zero (regulation to the origin).
    pub fn zeros() -> Self {
        Self {
            position: SVector::zeros(),
            velocity: SVector::zeros(),
            acceleration: SVector::zeros(),
        }
    }
}

/// What a law reads each period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput<const N: usize> {
    /// Measured q_k.
    pub position: SVector<f64, N>,
    /// Measured q̇_k.
    pub velocity: SVector<f64, N>,
    /// Desired trajectory at t_k.
    pub desired: DesiredJoints<N>,
}

/// Tracking errors of (4.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingError<const N: usize> {
    /// q̃ = q − q_d
    pub position_error: SVector<f64, N>,
    /// q̃̇ = q̇ − q̇_d
    pub velocity_error: SVector<f64, N>,
    /// s = q̃̇ + Λ q̃ (the filtered error)
    pub filtered_error: SVector<f64, N>,
    /// q̇_r = q̇_d − Λ q̃
    pub reference_velocity: SVector<f64, N>,
    /// q̈_r = q̈_d − Λ q̃̇
    pub reference_acceleration: SVector<f64, N>,
}

impl<const N: usize> TrackingError<N> {
    /// Eq. (4.1), in the order of paper.md §5 step 2.
    pub fn new(input: &ControlInput<N>, lambda: &SVector<f64, N>) -> Self {
        let d = &input.desired;
        let position_error = input.position - d.position;
        let velocity_error = input.velocity - d.velocity;
        Self {
            position_error,
            velocity_error,
            filtered_error: velocity_error + lambda.component_mul(&position_error),
            reference_velocity: d.velocity - lambda.component_mul(&position_error),
            reference_acceleration: d.acceleration - lambda.component_mul(&velocity_error),
        }
    }
}

/// One step's inside view of the law, for logging and for the stability guard.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diagnostics<const N: usize> {
    /// s (4.1).
    pub filtered_error: SVector<f64, N>,
    /// q̃ (4.1).
    pub position_error: SVector<f64, N>,
    /// ρ̂_k used in this step (before the update of (4.21)).
    pub weight_bound_estimate: f64,
    /// ε̂_k used in this step (before the update of (4.22)).
    pub approximation_bound_estimate: f64,
    /// u_W (4.9/4.23).
    pub robust_weight_term: SVector<f64, N>,
    /// u_ε (4.10/4.24).
    pub robust_approximation_term: SVector<f64, N>,
    /// W0 ξ + u_W + u_ε, "the compensation signal" of Fig. 3.
    pub compensation: SVector<f64, N>,
    /// Command before the output limit.
    pub unsaturated_command: SVector<f64, N>,
    /// Linearised loop gain at s = 0: max_i K_i + ρ̂²‖ξ‖²/δ1 + ε̂²/δ2 (paper.md §4).
    pub effective_gain: f64,
    /// Its discrete-time stability limit 2·m1/Ts (paper.md §4).
    pub gain_limit: f64,
    /// True when some joint hit the output limit.
    pub saturated: bool,
}

impl<const N: usize> Diagnostics<N> {
    /// True when the loop gain near s = 0 is over the discrete-time limit: the loop chatters.
    pub fn over_gain_limit(&self) -> bool {
        self.effective_gain > self.gain_limit
    }
}

/// A law's output for one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput<const N: usize> {
    /// u_k after the output limit, held over the period (ZOH).
    pub command: SVector<f64, N>,
    /// Inside view of the step.
    pub diagnostics: Diagnostics<N>,
}

/// ‖s‖, the same bits as nalgebra's `s.norm()` (√(Σ sᵢ²)): for n = 1 it is |s| without the
/// square root, which is exact — in binary floating point √(s²) rounds back to |s| whenever
/// s² neither overflows nor leaves the normal range (a test holds the two equal) — and takes
/// a square root's latency off the path from s to u (4.8)–(4.10) (issue 25 item 6).
#[inline]
fn euclidean_norm<const N: usize>(s: &SVector<f64, N>) -> f64 {
    if N == 1 {
        let a = libm::fabs(s[0]);
        // 2⁻⁵⁰⁰ ≤ |s| ≤ 2⁵⁰⁰: s² normal and finite.
        if (NORM_SHORTCUT_MIN..=NORM_SHORTCUT_MAX).contains(&a) {
            return a;
        }
    }
    s.norm()
}

/// The range of |s| in which [`euclidean_norm`] takes |s| for √(s²): 2⁻⁵⁰⁰ and 2⁵⁰⁰.
const NORM_SHORTCUT_MIN: f64 = 3.054936363499605e-151;
const NORM_SHORTCUT_MAX: f64 = 3.273390607896142e150;

fn clamp_command<const N: usize>(
    u: &SVector<f64, N>,
    limit: &SVector<f64, N>,
) -> (SVector<f64, N>, bool) {
    let mut out = *u;
    let mut saturated = false;
    for i in 0..N {
        // A NaN command can only come from a NaN input; u = 0 is the safe value.
        let v = if u[i].is_nan() { 0.0 } else { u[i] };
        out[i] = v.clamp(-limit[i], limit[i]);
        saturated |= out[i] != u[i];
    }
    (out, saturated)
}

/// The robust fuzzy law (4.8) with the fuzzy compensation W0 ξ(x) of `F` ([`GridFls`] on q̇
/// as in the Sec. V example, or [`PerJointFls`]), the robust terms u_W, u_ε and, for
/// [`BoundEstimation::Adaptive`], the bound estimators (4.21)–(4.22).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustFuzzyLaw<const N: usize, F: FuzzyApproximator<N>, M: KnownModel<N>> {
    gains: Gains<N>,
    fls: F,
    bounds: BoundEstimation,
    model: M,
    u_limit: SVector<f64, N>,
    period: f64,
    /// max_i K_i of the loop gain (paper.md §4), a constant of the gains: taken once.
    k_max: f64,
    /// 2·m1/Ts ([`discrete_gain_limit`]), a constant of the model and Ts: computed once, not
    /// with a division every period.
    gain_limit: f64,
    /// (1/δ1, 1/δ2) of the loop gain (paper.md §4): products instead of two divisions per
    /// period in [`effective_gain`](Self::effective_gain).
    inverse_deltas: (f64, f64),
    /// ρ̂, estimate of ρ_W ≥ ‖W* − W0‖ (4.7).
    weight_bound_estimate: f64,
    /// ε̂, estimate of ε_N ≥ ‖ε‖ (4.6).
    approximation_bound_estimate: f64,
}

impl<const N: usize, F: FuzzyApproximator<N>, M: KnownModel<N>> RobustFuzzyLaw<N, F, M> {
    /// A law with the FLS `fls` (its nominal weights W0, 4.7), period Ts [s] and symmetric
    /// output limit.
    pub fn new(
        gains: Gains<N>,
        fls: F,
        bounds: BoundEstimation,
        model: M,
        u_limit: SVector<f64, N>,
        period: f64,
    ) -> Result<Self, ControlError> {
        gains.validate()?;
        bounds.validate()?;
        model.validate()?;
        validate_output_limit(&u_limit)?;
        positive("period", period)?;
        fls.validate()?;
        let (rho, eps) = bounds.initial();
        let (d1, d2) = bounds.deltas();
        Ok(Self {
            k_max: gains.k.max(),
            // Capped at f64::MAX: a subnormal δ (valid: finite, > 0) would make 1/δ = ∞, and
            // then 0·∞ = NaN in effective_gain while ρ̂ = ε̂ = 0; capped, 0 stays 0 and a
            // non-zero term still reads as over the limit.
            inverse_deltas: ((1.0 / d1).min(f64::MAX), (1.0 / d2).min(f64::MAX)),
            gain_limit: discrete_gain_limit(model.inertia_lower_bound(), period),
            gains,
            fls,
            bounds,
            model,
            u_limit,
            period,
            weight_bound_estimate: rho,
            approximation_bound_estimate: eps,
        })
    }

    /// Current (ρ̂, ε̂).
    pub fn bound_estimates(&self) -> (f64, f64) {
        (
            self.weight_bound_estimate,
            self.approximation_bound_estimate,
        )
    }

    /// Linearised gain at s = 0 for given ρ̂, ε̂ and ‖ξ‖ (paper.md §4): max K + ρ̂²‖ξ‖²/δ1 +
    /// ε̂²/δ2, the quotients as products with 1/δ1 and 1/δ2 (≤ 1 ulp each; a diagnostic and
    /// the over-gain flag, not the command).
    pub fn effective_gain(&self, rho: f64, eps: f64, xi_norm: f64) -> f64 {
        let (i1, i2) = self.inverse_deltas;
        self.k_max + rho * rho * xi_norm * xi_norm * i1 + eps * eps * i2
    }

    /// The gain limit 2·m1/Ts ([`discrete_gain_limit`]).
    pub fn gain_limit(&self) -> f64 {
        self.gain_limit
    }

    /// One period: u_k from x_k and q_d(t_k) (paper.md §5 steps 2, 3 and 5).
    pub fn update(&mut self, input: &ControlInput<N>) -> ControlOutput<N> {
        self.update_with(input, true)
    }

    /// [`update`](Self::update), with the bound estimators (4.21)–(4.22) frozen when `adapt`
    /// is false. Anti-windup for a hardware-in-the-loop setting: while the plant did not
    /// apply our commands (deadline misses, safe state), the error it shows says nothing
    /// about ρ_W or ε_N, and adapting on it drives the loop gain over 2·m1/Ts.
    pub fn update_with(&mut self, input: &ControlInput<N>, adapt: bool) -> ControlOutput<N> {
        let e = TrackingError::new(input, &self.gains.lambda);
        let s = e.filtered_error;
        // W0 ξ (3.5) and ‖ξ‖ (3.4).
        let (fuzzy, xi_norm) = self.fls.evaluate(&input.position, &input.velocity);
        let s_norm = euclidean_norm(&s);
        let rho = self.weight_bound_estimate;
        let eps = self.approximation_bound_estimate;
        let (delta1, delta2) = self.bounds.deltas();

        // (4.9)/(4.23): u_W = −ρ̂²‖ξ‖² s / (ρ̂‖ξ‖‖s‖ + δ1); δ1 > 0 makes it 0/0-safe.
        let robust_weight_term =
            s * (-(rho * rho * xi_norm * xi_norm) / (rho * xi_norm * s_norm + delta1));
        // (4.10)/(4.24): u_ε = −ε̂² s / (ε̂‖s‖ + δ2).
        let robust_approximation_term = s * (-(eps * eps) / (eps * s_norm + delta2));
        let compensation = fuzzy + robust_weight_term + robust_approximation_term;
        let known = self.model.known_part(
            &input.position,
            &input.velocity,
            &e.reference_velocity,
            &e.reference_acceleration,
        );
        // (4.8): u = [known part of f] + W0 ξ − K s + u_W + u_ε.
        let unsaturated_command = known - self.gains.k.component_mul(&s) + compensation;
        let (command, saturated) = clamp_command(&unsaturated_command, &self.u_limit);

        // (4.21), (4.22), forward Euler over Ts, clamped at 0 (paper.md §5 step 5).
        if let (true, BoundEstimation::Adaptive(p)) = (adapt, &self.bounds) {
            let ts = self.period;
            let next_rho = rho + ts * p.gamma1 * (xi_norm * s_norm - p.sigma1 * rho);
            let next_eps = eps + ts * p.gamma2 * (s_norm - p.sigma2 * eps);
            // NaN (from a NaN input) must not stick in the estimator state.
            self.weight_bound_estimate = if next_rho.is_nan() {
                rho
            } else {
                next_rho.max(0.0)
            };
            self.approximation_bound_estimate = if next_eps.is_nan() {
                eps
            } else {
                next_eps.max(0.0)
            };
        }

        ControlOutput {
            command,
            diagnostics: Diagnostics {
                filtered_error: s,
                position_error: e.position_error,
                weight_bound_estimate: rho,
                approximation_bound_estimate: eps,
                robust_weight_term,
                robust_approximation_term,
                compensation,
                unsaturated_command,
                effective_gain: self.effective_gain(rho, eps, xi_norm),
                gain_limit: self.gain_limit(),
                saturated,
            },
        }
    }
}

/// The baseline without friction compensation, eq. (5.5): u = [known part] − K s
/// (u = J q̈_r − K s for the motor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineLaw<const N: usize, M: KnownModel<N>> {
    gains: Gains<N>,
    model: M,
    u_limit: SVector<f64, N>,
    period: f64,
}

impl<const N: usize, M: KnownModel<N>> BaselineLaw<N, M> {
    /// A baseline law.
    pub fn new(
        gains: Gains<N>,
        model: M,
        u_limit: SVector<f64, N>,
        period: f64,
    ) -> Result<Self, ControlError> {
        gains.validate()?;
        model.validate()?;
        validate_output_limit(&u_limit)?;
        positive("period", period)?;
        Ok(Self {
            gains,
            model,
            u_limit,
            period,
        })
    }

    /// One period (5.5).
    pub fn update(&mut self, input: &ControlInput<N>) -> ControlOutput<N> {
        let e = TrackingError::new(input, &self.gains.lambda);
        let s = e.filtered_error;
        let known = self.model.known_part(
            &input.position,
            &input.velocity,
            &e.reference_velocity,
            &e.reference_acceleration,
        );
        let unsaturated_command = known - self.gains.k.component_mul(&s);
        let (command, saturated) = clamp_command(&unsaturated_command, &self.u_limit);
        ControlOutput {
            command,
            diagnostics: Diagnostics {
                filtered_error: s,
                position_error: e.position_error,
                weight_bound_estimate: 0.0,
                approximation_bound_estimate: 0.0,
                robust_weight_term: SVector::zeros(),
                robust_approximation_term: SVector::zeros(),
                compensation: SVector::zeros(),
                unsaturated_command,
                effective_gain: self.gains.k.max(),
                gain_limit: discrete_gain_limit(self.model.inertia_lower_bound(), self.period),
                saturated,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloop_fls::Rule;
    use proptest::prelude::*;

    fn law(bounds: BoundEstimation) -> RobustFuzzyLaw<1, GridFls<1, 2>, KnownInertia<1>> {
        let basis = FuzzyBasis::new(&[
            Rule::new([0.05], [0.05]).unwrap(),
            Rule::new([-0.05], [0.05]).unwrap(),
        ])
        .unwrap();
        RobustFuzzyLaw::new(
            Gains::uniform(20.0, 0.1),
            GridFls::new(basis, SMatrix::from_row_slice(&[0.1, -0.1])),
            bounds,
            KnownInertia::new(SVector::from([0.0023])),
            SVector::from([5.0]),
            1e-3,
        )
        .unwrap()
    }

    #[test]
    fn a_subnormal_delta_keeps_the_gain_diagnostic_a_number() {
        // δ1 = δ2 = 5e-324 passes validation (finite, > 0), and 1/δ is ∞: at ρ̂ = ε̂ = 0 the
        // gain is max K (as with any δ), not 0·∞ = NaN; with ρ̂ > 0 it reads as huge, over
        // the limit.
        let mut p = EstimatorParams::paper_defaults();
        p.delta1 = 5e-324;
        p.delta2 = 5e-324;
        let l = law(BoundEstimation::Adaptive(p));
        let k_max = law(BoundEstimation::Adaptive(EstimatorParams::paper_defaults()))
            .effective_gain(0.0, 0.0, 1.0);
        assert_eq!(l.effective_gain(0.0, 0.0, 1.0), k_max);
        let g = l.effective_gain(0.5, 0.0, 1.0);
        assert!(g.is_finite() && g > l.gain_limit(), "{g}");
    }

    fn input(q: f64, v: f64, qd: f64, vd: f64, ad: f64) -> ControlInput<1> {
        ControlInput {
            position: SVector::from([q]),
            velocity: SVector::from([v]),
            desired: DesiredJoints {
                position: SVector::from([qd]),
                velocity: SVector::from([vd]),
                acceleration: SVector::from([ad]),
            },
        }
    }

    #[test]
    fn the_norm_of_one_joint_is_its_magnitude_bit_for_bit() {
        assert_eq!(NORM_SHORTCUT_MIN, libm::exp2(-500.0));
        assert_eq!(NORM_SHORTCUT_MAX, libm::exp2(500.0));
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let check = |s: f64| {
            let v = SVector::<f64, 1>::from([s]);
            assert_eq!(
                euclidean_norm(&v).to_bits(),
                v.norm().to_bits(),
                "s = {s:e}"
            );
        };
        for _ in 0..2_000_000 {
            // Every exponent and mantissa (SplitMix64 bits as a double), both signs.
            x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            let s = f64::from_bits(z ^ (z >> 31));
            if s.is_finite() {
                check(s);
            }
            // The range of the paper's run, mantissas dense.
            check(f64::from_bits(0x3f00_0000_0000_0000 | (z >> 12)));
        }
        for s in [
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            1e-160,
            1e160,
            f64::MAX,
            NORM_SHORTCUT_MIN,
            NORM_SHORTCUT_MAX,
        ] {
            check(s);
            check(-s);
        }
        check(f64::NAN);
        check(f64::INFINITY);
    }

    #[test]
    fn hand_computed_step() {
        // Known bounds ρ = 0.5, ε = 0.4, δ = 0.1; q̃ = 0.01, q̃̇ = 0.1 − 0 with q̇ = 0.1.
        let mut l = law(BoundEstimation::Known {
            rho_w: 0.5,
            eps_n: 0.4,
            delta1: 0.1,
            delta2: 0.1,
        });
        let out = l.update(&input(0.01, 0.1, 0.0, 0.0, 1.0));
        let s = 0.1 + 20.0 * 0.01;
        let mp = libm::exp(-((0.1f64 - 0.05) / 0.05).powi(2));
        let mn = libm::exp(-((0.1f64 + 0.05) / 0.05).powi(2));
        let (x1, x2) = (mp / (mp + mn), mn / (mp + mn));
        let xn = libm::sqrt(x1 * x1 + x2 * x2);
        let uw = -0.25 * xn * xn * s / (0.5 * xn * s + 0.1);
        let ue = -0.16 * s / (0.4 * s + 0.1);
        let qddr = 1.0 - 20.0 * 0.1;
        let u = 0.0023 * qddr + 0.1 * x1 - 0.1 * x2 - 0.1 * s + uw + ue;
        assert!(
            (out.command[0] - u).abs() < 1e-14,
            "{} vs {u}",
            out.command[0]
        );
        assert!((out.diagnostics.robust_weight_term[0] - uw).abs() < 1e-15);
        assert!((out.diagnostics.robust_approximation_term[0] - ue).abs() < 1e-15);
        let gain = 0.1 + 0.25 * xn * xn / 0.1 + 0.16 / 0.1;
        assert!((out.diagnostics.effective_gain - gain).abs() < 1e-12);
        assert!((out.diagnostics.gain_limit - 4.6).abs() < 1e-12);
        // Known bounds do not adapt.
        assert_eq!(l.bound_estimates(), (0.5, 0.4));
    }

    #[test]
    fn estimators_follow_forward_euler_and_never_go_negative() {
        let mut l = law(BoundEstimation::Adaptive(EstimatorParams::paper_defaults()));
        let out = l.update(&input(0.01, 0.0, 0.0, 0.0, 0.0));
        assert_eq!(out.diagnostics.weight_bound_estimate, 0.0);
        let s = 0.2;
        let xn = core::f64::consts::FRAC_1_SQRT_2; // ξ = (½, ½) at q̇ = 0
        let (rho, eps) = l.bound_estimates();
        assert!((rho - 1e-3 * 2.0 * xn * s).abs() < 1e-15);
        assert!((eps - 1e-3 * 2.0 * s).abs() < 1e-15);
        // At s = 0 only the leakage acts; it shrinks towards 0 and is clamped there.
        for _ in 0..100_000 {
            l.update(&input(0.0, 0.0, 0.0, 0.0, 0.0));
        }
        let (rho, eps) = l.bound_estimates();
        assert!((0.0..1e-5).contains(&rho) && (0.0..1e-5).contains(&eps));
    }

    #[test]
    fn output_limit_is_applied_and_flagged() {
        let mut l = law(BoundEstimation::Adaptive(EstimatorParams::paper_defaults()));
        let out = l.update(&input(100.0, 0.0, 0.0, 0.0, 0.0));
        assert_eq!(out.command[0], -5.0);
        assert!(out.diagnostics.saturated);
    }

    #[test]
    fn baseline_is_eq_5_5() {
        let mut b = BaselineLaw::new(
            Gains::uniform(20.0, 0.1),
            KnownInertia::new(SVector::from([0.0023])),
            SVector::from([5.0]),
            1e-3,
        )
        .unwrap();
        let out = b.update(&input(0.01, 0.1, 0.0, 0.0, 1.0));
        let u = 0.0023 * (1.0 - 2.0) - 0.1 * 0.3;
        assert!((out.command[0] - u).abs() < 1e-15);
    }

    #[test]
    fn rejects_non_positive_parameters() {
        let mut p = EstimatorParams::paper_defaults();
        p.delta1 = 0.0;
        let basis = FuzzyBasis::<1, 2>::new(&[Rule::new([0.0], [1.0]).unwrap()]).unwrap();
        let r = RobustFuzzyLaw::new(
            Gains::uniform(20.0, 0.1),
            GridFls::new(basis, SMatrix::zeros()),
            BoundEstimation::Adaptive(p),
            KnownInertia::new(SVector::from([1.0])),
            SVector::from([1.0]),
            1e-3,
        );
        assert_eq!(
            r.err(),
            Some(ControlError::NotPositive {
                name: "delta1",
                value: 0.0
            })
        );
        let r = BaselineLaw::new(
            Gains::uniform(-1.0, 0.1),
            KnownInertia::new(SVector::from([1.0])),
            SVector::from([1.0]),
            1e-3,
        );
        assert_eq!(
            r.err(),
            Some(ControlError::JointNotPositive {
                name: "lambda",
                joint: 0,
                value: -1.0
            })
        );
    }

    #[test]
    fn each_parameter_set_validates_itself_naming_the_parameter() {
        assert_eq!(
            EstimatorParams::default(),
            EstimatorParams::paper_defaults()
        );
        assert_eq!(EstimatorParams::default().validate(), Ok(()));
        assert_eq!(Gains::<2>::default().validate(), Ok(()));
        assert_eq!(BoundEstimation::known_defaults().validate(), Ok(()));
        let p = EstimatorParams {
            rho0: -1.0,
            ..Default::default()
        };
        assert_eq!(
            p.validate(),
            Err(ControlError::Negative {
                name: "rho0",
                value: -1.0
            })
        );
        let g = Gains::<2> {
            lambda: SVector::from([20.0, 20.0]),
            k: SVector::from([0.1, f64::NAN]),
        };
        assert!(matches!(
            g.validate(),
            Err(ControlError::JointNotPositive {
                name: "k",
                joint: 1,
                ..
            })
        ));
        assert!(matches!(
            validate_output_limit(&SVector::from([5.0, 0.0])),
            Err(ControlError::JointNotPositive {
                name: "u_limit",
                joint: 1,
                ..
            })
        ));
        assert!(matches!(
            KnownInertia::new(SVector::from([-1.0])).validate(),
            Err(ControlError::JointNotPositive {
                name: "known_inertia",
                joint: 0,
                ..
            })
        ));
        let mut w = SMatrix::<f64, 1, 3>::zeros();
        w[(0, 2)] = f64::INFINITY;
        assert_eq!(
            validate_nominal_weights(&w),
            Err(ControlError::NonFiniteWeight {
                joint: 0,
                rule: 2,
                value: f64::INFINITY
            })
        );
        let known = BoundEstimation::Known {
            rho_w: f64::NAN,
            eps_n: 0.5,
            delta1: 0.1,
            delta2: 0.1,
        };
        assert_eq!(known.validate().unwrap_err().parameter(), "rho_w");
    }

    #[test]
    fn gain_limit_is_two_m1_over_ts() {
        assert_eq!(discrete_gain_limit(0.0023, 1e-3), 2.0 * 0.0023 / 1e-3);
        let l = law(BoundEstimation::known_defaults());
        assert_eq!(l.gain_limit(), discrete_gain_limit(0.0023, 1e-3));
    }

    #[test]
    fn paper_defaults_build_the_paper_law() {
        let basis = FuzzyBasis::<1, 2>::new(&crate::defaults::FLS_RULES).unwrap();
        let w0 = SMatrix::<f64, 1, 2>::from_row_slice(&crate::defaults::NOMINAL_WEIGHTS);
        let l = RobustFuzzyLaw::new(
            Gains::default(),
            GridFls::new(basis, w0),
            BoundEstimation::Adaptive(EstimatorParams::default()),
            KnownInertia::new(SVector::from([0.0023])),
            SVector::from([crate::defaults::U_LIMIT]),
            crate::defaults::PERIOD,
        )
        .unwrap();
        // The same law as the hand-written one of the other tests.
        assert_eq!(
            l,
            law(BoundEstimation::Adaptive(EstimatorParams::paper_defaults()))
        );
    }

    #[test]
    fn per_joint_fls_for_one_joint_is_the_grid_bit_for_bit() {
        // n = 1: the per-joint structure and the grid are the same FLS; the law's outputs
        // must be identical to the last bit (the motor's default path).
        let basis = FuzzyBasis::<1, 2>::new(&crate::defaults::FLS_RULES).unwrap();
        let w0 = SMatrix::<f64, 1, 2>::from_row_slice(&crate::defaults::NOMINAL_WEIGHTS);
        let mut per_joint = RobustFuzzyLaw::new(
            Gains::uniform(20.0, 0.1),
            PerJointFls::new(PerJointBasis::new([basis]), w0).unwrap(),
            BoundEstimation::Adaptive(EstimatorParams::paper_defaults()),
            KnownInertia::new(SVector::from([0.0023])),
            SVector::from([5.0]),
            1e-3,
        )
        .unwrap();
        let mut grid = law(BoundEstimation::Adaptive(EstimatorParams::paper_defaults()));
        for k in 0..200 {
            let t = k as f64 * 1e-3;
            let i = input(0.01 * t, 0.3 * (7.0 * t).sin(), 0.0, 0.1, 1.0);
            assert_eq!(per_joint.update(&i), grid.update(&i), "k = {k}");
        }
    }

    #[test]
    fn per_joint_fls_uses_each_joints_inputs() {
        // I = 2: rule P/N on q̇ⱼ crossed with one set on qⱼ centred at 1: far from q = 1 the
        // output still follows q̇ (a single position set normalises away).
        let r = |c: f64| Rule::new([1.0, c], [0.5, 0.05]).unwrap();
        let b = FuzzyBasis::<2, 2>::new(&[r(0.05), r(-0.05)]).unwrap();
        let f = PerJointFls::<2, 2, 2>::new(
            PerJointBasis::new([b, b]),
            SMatrix::from_row_slice(&[0.1, -0.1, 0.2, -0.2]),
        )
        .unwrap();
        let (y, norm) = f.evaluate(&SVector::from([3.0, -2.0]), &SVector::from([1.0, -1.0]));
        assert!(
            (y[0] - 0.1).abs() < 1e-12 && (y[1] + 0.2).abs() < 1e-12,
            "{y}"
        );
        assert!((norm - core::f64::consts::SQRT_2).abs() < 1e-12);
        assert_eq!(
            PerJointFls::<1, 3, 2>::new(
                PerJointBasis::new([
                    FuzzyBasis::new(&[Rule::new([0.0; 3], [1.0; 3]).unwrap()]).unwrap()
                ]),
                SMatrix::zeros()
            )
            .err(),
            Some(ControlError::FlsInputs { inputs: 3 })
        );
    }

    #[test]
    fn no_known_model_is_zero_with_the_given_m1() {
        let m = NoKnownModel {
            inertia_lower_bound: 0.01,
        };
        let v = SVector::from([1.0, -2.0]);
        assert_eq!(
            KnownModel::<2>::known_part(&m, &v, &v, &v, &v),
            SVector::<f64, 2>::zeros()
        );
        assert_eq!(KnownModel::<2>::inertia_lower_bound(&m), 0.01);
        let bad = NoKnownModel {
            inertia_lower_bound: 0.0,
        };
        assert_eq!(
            KnownModel::<2>::validate(&bad).unwrap_err().parameter(),
            "inertia_lower_bound"
        );
    }

    proptest! {
        /// For any finite input the law returns a finite command inside the limit and finite
        /// diagnostics, and the estimates stay finite and ≥ 0.
        #[test]
        fn never_nan_for_finite_input(q in -1e6f64..1e6, v in -1e6f64..1e6, qd in -1e3f64..1e3,
                                      vd in -1e3f64..1e3, ad in -1e5f64..1e5, rho0 in 0.0f64..1e3, eps0 in 0.0f64..1e3) {
            let mut p = EstimatorParams::paper_defaults();
            p.rho0 = rho0;
            p.eps0 = eps0;
            let mut l = law(BoundEstimation::Adaptive(p));
            for _ in 0..3 {
                let out = l.update(&input(q, v, qd, vd, ad));
                prop_assert!(out.command[0].is_finite() && out.command[0].abs() <= 5.0);
                prop_assert!(out.diagnostics.compensation[0].is_finite());
                prop_assert!(out.diagnostics.effective_gain.is_finite());
                let (r, e) = l.bound_estimates();
                prop_assert!(r.is_finite() && r >= 0.0 && e.is_finite() && e >= 0.0);
            }
        }

        /// The same for a per-joint FLS on (qⱼ, q̇ⱼ), n = 2, with no known model.
        #[test]
        fn per_joint_law_never_nan_for_finite_input(q in -1e6f64..1e6, v in -1e6f64..1e6,
                                                    qd in -1e3f64..1e3, ad in -1e5f64..1e5) {
            let r = |c: f64| Rule::new([0.0, c], [1.0, 0.05]).unwrap();
            let b = FuzzyBasis::<2, 2>::new(&[r(0.05), r(-0.05)]).unwrap();
            let fls = PerJointFls::<2, 2, 2>::new(
                PerJointBasis::new([b, b]),
                SMatrix::from_row_slice(&[0.1, -0.1, 0.1, -0.1]),
            )
            .unwrap();
            let mut l = RobustFuzzyLaw::new(
                Gains::uniform(20.0, 0.1),
                fls,
                BoundEstimation::Adaptive(EstimatorParams::paper_defaults()),
                NoKnownModel { inertia_lower_bound: 0.01 },
                SVector::from([5.0, 5.0]),
                1e-3,
            )
            .unwrap();
            let input = ControlInput {
                position: SVector::from([q, -q]),
                velocity: SVector::from([v, 0.5 * v]),
                desired: DesiredJoints {
                    position: SVector::from([qd, 0.0]),
                    velocity: SVector::zeros(),
                    acceleration: SVector::from([ad, -ad]),
                },
            };
            for _ in 0..3 {
                let out = l.update(&input);
                prop_assert!(out.command.iter().all(|u| u.is_finite() && u.abs() <= 5.0));
                prop_assert!(out.diagnostics.effective_gain.is_finite());
                prop_assert_eq!(out.diagnostics.gain_limit, 20.0);
            }
        }
    }
}
