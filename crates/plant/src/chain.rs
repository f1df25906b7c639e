//! A synthetic 6-joint serial chain (docs/arm.md, "The 6-joint chain"): M q̈ + g(q) + F = u
//! (paper eq. 2.2 with a constant M, so C = 0), LuGre friction per joint, the same guarded RK4
//! substeps as the motor and the arm. It exists to run the law, the engine and the processes
//! at n = 6 and to measure how their cost grows with n; it is not a model of a real robot.
//!
//! - M = D^½ K D^½, D = diag(inertia), K_ij = ρ^|i−j| (the Kac–Murdock–Szegő matrix, symmetric
//!   positive definite for |ρ| < 1): every joint is coupled to every other, the coupling
//!   decaying along the chain. Constant, so Ṁ = 0 and Property 2 holds with C = 0.
//! - g(q) = ∂P/∂q with P = Σᵢ Gᵢ (1 − cos θᵢ), θᵢ = q₁ + … + qᵢ the absolute angle of link i
//!   (the gravity of a planar chain hanging down): gⱼ = Σ_{i ≥ j} Gᵢ sin θᵢ, coupled through
//!   the absolute angles. q = 0 is a stable rest state.

use crate::arm::{joint_frictions, JointFriction, JointFrictionConfig};
use crate::lugre::guarded_rk4;
use crate::{InitialState, NominalSpec, Plant, PlantError, PlantModel, StepReport};
use alloc::vec::Vec;
use fuzzyloop_control::{ControlError, KnownModel};
use fuzzyloop_params::ParamError;
use nalgebra::{SMatrix, SVector};

/// Degrees of freedom of [`SerialChain`].
pub const CHAIN_DOF: usize = 6;
const N: usize = CHAIN_DOF;
/// State size: q, q̇, z per joint.
const S: usize = 3 * N;

type V = SVector<f64, N>;
type M = SMatrix<f64, N, N>;

/// The rigid-body part of the chain: the one home of M, g and the energy, for the plant and
/// for a controller's nominal model ([`ChainDynamics::scaled`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainDynamics {
    /// Diagonal inertias Dᵢ [kg·m²] (> 0), base to tip.
    pub inertia: [f64; N],
    /// ρ of K_ij = ρ^|i−j| (finite, 0 ≤ ρ < 1).
    pub coupling: f64,
    /// Gᵢ [Nm] (≥ 0): the gravity torque amplitude of link i about its own angle θᵢ.
    pub gravity_torque: [f64; N],
}

impl Default for ChainDynamics {
    /// Inertias 0.10 … 0.02 kg·m² from base to tip, ρ = 0.2, G = 3.0 … 0.2 Nm (*chosen*:
    /// m1 = 0.01787 kg·m², a gain limit 2·m1/Ts = 35.7 at 1 ms, of the arm's order).
    fn default() -> Self {
        Self {
            inertia: [0.10, 0.08, 0.06, 0.04, 0.03, 0.02],
            coupling: 0.2,
            gravity_torque: [3.0, 2.0, 1.2, 0.8, 0.4, 0.2],
        }
    }
}

impl ChainDynamics {
    /// Every inertia and gravity amplitude times `factor` (the masses scale; ρ kept): M and g
    /// scale by exactly `factor`. A nominal model "off by e" is `scaled(1.0 + e)`.
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            inertia: self.inertia.map(|v| v * factor),
            gravity_torque: self.gravity_torque.map(|v| v * factor),
            ..*self
        }
    }

    /// Check: inertias finite and > 0 ([`PlantError::JointNotPositive`] `inertia`), gravity
    /// amplitudes finite and ≥ 0 ([`PlantError::Negative`] `gravity_torque` with the joint),
    /// 0 ≤ ρ < 1 ([`PlantError::Negative`] `coupling`; ρ ≥ 1 is reported the same way,
    /// as M would not be positive definite).
    pub fn validate(&self) -> Result<(), PlantError> {
        for (joint, &value) in self.inertia.iter().enumerate() {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::JointNotPositive {
                    name: "inertia",
                    joint,
                    value,
                });
            }
        }
        for (joint, &value) in self.gravity_torque.iter().enumerate() {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PlantError::Negative {
                    name: "gravity_torque",
                    value,
                    joint: Some(joint),
                });
            }
        }
        let rho = self.coupling;
        if !(rho.is_finite() && (0.0..1.0).contains(&rho)) {
            return Err(PlantError::Negative {
                name: "coupling",
                value: rho,
                joint: None,
            });
        }
        for (joint, &value) in self.inertia.iter().enumerate() {
            crate::lugre::in_range("inertia", value, crate::lugre::bounds::INERTIA, Some(joint))?;
        }
        for (joint, &value) in self.gravity_torque.iter().enumerate() {
            crate::lugre::in_range(
                "gravity_torque",
                value,
                (0.0, crate::lugre::bounds::TORQUE),
                Some(joint),
            )?;
        }
        Ok(())
    }

    /// M = D^½ K D^½, K_ij = ρ^|i−j| (constant).
    pub fn mass_matrix(&self) -> M {
        M::from_fn(|i, j| {
            let k = libm::pow(self.coupling, (i as f64 - j as f64).abs());
            k * libm::sqrt(self.inertia[i] * self.inertia[j])
        })
    }

    /// θᵢ = q₁ + … + qᵢ.
    fn absolute_angles(q: &V) -> V {
        let mut theta = V::zeros();
        let mut acc = 0.0;
        for i in 0..N {
            acc += q[i];
            theta[i] = acc;
        }
        theta
    }

    /// g(q) = ∂P/∂q: gⱼ = Σ_{i ≥ j} Gᵢ sin θᵢ.
    pub fn gravity(&self, q: &V) -> V {
        let theta = Self::absolute_angles(q);
        let mut g = V::zeros();
        let mut acc = 0.0;
        for i in (0..N).rev() {
            acc += self.gravity_torque[i] * libm::sin(theta[i]);
            g[i] = acc;
        }
        g
    }

    /// max over q of |gⱼ|: Σ_{i ≥ j} Gᵢ (every link horizontal).
    pub fn gravity_torque_bound(&self) -> [f64; N] {
        let mut b = [0.0; N];
        let mut acc = 0.0;
        for i in (0..N).rev() {
            acc += self.gravity_torque[i];
            b[i] = acc;
        }
        b
    }

    /// E = ½ q̇ᵀ M q̇ + Σᵢ Gᵢ (1 − cos θᵢ) [J].
    pub fn energy(&self, q: &V, qdot: &V) -> f64 {
        let theta = Self::absolute_angles(q);
        let potential: f64 = (0..N)
            .map(|i| self.gravity_torque[i] * (1.0 - libm::cos(theta[i])))
            .sum();
        0.5 * qdot.dot(&(self.mass_matrix() * qdot)) + potential
    }

    /// The known part of f (4.4) for this model: M q̈_r + C q̇_r + g(q) with C = 0.
    pub fn model_torque(&self, q: &V, _qdot: &V, _qdot_r: &V, qddot_r: &V) -> V {
        self.mass_matrix() * qddot_r + self.gravity(q)
    }

    /// m1 = λmin(M) (M is constant: exact up to the eigen-solver's rounding).
    pub fn inertia_lower_bound(&self) -> f64 {
        self.mass_matrix().symmetric_eigenvalues().min()
    }

    /// m2 = λmax(M).
    pub fn inertia_upper_bound(&self) -> f64 {
        self.mass_matrix().symmetric_eigenvalues().max()
    }
}

/// Parameters of the chain plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainParams {
    /// The rigid-body model.
    pub dynamics: ChainDynamics,
    /// Friction per joint.
    pub friction: [JointFriction; N],
    /// x(0) = (q [rad], q̇ [rad/s], z [rad]), 6 each.
    pub initial: [f64; S],
}

impl Default for ChainParams {
    /// [`ChainDynamics::default`], the motor's LuGre at every joint, at rest hanging down.
    fn default() -> Self {
        Self {
            dynamics: ChainDynamics::default(),
            friction: [JointFriction::default(); N],
            initial: [0.0; S],
        }
    }
}

impl ChainParams {
    /// [`ChainDynamics::validate`], each joint's friction (attributed to the joint), the
    /// initial state finite (`q0`, `qdot0`, `z0` with the joint).
    pub fn validate(&self) -> Result<(), PlantError> {
        self.dynamics.validate()?;
        for (joint, f) in self.friction.iter().enumerate() {
            f.validate().map_err(|e| e.at_joint(joint))?;
        }
        for (k, &value) in self.initial.iter().enumerate() {
            if !value.is_finite() {
                return Err(PlantError::NotFinite {
                    name: ["q0", "qdot0", "z0"][k / N],
                    value,
                    joint: Some(k % N),
                });
            }
        }
        crate::lugre::initial_in_range(&self.initial, N)
    }
}

/// The 6-joint chain as a plant. State x = (q₁…q₆, q̇₁…q̇₆, z₁…z₆).
///
/// ```
/// use fuzzyloop_plant::{ChainParams, Plant, SerialChain};
/// use nalgebra::SVector;
/// let mut chain = SerialChain::new(ChainParams::default()).unwrap();
/// // Hanging at rest, no input: it stays.
/// chain.step(&SVector::zeros(), 1e-3, 10, 1000);
/// assert_eq!(chain.state(), [0.0; 18]);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SerialChain {
    params: ChainParams,
    state: [f64; S],
    /// M⁻¹, computed once (M is constant).
    inverse_mass: M,
    m1: f64,
    /// The state-independent part of the stiffness estimate [1/s].
    base_rate: f64,
}

impl SerialChain {
    /// A chain at its initial state.
    pub fn new(params: ChainParams) -> Result<Self, PlantError> {
        params.validate()?;
        let d = &params.dynamics;
        let m1 = d.inertia_lower_bound();
        let inverse_mass = d.mass_matrix().cholesky().map(|c| c.inverse());
        let (Some(inverse_mass), true) = (inverse_mass, m1.is_finite() && m1 > 0.0) else {
            return Err(PlantError::NotPositive {
                name: "inertia_lower_bound",
                value: m1,
            });
        };
        // Gravity "spring": |∂g/∂q| summed is at most Σᵢ (i+1)·Gᵢ ≤ N·ΣG.
        let total_g: f64 = d.gravity_torque.iter().sum();
        let mut base_rate = libm::sqrt(N as f64 * total_g / m1);
        for f in &params.friction {
            let rate = match *f {
                JointFriction::LuGre(ref l) => {
                    (l.sigma1 + l.sigma2) / m1 + libm::sqrt(l.sigma0 / m1)
                }
                JointFriction::ViscousCoulomb { viscous, .. } => viscous / m1,
            };
            base_rate = crate::rk4::max_nan(base_rate, rate);
        }
        Ok(Self {
            params,
            state: params.initial,
            inverse_mass,
            m1,
            base_rate,
        })
    }

    /// The full state (q, q̇, z).
    pub fn state(&self) -> [f64; S] {
        self.state
    }

    /// The parameters.
    pub fn params(&self) -> &ChainParams {
        &self.params
    }

    /// Mechanical energy at the current state [J].
    pub fn energy(&self) -> f64 {
        self.params
            .dynamics
            .energy(&self.position(), &self.velocity())
    }

    /// ẋ = (q̇, M⁻¹(u − g − F), ż).
    #[inline]
    fn derivative(&self, x: &[f64; S], u: &V) -> [f64; S] {
        let q = V::from_fn(|i, _| x[i]);
        let mut tau = V::zeros();
        let mut zdot = [0.0; N];
        for j in 0..N {
            let (zd, f) = self.params.friction[j].rate_and_force(x[2 * N + j], x[N + j]);
            zdot[j] = zd;
            tau[j] = u[j] - f;
        }
        let a = self.inverse_mass * (tau - self.params.dynamics.gravity(&q));
        core::array::from_fn(|k| match k / N {
            0 => x[N + k],
            1 => a[k - N],
            _ => zdot[k - 2 * N],
        })
    }

    fn stiffness_rate(&self) -> f64 {
        let mut rate = self.base_rate;
        for (j, f) in self.params.friction.iter().enumerate() {
            if let JointFriction::LuGre(ref l) = *f {
                rate =
                    crate::rk4::max_nan(rate, l.sigma0 * libm::fabs(self.state[N + j]) / l.coulomb);
            }
        }
        rate
    }
}

impl Plant<N> for SerialChain {
    fn position(&self) -> V {
        V::from_fn(|i, _| self.state[i])
    }
    fn velocity(&self) -> V {
        V::from_fn(|i, _| self.state[N + i])
    }
    fn friction(&self) -> V {
        V::from_fn(|j, _| {
            self.params.friction[j].friction(self.state[2 * N + j], self.state[N + j])
        })
    }
    /// As the arm's step (guarded RK4, substeps raised by the stiffness estimate, capped at
    /// `max_substeps`, faults restore the state).
    fn step(&mut self, u: &V, dt: f64, substeps: u32, max_substeps: u32) -> StepReport {
        let demand = dt * self.stiffness_rate();
        let finite_u = u.iter().all(|v| v.is_finite());
        let mut state = self.state;
        let report = guarded_rk4(
            &mut state,
            finite_u,
            demand,
            dt,
            substeps,
            max_substeps,
            |x| self.derivative(x, u),
        );
        self.state = state;
        report
    }
    fn inertia_lower_bound(&self) -> f64 {
        self.m1
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;

    /// A random vector in [lo, hi)ᴺ for the property tests.
    fn vector(lo: f64, hi: f64) -> impl Strategy<Value = V> {
        proptest::array::uniform::<_, N>(lo..hi).prop_map(V::from)
    }

    #[test]
    fn mass_matrix_is_spd_and_coupled_with_exact_bounds() {
        // Property 1 (M constant, so one q suffices): symmetric, Cholesky succeeds, every
        // eigenvalue in [m1, m2], every off-diagonal entry non-zero (all joints coupled);
        // xᵀMx between m1|x|² and m2|x|² for random x: the next test.
        let d = ChainDynamics::default();
        let m = d.mass_matrix();
        assert_eq!(m, m.transpose());
        assert!(m.cholesky().is_some());
        assert!(m.iter().all(|v| *v > 0.0));
        let (m1, m2) = (d.inertia_lower_bound(), d.inertia_upper_bound());
        assert!(m1 > 0.0 && m1 < m2);
        // The default's m1 (documented in ChainDynamics::default and docs/arm.md).
        assert!((m1 - 0.017865).abs() < 1e-6, "m1 = {m1}");
        // ρ → 1 would be singular; refused.
        let bad = ChainDynamics { coupling: 1.0, ..d };
        assert_eq!(bad.validate().unwrap_err().parameter(), "coupling");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1000))]

        #[test]
        fn the_quadratic_form_of_m_is_within_its_bounds(x in vector(-1.0, 1.0)) {
            // m1|x|² ≤ xᵀMx ≤ m2|x|² (1e-12 relative).
            let d = ChainDynamics::default();
            let m = d.mass_matrix();
            let (m1, m2) = (d.inertia_lower_bound(), d.inertia_upper_bound());
            let e = x.dot(&(m * x));
            let n2 = x.norm_squared();
            prop_assert!(e >= m1 * n2 * (1.0 - 1e-12) && e <= m2 * n2 * (1.0 + 1e-12));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(100))]

        #[test]
        fn gravity_is_the_gradient_of_the_potential(q in vector(-3.0, 3.0)) {
            // g = ∂P/∂q by central differences (ε = 1e-6, tolerance 1e-8 · ΣG).
            let d = ChainDynamics::default();
            let g = d.gravity(&q);
            for j in 0..N {
                let mut qp = q;
                let mut qm = q;
                qp[j] += 1e-6;
                qm[j] -= 1e-6;
                let fd = (d.energy(&qp, &V::zeros()) - d.energy(&qm, &V::zeros())) / 2e-6;
                prop_assert!((fd - g[j]).abs() < 1e-8 * 7.6, "j={j}: {fd} vs {}", g[j]);
            }
        }
    }

    #[test]
    fn energy_is_conserved_without_friction_and_input() {
        // Frictionless, u = 0, 10 s at 1 ms with 10 substeps from a large swing: the relative
        // drift of E stays at rounding level (measured 2.0e-14 on x86-64; asserted 1e-12).
        let mut p = ChainParams {
            friction: [JointFriction::FRICTIONLESS; N],
            ..Default::default()
        };
        for j in 0..N {
            p.initial[j] = 0.4 * (j as f64 + 1.0) * if j % 2 == 0 { 1.0 } else { -1.0 };
            p.initial[N + j] = 0.5;
        }
        let mut c = SerialChain::new(p).unwrap();
        let e0 = c.energy();
        let mut worst: f64 = 0.0;
        for _ in 0..10_000 {
            let r = c.step(&V::zeros(), 1e-3, 10, 1000);
            assert!(!r.fault && !r.budget_hit);
            worst = worst.max(((c.energy() - e0) / e0).abs());
        }
        assert!(e0 > 1.0, "E0 = {e0}");
        std::println!("E0 = {e0} J, relative drift {worst:e}");
        assert!(worst < 1e-12, "relative energy drift {worst}");
    }

    #[test]
    fn rest_bad_input_and_budget() {
        let mut c = SerialChain::new(ChainParams::default()).unwrap();
        for _ in 0..100 {
            c.step(&V::zeros(), 1e-3, 10, 1000);
        }
        assert_eq!(c.state(), [0.0; S]);
        let mut u = V::zeros();
        u[3] = f64::NAN;
        let r = c.step(&u, 1e-3, 10, 1000);
        assert!(r.fault && r.substeps == 0);
        assert_eq!(c.state(), [0.0; S]);
        let mut p = ChainParams::default();
        p.initial[N] = 1e4;
        let mut fast = SerialChain::new(p).unwrap();
        let r = fast.step(&V::zeros(), 1e-3, 10, 1000);
        assert!(r.budget_hit && r.substeps == 1000);
        assert!(fast.state().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn scaled_model_torque_scales_exactly_and_validation_names_joints() {
        let d = ChainDynamics::default();
        let q = V::from_fn(|i, _| 0.1 * i as f64);
        let a = V::from_fn(|i, _| 1.0 - 0.3 * i as f64);
        let t = d.model_torque(&q, &q, &q, &a);
        let t2 = d.scaled(1.2).model_torque(&q, &q, &q, &a);
        assert!((t2 - t * 1.2).norm() < 1e-12 * t.norm());
        let mut p = ChainParams::default();
        p.dynamics.inertia[4] = 0.0;
        let e = p.validate().unwrap_err();
        assert_eq!((e.parameter(), e.joint()), ("inertia", Some(4)));
        let mut p = ChainParams::default();
        p.initial[2 * N + 5] = f64::NAN;
        let e = p.validate().unwrap_err();
        assert_eq!((e.parameter(), e.joint()), ("z0", Some(5)));
    }
}

/// The chain's table `[plant.chain]` (`plant.model = "serial_chain"`). Defaults:
/// [`ChainParams::default`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct ChainConfig {
    /// Diagonal inertias Dᵢ [kg·m²], one per joint.
    pub inertia: Vec<f64>,
    /// ρ of the coupling K_ij = ρ^|i−j| [1] (0 ≤ ρ < 1).
    pub coupling: f64,
    /// Gravity torque amplitudes Gᵢ [Nm], one per joint.
    pub gravity_torque: Vec<f64>,
    /// One friction table per joint.
    pub friction: Vec<JointFrictionConfig>,
}

impl Default for ChainConfig {
    fn default() -> Self {
        let p = ChainParams::default();
        let d = p.dynamics;
        Self {
            inertia: d.inertia.to_vec(),
            coupling: d.coupling,
            gravity_torque: d.gravity_torque.to_vec(),
            friction: p
                .friction
                .iter()
                .map(JointFrictionConfig::from_friction)
                .collect(),
        }
    }
}

impl ChainConfig {
    /// The chain's parameters at x(0), checked by [`ChainParams::validate`]; an error names
    /// the key relative to `[plant]` (`chain.inertia[4]`, `chain.friction[2].stiction`, …).
    pub fn params(&self, initial: &InitialState<N>) -> Result<ChainParams, ParamError> {
        use fuzzyloop_params::per_joint;
        let p = ChainParams {
            dynamics: ChainDynamics {
                inertia: per_joint("chain.inertia", &self.inertia)?,
                coupling: self.coupling,
                gravity_torque: per_joint("chain.gravity_torque", &self.gravity_torque)?,
            },
            friction: joint_frictions("chain.friction", &self.friction)?,
            initial: crate::model::initial_state_array(initial),
        };
        p.validate().map_err(chain_param_error)?;
        Ok(p)
    }
}

/// A chain parameter under its `[plant]` key.
fn chain_param_error(e: PlantError) -> ParamError {
    if let PlantError::Negative {
        name: "coupling",
        value,
        ..
    } = e
    {
        return ParamError::new(
            "chain.coupling",
            value,
            "must be finite, >= 0 and < 1 (M positive definite)",
        );
    }
    crate::model::plant_param_error(e, |name, j| {
        let j = j.unwrap_or(0);
        match name {
            "coupling" => "chain.coupling".into(),
            "inertia_lower_bound" => "chain.inertia".into(),
            name @ ("inertia" | "gravity_torque") => alloc::format!("chain.{name}[{j}]"),
            name => alloc::format!("chain.friction[{j}].{name}"),
        }
    })
}

/// The nominal chain model as the controller's known part, n = 6: M̂ q̈_r + ĝ(q)
/// ([`ChainDynamics::model_torque`]; C = 0), m1 = its `inertia_lower_bound`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalChain {
    /// The nominal parameters (the plant's, scaled by 1 + `controller.model_error`).
    pub dynamics: ChainDynamics,
    /// M̂, computed once (constant).
    mass: SMatrix<f64, N, N>,
    inertia_lower_bound: f64,
}

impl NominalChain {
    /// The known part of the chain with nominal parameters `dynamics`.
    pub fn new(dynamics: ChainDynamics) -> Self {
        Self {
            dynamics,
            mass: dynamics.mass_matrix(),
            inertia_lower_bound: dynamics.inertia_lower_bound(),
        }
    }
}

impl KnownModel<N> for NominalChain {
    /// M̂ q̈_r + ĝ(q): `ChainDynamics::model_torque` with M̂ precomputed (same arithmetic).
    #[inline]
    fn known_part(
        &self,
        q: &SVector<f64, N>,
        _qdot: &SVector<f64, N>,
        _qdot_r: &SVector<f64, N>,
        qddot_r: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        self.mass * qddot_r + self.dynamics.gravity(q)
    }

    fn inertia_lower_bound(&self) -> f64 {
        self.inertia_lower_bound
    }

    fn validate(&self) -> Result<(), ControlError> {
        match self.dynamics.validate() {
            Ok(()) => Ok(()),
            Err(e) => Err(ControlError::NotPositive {
                name: "model_error",
                value: e.value(),
            }),
        }
    }
}

impl PlantModel<N> for SerialChain {
    const NAME: &'static str = "serial_chain";
    const TABLE: &'static str = "chain";
    const DESCRIPTION: &'static str =
        "synthetic 6-joint chain with constant coupled inertia and gravity (docs/arm.md)";
    const STATE: &'static [&'static str] = &["q", "qdot", "z"];
    type Params = ChainConfig;
    type Nominal = NominalChain;

    fn validate(params: &ChainConfig) -> Result<(), ParamError> {
        params.params(&InitialState::at_rest()).map(|_| ())
    }

    fn from_params(params: &ChainConfig, initial: &InitialState<N>) -> Result<Self, ParamError> {
        Self::new(params.params(initial)?).map_err(chain_param_error)
    }

    /// The plant's chain with every inertia and gravity torque times 1 + `controller.model_error`.
    fn nominal(params: &ChainConfig, spec: &NominalSpec<'_>) -> Result<NominalChain, ParamError> {
        crate::model::no_known_inertia(spec, "chain")?;
        let e = crate::model::model_error(spec)?;
        let d = params
            .params(&InitialState::at_rest())?
            .dynamics
            .scaled(1.0 + e);
        d.validate().map_err(|err| {
            ParamError::new(
                "model_error",
                e,
                alloc::format!("the scaled nominal chain model is invalid: {err}"),
            )
        })?;
        Ok(NominalChain::new(d))
    }

    fn inertia_lower_bound_of(params: &ChainConfig) -> f64 {
        params
            .params(&InitialState::at_rest())
            .map(|p| p.dynamics.inertia_lower_bound())
            .unwrap_or(f64::NAN)
    }
}
