//! A 2-link planar arm with revolute joints (docs/arm.md): M(q) q̈ + C(q, q̇) q̇ + g(q) + F = u
//! (paper eq. 2.2) in closed form, friction per joint, fixed-step RK4 as for the motor.
//!
//! Angles: q1 of link 1 from the downward vertical, q2 of link 2 relative to link 1, both
//! counter-clockwise; gravity acts along −y, so q = 0 is the arm hanging straight down (a
//! stable equilibrium), and with `g = 0` the arm moves in a horizontal plane.

use crate::lugre::guarded_rk4;
use crate::lugre::{bounds, in_range};
use crate::{InitialState, LuGre, NominalSpec, Plant, PlantError, PlantModel, StepReport};
use alloc::vec::Vec;
use fuzzyloop_control::{ControlError, KnownModel};
use fuzzyloop_params::ParamError;
use nalgebra::{SMatrix, SVector};

/// The rigid-body model of a 2-link planar arm: M(q), C(q, q̇), g(q) and the energy in closed
/// form. Pure and `Copy`; the one home of these formulas, for the plant ([`TwoLinkArm`]) and
/// for a controller's known model (the same type with nominal parameters, e.g.
/// [`ArmDynamics::scaled`]).
///
/// Index 0 is link 1 (shoulder), index 1 link 2 (elbow).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmDynamics {
    /// m1, m2: link masses \[kg\].
    pub mass: [f64; 2],
    /// l1, l2: link lengths, joint to joint / elbow to tip \[m\]. l2 enters only the tip
    /// position ([`ArmDynamics::tip_position`]), not the dynamics.
    pub length: [f64; 2],
    /// lc1, lc2: distance from the link's joint to its centre of mass, along the link \[m\].
    pub com_distance: [f64; 2],
    /// I1, I2: moment of inertia of each link about its centre of mass, normal to the plane
    /// \[kg·m²\].
    pub inertia: [f64; 2],
    /// g: gravitational acceleration \[m/s²\]; 0 for a horizontal arm (gravity off).
    pub g: f64,
}

impl Default for ArmDynamics {
    /// [`ArmDynamics::pelican`], gravity on.
    fn default() -> Self {
        Self::pelican()
    }
}

/// The parameter groups every formula is written in (docs/arm.md):
/// M11 = a + 2b cos q2, M12 = d + b cos q2, M22 = d.
#[derive(Debug, Clone, Copy)]
struct Lumped {
    /// a − d = I1 + m1 lc1² + m2 l1² (computed as a sum, never as a difference).
    a_minus_d: f64,
    /// b = m2 l1 lc2.
    b: f64,
    /// d = I2 + m2 lc2².
    d: f64,
    /// det M at q2 = 0: d(a − d) − b² = I2 (a − d) + m2 lc2² (I1 + m1 lc1²) (sum form, so
    /// positive whenever I1, I2 > 0, without cancellation). det M(q) = det0 + (b sin q2)².
    det0: f64,
    /// g (m1 lc1 + m2 l1): the gravity torque amplitude of link 1 and the elbow mass.
    g1: f64,
    /// g m2 lc2.
    g2: f64,
}

impl ArmDynamics {
    /// The Pelican direct-drive arm of Kelly, Santibáñez & Loría, "Control of Robot
    /// Manipulators in Joint Space" (Springer 2005), ch. 5 (docs/arm.md has the table and the
    /// caveat on I2): a vertical arm, g = 9.81 m/s².
    pub const fn pelican() -> Self {
        Self {
            mass: [6.5225, 2.0458],
            length: [0.26, 0.26],
            com_distance: [0.0983, 0.0229],
            inertia: [0.1213, 0.0116],
            g: 9.81,
        }
    }

    /// The same arm with every mass and inertia multiplied by `factor` (geometry and g kept):
    /// M, C and g all scale by exactly `factor`. A nominal model "off by a fraction e" is
    /// `scaled(1.0 + e)`.
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            mass: [self.mass[0] * factor, self.mass[1] * factor],
            inertia: [self.inertia[0] * factor, self.inertia[1] * factor],
            ..*self
        }
    }

    /// Check the parameters: masses, lengths and inertias finite and > 0
    /// ([`PlantError::JointNotPositive`] `mass`, `length`, `inertia`), centre-of-mass distances
    /// finite, either sign ([`PlantError::NotFinite`] `com_distance` with the joint), g finite
    /// and ≥ 0 ([`PlantError::Negative`] `gravity`, no joint). With I1, I2 > 0 the mass matrix is positive
    /// definite for every q (docs/arm.md); a parameter set so extreme that its bounds overflow
    /// is refused as [`PlantError::NotPositive`] `inertia_lower_bound` / `inertia_upper_bound`.
    pub fn validate(&self) -> Result<(), PlantError> {
        for (name, values) in [
            ("mass", self.mass),
            ("length", self.length),
            ("inertia", self.inertia),
        ] {
            for (joint, &value) in values.iter().enumerate() {
                if !(value.is_finite() && value > 0.0) {
                    return Err(PlantError::JointNotPositive { name, joint, value });
                }
            }
        }
        for (joint, &value) in self.com_distance.iter().enumerate() {
            if !value.is_finite() {
                return Err(PlantError::NotFinite {
                    name: "com_distance",
                    value,
                    joint: Some(joint),
                });
            }
        }
        if !(self.g.is_finite() && self.g >= 0.0) {
            return Err(PlantError::Negative {
                name: "gravity",
                value: self.g,
                joint: None,
            });
        }
        for (name, values, range) in [
            ("mass", self.mass, bounds::MASS),
            ("length", self.length, bounds::LENGTH),
            ("inertia", self.inertia, bounds::INERTIA),
            ("com_distance", self.com_distance, (0.0, bounds::LENGTH.1)),
        ] {
            for (joint, &value) in values.iter().enumerate() {
                in_range(name, value, range, Some(joint))?;
            }
        }
        in_range("gravity", self.g, (0.0, bounds::GRAVITY), None)?;
        for (name, value) in [
            ("inertia_lower_bound", self.inertia_lower_bound()),
            ("inertia_upper_bound", self.inertia_upper_bound()),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::NotPositive { name, value });
            }
        }
        Ok(())
    }

    #[inline]
    fn lumped(&self) -> Lumped {
        let [m1, m2] = self.mass;
        let [l1, _] = self.length;
        let [lc1, lc2] = self.com_distance;
        let [i1, i2] = self.inertia;
        let link1 = i1 + m1 * lc1 * lc1;
        let a_minus_d = link1 + m2 * l1 * l1;
        let m2lc2sq = m2 * lc2 * lc2;
        Lumped {
            a_minus_d,
            b: m2 * l1 * lc2,
            d: i2 + m2lc2sq,
            det0: i2 * a_minus_d + m2lc2sq * link1,
            g1: self.g * (m1 * lc1 + m2 * l1),
            g2: self.g * m2 * lc2,
        }
    }

    /// M at cos q2 = `c2` (the one home of M).
    #[inline]
    fn mass_matrix_at(p: &Lumped, c2: f64) -> SMatrix<f64, 2, 2> {
        let m12 = p.d + p.b * c2;
        SMatrix::<f64, 2, 2>::new(p.a_minus_d + p.d + 2.0 * p.b * c2, m12, m12, p.d)
    }

    /// C at sin q2 = `s2` (the one home of C).
    #[inline]
    fn coriolis_at(p: &Lumped, s2: f64, qdot: &SVector<f64, 2>) -> SMatrix<f64, 2, 2> {
        let h = -p.b * s2;
        SMatrix::<f64, 2, 2>::new(h * qdot[1], h * (qdot[0] + qdot[1]), -h * qdot[0], 0.0)
    }

    /// g at sin q1 = `s1`, sin(q1 + q2) = `s12` (the one home of g).
    #[inline]
    fn gravity_at(p: &Lumped, s1: f64, s12: f64) -> SVector<f64, 2> {
        SVector::from([p.g1 * s1 + p.g2 * s12, p.g2 * s12])
    }

    /// The mass (inertia) matrix M(q), symmetric positive definite (Property 1):
    /// M11 = a + 2b cos q2, M12 = M21 = d + b cos q2, M22 = d with
    /// a = I1 + I2 + m1 lc1² + m2 (l1² + lc2²), b = m2 l1 lc2, d = I2 + m2 lc2².
    pub fn mass_matrix(&self, q: &SVector<f64, 2>) -> SMatrix<f64, 2, 2> {
        Self::mass_matrix_at(&self.lumped(), libm::cos(q[1]))
    }

    /// Ṁ(q, q̇) = ∂M/∂q2 · q̇2 (analytic): Ṁ11 = −2b sin q2 q̇2, Ṁ12 = Ṁ21 = −b sin q2 q̇2,
    /// Ṁ22 = 0.
    pub fn mass_matrix_derivative(
        &self,
        q: &SVector<f64, 2>,
        qdot: &SVector<f64, 2>,
    ) -> SMatrix<f64, 2, 2> {
        let h = -self.lumped().b * libm::sin(q[1]) * qdot[1];
        SMatrix::<f64, 2, 2>::new(2.0 * h, h, h, 0.0)
    }

    /// The Coriolis/centrifugal matrix from the Christoffel symbols of M, so that Ṁ − 2C is
    /// skew-symmetric (Property 2): with h = −b sin q2,
    /// C = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]].
    pub fn coriolis(&self, q: &SVector<f64, 2>, qdot: &SVector<f64, 2>) -> SMatrix<f64, 2, 2> {
        Self::coriolis_at(&self.lumped(), libm::sin(q[1]), qdot)
    }

    /// The gravity torque g(q) = ∂P/∂q: g1 = g (m1 lc1 + m2 l1) sin q1 + g m2 lc2 sin(q1 + q2),
    /// g2 = g m2 lc2 sin(q1 + q2). Zero when g = 0.
    pub fn gravity(&self, q: &SVector<f64, 2>) -> SVector<f64, 2> {
        Self::gravity_at(&self.lumped(), libm::sin(q[0]), libm::sin(q[0] + q[1]))
    }

    /// The largest |g_i(q)| over all q, per joint: g(|m1 lc1 + m2 l1| + |m2 lc2|) and
    /// g |m2 lc2| (attained where the arm points horizontally). A drive limit below these
    /// cannot hold the arm everywhere.
    pub fn gravity_torque_bound(&self) -> [f64; 2] {
        let p = self.lumped();
        [libm::fabs(p.g1) + libm::fabs(p.g2), libm::fabs(p.g2)]
    }

    /// Kinetic energy ½ q̇ᵀ M(q) q̇ \[J\].
    pub fn kinetic_energy(&self, q: &SVector<f64, 2>, qdot: &SVector<f64, 2>) -> f64 {
        0.5 * qdot.dot(&(self.mass_matrix(q) * qdot))
    }

    /// Potential energy P(q) = g (m1 lc1 + m2 l1)(1 − cos q1) + g m2 lc2 (1 − cos(q1 + q2))
    /// \[J\], zero at the hanging rest q = 0 (computed as 2 sin²(·/2), without cancellation).
    pub fn potential_energy(&self, q: &SVector<f64, 2>) -> f64 {
        let p = self.lumped();
        let half1 = libm::sin(0.5 * q[0]);
        let half12 = libm::sin(0.5 * (q[0] + q[1]));
        2.0 * (p.g1 * half1 * half1 + p.g2 * half12 * half12)
    }

    /// Total mechanical energy, kinetic + potential \[J\]. Without friction and input it is
    /// conserved; in general dE/dt = q̇ᵀ(u − F) (Property 2).
    pub fn energy(&self, q: &SVector<f64, 2>, qdot: &SVector<f64, 2>) -> f64 {
        self.kinetic_energy(q, qdot) + self.potential_energy(q)
    }

    /// The joint torque the model needs for reference velocity q̇_r and acceleration q̈_r at
    /// the state (q, q̇): M(q) q̈_r + C(q, q̇) q̇_r + g(q). With q̇_r = q̇, q̈_r = q̈ this is
    /// the inverse dynamics; with nominal parameters it is a controller's known part
    /// (paper.md §3, eq. 4.4).
    pub fn model_torque(
        &self,
        q: &SVector<f64, 2>,
        qdot: &SVector<f64, 2>,
        qdot_r: &SVector<f64, 2>,
        qddot_r: &SVector<f64, 2>,
    ) -> SVector<f64, 2> {
        let p = self.lumped();
        let (s2, c2) = (libm::sin(q[1]), libm::cos(q[1]));
        Self::mass_matrix_at(&p, c2) * qddot_r
            + Self::coriolis_at(&p, s2, qdot) * qdot_r
            + Self::gravity_at(&p, libm::sin(q[0]), libm::sin(q[0] + q[1]))
    }

    /// The forward dynamics q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q)), solved with the closed-form
    /// 2×2 inverse. `None` when det M is not finite and > 0 (impossible for validated
    /// parameters and a finite state: det M = det M|_{q2=0} + (b sin q2)²).
    pub fn forward_dynamics(
        &self,
        q: &SVector<f64, 2>,
        qdot: &SVector<f64, 2>,
        tau: &SVector<f64, 2>,
    ) -> Option<SVector<f64, 2>> {
        let p = self.lumped();
        let (s2, c2) = (libm::sin(q[1]), libm::cos(q[1]));
        let m = Self::mass_matrix_at(&p, c2);
        let rhs = tau
            - Self::coriolis_at(&p, s2, qdot) * qdot
            - Self::gravity_at(&p, libm::sin(q[0]), libm::sin(q[0] + q[1]));
        let bs2 = p.b * s2;
        let det = p.det0 + bs2 * bs2;
        if !(det.is_finite() && det > 0.0) {
            return None;
        }
        let (m11, m12, m22) = (m[(0, 0)], m[(0, 1)], m[(1, 1)]);
        Some(SVector::from([
            (m22 * rhs[0] - m12 * rhs[1]) / det,
            (m11 * rhs[1] - m12 * rhs[0]) / det,
        ]))
    }

    /// Smallest and largest eigenvalue of M at cos q2 = `c2`, cancellation-free
    /// (λmin = det/λmax).
    fn eigenvalues_at(p: &Lumped, c2: f64) -> (f64, f64) {
        let m = Self::mass_matrix_at(p, c2);
        let half_diff = 0.5 * (p.a_minus_d + 2.0 * p.b * c2);
        let lmax = 0.5 * (m[(0, 0)] + m[(1, 1)]) + libm::hypot(half_diff, m[(0, 1)]);
        let det = p.det0 + p.b * p.b * (1.0 - c2 * c2);
        (det / lmax, lmax)
    }

    /// m1 of Property 1, m1·I ≤ M(q) for all q: the exact minimum over q of the smallest
    /// eigenvalue of M(q), in closed form. M depends on q only through c = cos q2 and is
    /// affine in c; the smallest eigenvalue of an affine matrix family is concave (a minimum
    /// of the linear functions xᵀM(c)x), so its minimum over c ∈ [−1, 1] lies at an end:
    /// m1 = min(λmin(M|_{q2=0}), λmin(M|_{q2=π})), attained there. Exact up to rounding
    /// (relative ~1e-16).
    pub fn inertia_lower_bound(&self) -> f64 {
        let p = self.lumped();
        let (lo_straight, _) = Self::eigenvalues_at(&p, 1.0);
        let (lo_folded, _) = Self::eigenvalues_at(&p, -1.0);
        lo_straight.min(lo_folded)
    }

    /// m2 of Property 1, M(q) ≤ m2·I for all q: the largest eigenvalue is convex in c, so its
    /// maximum is at q2 = 0 or π (closed form, exact up to rounding).
    pub fn inertia_upper_bound(&self) -> f64 {
        let p = self.lumped();
        let (_, hi_straight) = Self::eigenvalues_at(&p, 1.0);
        let (_, hi_folded) = Self::eigenvalues_at(&p, -1.0);
        hi_straight.max(hi_folded)
    }

    /// Position (x, y) of the tip of link 2 \[m\], y up, the shoulder at the origin.
    pub fn tip_position(&self, q: &SVector<f64, 2>) -> SVector<f64, 2> {
        let [l1, l2] = self.length;
        let q12 = q[0] + q[1];
        SVector::from([
            l1 * libm::sin(q[0]) + l2 * libm::sin(q12),
            -l1 * libm::cos(q[0]) - l2 * libm::cos(q12),
        ])
    }
}

/// Friction at one joint of a multi-joint plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointFriction {
    /// LuGre (paper eqs. 5.2–5.4) with its own bristle state z.
    LuGre(LuGre),
    /// F = viscous·q̇ + coulomb·sgn(q̇) (sgn 0 = 0); no internal state (z stays as it is).
    /// The sign switch is discontinuous: near q̇ = 0 a fixed-step integrator chatters by
    /// about coulomb·h/m1 in velocity, and it has no stiction — use LuGre for stick-slip.
    /// `{ viscous: 0, coulomb: 0 }` is a frictionless joint.
    ViscousCoulomb {
        /// Viscous coefficient \[Nm·s/rad\].
        viscous: f64,
        /// Coulomb level \[Nm\].
        coulomb: f64,
    },
}

impl Default for JointFriction {
    /// LuGre with the Sec. V motor's parameters ([`LuGre::default`]).
    fn default() -> Self {
        Self::LuGre(LuGre::default())
    }
}

impl JointFriction {
    /// No friction.
    pub const FRICTIONLESS: Self = Self::ViscousCoulomb {
        viscous: 0.0,
        coulomb: 0.0,
    };

    /// Check the parameters (errors name the field; the arm attributes them to the joint):
    /// LuGre by [`LuGre::validate`]; viscous and Coulomb coefficients finite and ≥ 0.
    pub fn validate(&self) -> Result<(), PlantError> {
        match *self {
            Self::LuGre(ref lugre) => lugre.validate(),
            Self::ViscousCoulomb { viscous, coulomb } => {
                for (name, value) in [("viscous", viscous), ("coulomb", coulomb)] {
                    if !(value.is_finite() && value >= 0.0) {
                        return Err(PlantError::Negative {
                            name,
                            value,
                            joint: None,
                        });
                    }
                }
                in_range("viscous", viscous, (0.0, bounds::DAMPING), None)?;
                in_range("coulomb", coulomb, (0.0, bounds::TORQUE), None)
            }
        }
    }

    /// (ż, F) at bristle state `z` and joint velocity `v`, as the RK4 substeps take them:
    /// LuGre's (5.2) and (5.4) rearranged for a shorter dependency chain
    /// ([`LuGreTerms`](crate::LuGreTerms); its constants are taken here per call, two
    /// divisions off the chain, where the motor takes them once), or
    /// (0, viscous·v + coulomb·sgn v).
    #[inline]
    pub fn rate_and_force(&self, z: f64, v: f64) -> (f64, f64) {
        match *self {
            Self::LuGre(ref f) => {
                let r = f.terms(1.0).evaluate(z, v);
                (r.rate, r.force())
            }
            Self::ViscousCoulomb { viscous, coulomb } => {
                let sgn = if v > 0.0 {
                    1.0
                } else if v < 0.0 {
                    -1.0
                } else {
                    0.0
                };
                (0.0, viscous * v + coulomb * sgn)
            }
        }
    }

    /// Friction torque F at (z, v), for the state sample and the log: (5.4) as written
    /// ([`LuGre::friction`]; within a few ulps of [`rate_and_force`](Self::rate_and_force)'s).
    #[inline]
    pub fn friction(&self, z: f64, v: f64) -> f64 {
        match *self {
            Self::LuGre(ref f) => f.friction(z, v),
            Self::ViscousCoulomb { .. } => self.rate_and_force(z, v).1,
        }
    }
}

/// Parameters of the 2-link arm plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmParams {
    /// The rigid-body model.
    pub dynamics: ArmDynamics,
    /// Friction per joint.
    pub friction: [JointFriction; 2],
    /// x(0) = (q1, q2 \[rad\], q̇1, q̇2 \[rad/s\], z1, z2 \[rad\]), the state layout of
    /// [`TwoLinkArm::state`].
    pub initial: [f64; 6],
}

impl Default for ArmParams {
    /// The Pelican arm ([`ArmDynamics::pelican`], gravity on), LuGre friction with the motor's
    /// parameters at both joints, at rest hanging straight down.
    fn default() -> Self {
        Self {
            dynamics: ArmDynamics::pelican(),
            friction: [JointFriction::default(); 2],
            initial: [0.0; 6],
        }
    }
}

impl ArmParams {
    /// Check every parameter: [`ArmDynamics::validate`], each joint's friction
    /// ([`JointFriction::validate`], attributed to the joint: `JointNotPositive`,
    /// or `joint: Some(j)` in `Negative` / `StictionBelowCoulomb`), the initial state finite
    /// ([`PlantError::NotFinite`] `q0`, `qdot0`, `z0` with the joint).
    pub fn validate(&self) -> Result<(), PlantError> {
        self.dynamics.validate()?;
        for (joint, f) in self.friction.iter().enumerate() {
            f.validate().map_err(|e| e.at_joint(joint))?;
        }
        for (k, &value) in self.initial.iter().enumerate() {
            if !value.is_finite() {
                return Err(PlantError::NotFinite {
                    name: ["q0", "qdot0", "z0"][k / 2],
                    value,
                    joint: Some(k % 2),
                });
            }
        }
        crate::lugre::initial_in_range(&self.initial, 2)
    }
}

/// The 2-link planar arm as a plant: M(q) q̈ + C(q, q̇) q̇ + g(q) + F = u (2.2) with
/// [`ArmDynamics`] and [`JointFriction`] per joint. State x = (q1, q2, q̇1, q̇2, z1, z2).
///
/// ```
/// use fuzzyloop_plant::{ArmParams, Plant, StepReport, TwoLinkArm};
/// use nalgebra::SVector;
/// let mut arm = TwoLinkArm::new(ArmParams::default()).unwrap();
/// // Hanging at rest, no input: it stays (g(0) = 0, no friction torque at rest).
/// let report = arm.step(&SVector::from([0.0, 0.0]), 1e-3, 10, 1000);
/// assert_eq!(report, StepReport { substeps: 10, budget_hit: false, fault: false });
/// assert_eq!(arm.state(), [0.0; 6]);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLinkArm {
    params: ArmParams,
    state: [f64; 6],
    /// m1 of m1·I ≤ M(q), computed once.
    m1: f64,
    /// The state-independent part of the stiffness estimate \[1/s\].
    base_rate: f64,
    /// Coriolis rate per unit of |q̇1| + |q̇2|: 4|b|/m1.
    coriolis_gain: f64,
}

impl TwoLinkArm {
    /// An arm at its initial state.
    pub fn new(params: ArmParams) -> Result<Self, PlantError> {
        params.validate()?;
        let d = &params.dynamics;
        let m1 = d.inertia_lower_bound();
        let p = d.lumped();
        // Gravity "spring": the absolute entries of ∂g/∂q sum to at most |G1| + 4|G2|
        // (G1 = g(m1 lc1 + m2 l1), G2 = g m2 lc2).
        let mut base_rate = libm::sqrt((libm::fabs(p.g1) + 4.0 * libm::fabs(p.g2)) / m1);
        for f in &params.friction {
            let rate = match *f {
                // Bristle spring σ0 and damping σ1 + σ2 against the smallest inertia.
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
            m1,
            base_rate,
            coriolis_gain: 4.0 * libm::fabs(p.b) / m1,
        })
    }

    /// The full state (q1, q2, q̇1, q̇2, z1, z2).
    pub fn state(&self) -> [f64; 6] {
        self.state
    }

    /// The parameters.
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// Mechanical energy (kinetic + potential) at the current state \[J\].
    pub fn energy(&self) -> f64 {
        let x = &self.state;
        self.params
            .dynamics
            .energy(&SVector::from([x[0], x[1]]), &SVector::from([x[2], x[3]]))
    }

    /// ẋ = (q̇, M⁻¹(u − C q̇ − g − F), ż). A non-positive det M yields NaN, so the step is
    /// refused as a fault.
    #[inline]
    fn derivative(&self, x: &[f64; 6], u: &SVector<f64, 2>) -> [f64; 6] {
        let [fr0, fr1] = &self.params.friction;
        let (zdot0, f0) = fr0.rate_and_force(x[4], x[2]);
        let (zdot1, f1) = fr1.rate_and_force(x[5], x[3]);
        let tau = SVector::from([u[0] - f0, u[1] - f1]);
        match self.params.dynamics.forward_dynamics(
            &SVector::from([x[0], x[1]]),
            &SVector::from([x[2], x[3]]),
            &tau,
        ) {
            Some(a) => [x[2], x[3], a[0], a[1], zdot0, zdot1],
            None => [f64::NAN; 6],
        }
    }

    /// An estimate of the fastest rate of the dynamics at the current state \[1/s\]: the
    /// largest of the LuGre bristle rate σ0|q̇_j|/Fc_j (as for the motor), the
    /// velocity-dependent Coriolis/centrifugal rate 4|b|(|q̇1| + |q̇2|)/m1, and the
    /// state-independent friction spring/damper and gravity rates against m1. NaN
    /// propagates.
    fn stiffness_rate(&self) -> f64 {
        let (v1, v2) = (self.state[2], self.state[3]);
        let mut rate = crate::rk4::max_nan(
            self.base_rate,
            self.coriolis_gain * (libm::fabs(v1) + libm::fabs(v2)),
        );
        for (f, v) in self.params.friction.iter().zip([v1, v2]) {
            if let JointFriction::LuGre(ref l) = *f {
                rate = crate::rk4::max_nan(rate, l.sigma0 * libm::fabs(v) / l.coulomb);
            }
        }
        rate
    }
}

impl Plant<2> for TwoLinkArm {
    fn position(&self) -> SVector<f64, 2> {
        SVector::from([self.state[0], self.state[1]])
    }
    fn velocity(&self) -> SVector<f64, 2> {
        SVector::from([self.state[2], self.state[3]])
    }
    fn friction(&self) -> SVector<f64, 2> {
        let [fr0, fr1] = &self.params.friction;
        SVector::from([
            fr0.friction(self.state[4], self.state[2]),
            fr1.friction(self.state[5], self.state[3]),
        ])
    }
    /// As [`DcMotorLuGre`](crate::DcMotorLuGre)'s step: `substeps` RK4 steps, raised for
    /// this period so that h·rate ≤ 1 with the rate of `stiffness_rate` (at ordinary speeds
    /// the configured count is used unchanged), never above `max_substeps` (then
    /// `budget_hit`). A non-finite u or stiffness estimate is a `fault` without integrating;
    /// a non-finite state after integrating (including a non-positive det M) is a `fault`
    /// and the state from before the step is kept.
    fn step(
        &mut self,
        u: &SVector<f64, 2>,
        dt: f64,
        substeps: u32,
        max_substeps: u32,
    ) -> StepReport {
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

    type V2 = SVector<f64, 2>;
    type M2 = SMatrix<f64, 2, 2>;

    /// A random q, q̇, … in [lo, hi)² for the property tests.
    fn v2(lo: f64, hi: f64) -> impl Strategy<Value = V2> {
        [lo..hi, lo..hi].prop_map(V2::from)
    }

    /// Parameter sets the model properties are checked on: the default, gravity off, a
    /// light-elbow / heavy-forearm arm whose m1 is at q2 = π, a centre of mass behind the
    /// elbow, and the classic uniform-rod arm (m = l = 1, lc = l/2, I = m l²/12).
    fn parameter_sets() -> [ArmDynamics; 5] {
        let p = ArmDynamics::pelican();
        [
            p,
            ArmDynamics { g: 0.0, ..p },
            ArmDynamics {
                mass: [0.5, 4.0],
                length: [0.3, 0.5],
                com_distance: [0.15, 0.4],
                inertia: [0.004, 0.02],
                g: 9.81,
            },
            ArmDynamics {
                com_distance: [0.0983, -0.05],
                ..p
            },
            ArmDynamics {
                mass: [1.0, 1.0],
                length: [1.0, 1.0],
                com_distance: [0.5, 0.5],
                inertia: [1.0 / 12.0, 1.0 / 12.0],
                g: 9.81,
            },
        ]
    }

    /// Eigenvalues of a symmetric 2×2 by the textbook formula (independent of the code's
    /// cancellation-free form).
    fn eig2(m: &M2) -> (f64, f64) {
        let mean = 0.5 * (m[(0, 0)] + m[(1, 1)]);
        let r = libm::sqrt(0.25 * (m[(0, 0)] - m[(1, 1)]).powi(2) + m[(0, 1)] * m[(1, 0)]);
        (mean - r, mean + r)
    }

    fn frictionless(dynamics: ArmDynamics, initial: [f64; 6]) -> TwoLinkArm {
        TwoLinkArm::new(ArmParams {
            dynamics,
            friction: [JointFriction::FRICTIONLESS; 2],
            initial,
        })
        .unwrap()
    }

    #[test]
    fn pelican_bounds_values() {
        // The closed forms for the default set, checked against a hand calculation to 1e-3
        // relative: m1 ≈ 0.010902 kg·m² (at q2 = 0), m2 ≈ 0.36143 kg·m²; the gravity torque
        // bounds g(m1 lc1 + m2 l1 + m2 lc2) ≈ 11.96 Nm and g m2 lc2 ≈ 0.4596 Nm.
        let d = ArmDynamics::default();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 * b;
        assert!(
            close(d.inertia_lower_bound(), 0.010902),
            "{}",
            d.inertia_lower_bound()
        );
        assert!(
            close(d.inertia_upper_bound(), 0.36143),
            "{}",
            d.inertia_upper_bound()
        );
        let gb = d.gravity_torque_bound();
        assert!(close(gb[0], 11.96) && close(gb[1], 0.4596), "{gb:?}");
        assert_eq!(ArmParams::default().validate(), Ok(()));
    }

    #[test]
    fn mass_matrix_is_spd_and_bounded_on_a_grid() {
        // Property 1 on a 73×73 grid of q over [−π, π]² (5° steps, includes q2 = 0 and ±π):
        // M exactly symmetric, Cholesky succeeds, eigenvalues (textbook formula) within
        // [m1, m2] up to 1e-12 relative, and the grid minimum / maximum equal m1 / m2 to 1e-12
        // relative (the bound is attained at q2 = 0 or π, which lie on the grid).
        for d in parameter_sets() {
            let (m1, m2) = (d.inertia_lower_bound(), d.inertia_upper_bound());
            let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
            for i in 0..73 {
                for j in 0..73 {
                    let q = V2::from([
                        -core::f64::consts::PI + i as f64 * core::f64::consts::PI / 36.0,
                        -core::f64::consts::PI + j as f64 * core::f64::consts::PI / 36.0,
                    ]);
                    let m = d.mass_matrix(&q);
                    assert_eq!(m[(0, 1)], m[(1, 0)], "{d:?} q = {q:?}");
                    assert!(m.cholesky().is_some(), "{d:?} q = {q:?}");
                    let (l, h) = eig2(&m);
                    assert!(
                        l > 0.0 && l >= m1 * (1.0 - 1e-12),
                        "{d:?} q = {q:?}: {l} < {m1}"
                    );
                    assert!(h <= m2 * (1.0 + 1e-12), "{d:?} q = {q:?}: {h} > {m2}");
                    lo = lo.min(l);
                    hi = hi.max(h);
                }
            }
            assert!(
                (lo - m1).abs() <= 1e-12 * m1,
                "{d:?}: grid min {lo} vs m1 {m1}"
            );
            assert!(
                (hi - m2).abs() <= 1e-12 * m2,
                "{d:?}: grid max {hi} vs m2 {m2}"
            );
        }
        // With lc2 > 0 (b > 0) the minimum is at the stretched arm q2 = 0, with the centre of
        // mass behind the elbow (b < 0) at the folded arm q2 = π.
        let sets = parameter_sets();
        let at = |d: &ArmDynamics, q2: f64| eig2(&d.mass_matrix(&V2::from([0.0, q2]))).0;
        let pi = core::f64::consts::PI;
        for d in [sets[0], sets[2], sets[4]] {
            assert!(at(&d, 0.0) < at(&d, pi), "{d:?}");
        }
        assert!(at(&sets[3], pi) < at(&sets[3], 0.0));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(500))]

        #[test]
        fn mass_matrix_derivative_matches_a_central_difference(
            q in v2(-4.0, 4.0),
            qd in v2(-10.0, 10.0),
        ) {
            // Ṁ(q, q̇) vs (M(q + ε q̇) − M(q − ε q̇)) / 2ε with ε = 1e-6: agree to 1e-8 ×
            // (1 + |q̇|) × max|M| (difference truncation ~ε², rounding ~1e-16/ε).
            for d in parameter_sets() {
                let scale = d.inertia_upper_bound();
                let eps = 1e-6;
                let fd =
                    (d.mass_matrix(&(q + qd * eps)) - d.mass_matrix(&(q - qd * eps))) / (2.0 * eps);
                let err = (fd - d.mass_matrix_derivative(&q, &qd)).abs().max();
                prop_assert!(
                    err <= 1e-8 * (1.0 + qd.norm()) * scale,
                    "{err} at {q:?} {qd:?}"
                );
            }
        }

        #[test]
        fn coriolis_is_the_christoffel_form(q in v2(-4.0, 4.0), qd in v2(-10.0, 10.0)) {
            // (C q̇)_k = Σ_ij (∂M_kj/∂q_i − ½ ∂M_ij/∂q_k) q̇_i q̇_j, with ∂M/∂q_i by central
            // differences (ε = 1e-6): agree to 1e-7 × (1 + |q̇|²) × max|M|.
            for d in parameter_sets() {
                let scale = d.inertia_upper_bound();
                let eps = 1e-6;
                let dm: [M2; 2] = core::array::from_fn(|i| {
                    let mut e = V2::zeros();
                    e[i] = eps;
                    (d.mass_matrix(&(q + e)) - d.mass_matrix(&(q - e))) / (2.0 * eps)
                });
                let mut want = V2::zeros();
                for k in 0..2 {
                    for i in 0..2 {
                        for j in 0..2 {
                            want[k] += (dm[i][(k, j)] - 0.5 * dm[k][(i, j)]) * qd[i] * qd[j];
                        }
                    }
                }
                let got = d.coriolis(&q, &qd) * qd;
                let err = (got - want).abs().max();
                prop_assert!(err <= 1e-7 * (1.0 + qd.norm_squared()) * scale, "{err}");
            }
        }

        #[test]
        fn gravity_is_the_gradient_of_the_potential(q in v2(-4.0, 4.0)) {
            // g(q) vs the central difference of P (ε = 1e-6): agree to 1e-7 × (1 + max|g|).
            for d in parameter_sets() {
                let gmax = d.gravity_torque_bound()[0];
                let eps = 1e-6;
                let fd = V2::from_fn(|i, _| {
                    let mut e = V2::zeros();
                    e[i] = eps;
                    (d.potential_energy(&(q + e)) - d.potential_energy(&(q - e))) / (2.0 * eps)
                });
                let err = (fd - d.gravity(&q)).abs().max();
                prop_assert!(err <= 1e-7 * (1.0 + gmax), "{err}");
                prop_assert!(d.gravity(&q).abs().max() <= gmax * (1.0 + 1e-12));
            }
        }

        #[test]
        fn forward_dynamics_inverts_the_model_torque(
            q in v2(-4.0, 4.0),
            qd in v2(-10.0, 10.0),
            qdd in v2(-50.0, 50.0),
        ) {
            // forward(q, q̇, M q̈ + C q̇ + g) = q̈ to 1e-9 relative to (1 + |q̈|); and the scaled
            // model's torque is factor × the torque to 1e-14 relative to the size of its terms
            // M q̈, C q̇, g (the sum may cancel: a proptest case of τ ≈ 0.2 Nm from terms of
            // ~100 Nm differed by 1.4e-14).
            for d in parameter_sets() {
                let tau = d.model_torque(&q, &qd, &qd, &qdd);
                let back = d.forward_dynamics(&q, &qd, &tau).unwrap();
                prop_assert!(
                    (back - qdd).abs().max() <= 1e-9 * (1.0 + qdd.norm()),
                    "{back} {qdd}"
                );
                let scaled = d.scaled(1.2).model_torque(&q, &qd, &qd, &qdd);
                let terms = (d.mass_matrix(&q).abs() * qdd.abs()
                    + d.coriolis(&q, &qd).abs() * qd.abs()
                    + d.gravity(&q).abs())
                .max();
                let err = (scaled - 1.2 * tau).abs().max();
                prop_assert!(
                    err <= 1e-14 * (1.0 + 1.2 * terms),
                    "{scaled} vs {}: {err:e}",
                    1.2 * tau
                );
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn mdot_minus_two_c_is_skew_symmetric(
            q in v2(-4.0, 4.0),
            qd in v2(-20.0, 20.0),
            x in v2(-5.0, 5.0),
        ) {
            // Property 2: xᵀ(Ṁ − 2C)x = 0 for random q, q̇, x, to rounding: |xᵀ(Ṁ − 2C)x| ≤
            // 1e-14 × |x|² × (max|Ṁ| + 2 max|C|), and Ṁ − 2C + (Ṁ − 2C)ᵀ = 0 to the same
            // tolerance. Also with Ṁ from a central difference of M along q̇ (ε = 1e-6), to its
            // accuracy: |x|² (1e-9 m2 + 1e-10 |b| |q̇|³) (rounding ~2e-16 m2/ε per entry,
            // truncation ~ε² |b| |q̇|³/3).
            for d in parameter_sets() {
                let mdot = d.mass_matrix_derivative(&q, &qd);
                let c = d.coriolis(&q, &qd);
                let n = mdot - 2.0 * c;
                let scale = x.norm_squared() * (mdot.abs().max() + 2.0 * c.abs().max());
                let form = x.dot(&(n * x));
                prop_assert!(form.abs() <= 1e-14 * scale, "{form} vs scale {scale}");
                let sym = n + n.transpose();
                prop_assert!(sym.abs().max() <= 1e-14 * (mdot.abs().max() + 2.0 * c.abs().max()));
                let eps = 1e-6;
                let mdot_fd =
                    (d.mass_matrix(&(q + qd * eps)) - d.mass_matrix(&(q - qd * eps))) / (2.0 * eps);
                let form_fd = x.dot(&((mdot_fd - 2.0 * c) * x));
                let b = (d.mass[1] * d.length[0] * d.com_distance[1]).abs();
                let tol_fd = x.norm_squared()
                    * (1e-9 * d.inertia_upper_bound() + 1e-10 * b * qd.norm().powi(3));
                prop_assert!(form_fd.abs() <= tol_fd, "{form_fd} vs {tol_fd}");
            }
        }
    }

    /// Max relative energy drift |E(t) − E(0)| / E(0) over 10 s at Ts = 1 ms, 10 substeps.
    fn energy_drift(dynamics: ArmDynamics, initial: [f64; 6]) -> f64 {
        let mut arm = frictionless(dynamics, initial);
        let e0 = arm.energy();
        let mut worst: f64 = 0.0;
        for _ in 0..10_000 {
            let r = arm.step(&V2::zeros(), 1e-3, 10, 1000);
            assert_eq!(
                r,
                StepReport {
                    substeps: 10,
                    budget_hit: false,
                    fault: false
                }
            );
            worst = worst.max((arm.energy() - e0).abs() / e0);
        }
        worst
    }

    #[test]
    fn energy_is_conserved_without_friction_and_input() {
        // 10 s, Ts = 1 ms, 10 RK4 substeps (h = 0.1 ms), frictionless, u = 0. Measured
        // (x86-64, debug build): max relative drift 7.9e-14 (gravity on, E ≈ 17.9 J, swinging
        // through large angles) and 3.8e-14 (gravity off, E ≈ 0.64 J) — at the level
        // of rounding over 1e5 substeps. Asserted with a ~25× margin: 2e-12 and 1e-12.
        let p = ArmDynamics::pelican();
        let swing = energy_drift(p, [2.0, -1.0, 3.0, -4.0, 0.0, 0.0]);
        let flat = energy_drift(ArmDynamics { g: 0.0, ..p }, [0.3, 1.2, 2.0, -3.0, 0.0, 0.0]);
        std::println!("energy drift: gravity on {swing:.3e}, gravity off {flat:.3e}");
        assert!(swing <= 2e-12, "gravity on: {swing}");
        assert!(flat <= 1e-12, "gravity off: {flat}");
    }

    #[test]
    fn constant_input_does_the_expected_work() {
        // Under a constant u without friction, E − uᵀq is conserved (the work of u is
        // uᵀΔq): checks that u enters through M⁻¹ with the right sign and scale. 5 s at 1 ms,
        // 10 substeps, from rest at q = (0.5, 0.5) under u = (1, −0.1) Nm (large motion:
        // max |Δq| ≈ 69 rad). Measured: max |Δ(E − uᵀq)| = 2.7e-13 J against a scale
        // max(|E| + |uᵀq|) ≈ 14.7 J, i.e. 1.8e-14 relative; asserted ≤ 1e-12 relative.
        let mut arm = frictionless(ArmDynamics::pelican(), [0.5, 0.5, 0.0, 0.0, 0.0, 0.0]);
        let u = V2::from([1.0, -0.1]);
        let h = |a: &TwoLinkArm| a.energy() - u.dot(&a.position());
        let h0 = h(&arm);
        let (mut worst, mut scale, mut moved) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..5000 {
            assert!(!arm.step(&u, 1e-3, 10, 1000).fault);
            worst = worst.max((h(&arm) - h0).abs());
            scale = scale.max(arm.energy().abs() + u.dot(&arm.position()).abs());
            moved = moved.max((arm.position() - V2::from([0.5, 0.5])).abs().max());
        }
        std::println!("work check: drift {worst:.3e} J of scale {scale:.3e} J, moved {moved:.3}");
        assert!(moved > 0.5, "the arm should have moved: {moved}");
        assert!(worst <= 1e-12 * scale, "{worst} vs {scale}");
    }

    #[test]
    fn at_rest_without_forces_it_stays_at_rest() {
        // Gravity off, u = 0, LuGre at both joints: from rest at any q, nothing moves
        // (bit for bit: v = 0, z = 0 give ż = 0 and F = 0). Same with gravity on at the
        // hanging rest q = 0 (g(0) = 0 exactly).
        let flat = ArmDynamics {
            g: 0.0,
            ..ArmDynamics::pelican()
        };
        for (dynamics, q) in [
            (flat, [0.7, -1.1]),
            (flat, [0.0, 0.0]),
            (ArmDynamics::pelican(), [0.0, 0.0]),
        ] {
            let initial = [q[0], q[1], 0.0, 0.0, 0.0, 0.0];
            let mut arm = TwoLinkArm::new(ArmParams {
                dynamics,
                initial,
                ..Default::default()
            })
            .unwrap();
            for _ in 0..2000 {
                let r = arm.step(&V2::zeros(), 1e-3, 10, 1000);
                assert!(!r.fault && !r.budget_hit && r.substeps == 10, "{r:?}");
            }
            assert_eq!(arm.state(), initial);
            assert_eq!(arm.friction(), V2::zeros());
        }
    }

    #[test]
    fn non_finite_input_is_a_fault_and_keeps_the_state() {
        let mut arm = TwoLinkArm::new(ArmParams::default()).unwrap();
        for _ in 0..100 {
            arm.step(&V2::from([2.0, 0.3]), 1e-3, 10, 1000);
        }
        let before = arm.state();
        assert!(before.iter().any(|&v| v != 0.0));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for u in [V2::from([bad, 0.0]), V2::from([0.0, bad])] {
                let r = arm.step(&u, 1e-3, 10, 1000);
                assert_eq!(
                    r,
                    StepReport {
                        substeps: 0,
                        budget_hit: false,
                        fault: true
                    },
                    "u = {u:?}"
                );
                assert_eq!(arm.state(), before, "u = {u:?}");
            }
        }
    }

    #[test]
    fn extreme_velocity_hits_the_substep_budget() {
        // q̇1 = 1e4 rad/s (the bound of bounds::VELOCITY): h·σ0|q̇|/Fc ≤ 1 would need ~9.3e3
        // substeps in 1 ms; capped at 1000 and reported; the state stays finite (integrated,
        // or refused and kept).
        let mut arm = TwoLinkArm::new(ArmParams {
            initial: [0.0, 0.0, 1e4, 0.0, 0.0, 0.0],
            ..Default::default()
        })
        .unwrap();
        let r = arm.step(&V2::zeros(), 1e-3, 10, 1000);
        assert!(r.substeps == 1000 && r.budget_hit, "{r:?}");
        assert!(
            arm.state().iter().all(|v| v.is_finite()),
            "{:?}",
            arm.state()
        );
        // The same without LuGre: the Coriolis rate alone drives the count.
        // (States beyond the initial-state bounds are reached at run time, not configured.)
        let mut arm = frictionless(ArmDynamics::pelican(), [0.0; 6]);
        arm.state = [0.0, 0.5, 1e6, -1e6, 0.0, 0.0];
        let r = arm.step(&V2::zeros(), 1e-3, 10, 1000);
        assert!(r.substeps == 1000 && r.budget_hit, "{r:?}");
        assert!(arm.state().iter().all(|v| v.is_finite()));
        // Beyond f64 range for the estimate: refused without a loop count.
        let mut arm = TwoLinkArm::new(ArmParams::default()).unwrap();
        arm.state = [0.0, 0.0, f64::MAX, 0.0, 0.0, 0.0];
        let before = arm.state();
        let r = arm.step(&V2::zeros(), 1e-3, 10, 1000);
        assert_eq!(
            r,
            StepReport {
                substeps: 0,
                budget_hit: false,
                fault: true
            }
        );
        assert_eq!(arm.state(), before);
    }

    #[test]
    fn a_non_finite_result_is_refused_and_the_state_restored() {
        // A budget of 1 substep at q̇1 = 1e3 rad/s: h·σ0|v|/Fc ≈ 930, far outside RK4's
        // stability region; repeated, the state would blow up.
        let mut arm = TwoLinkArm::new(ArmParams {
            initial: [0.0, 0.0, 1e3, 0.0, 0.0, 0.0],
            ..Default::default()
        })
        .unwrap();
        let mut faults = 0;
        for _ in 0..200 {
            let before = arm.state();
            let r = arm.step(&V2::zeros(), 1e-3, 1, 1);
            assert!(r.substeps == 1 && r.budget_hit, "{r:?}");
            if r.fault {
                faults += 1;
                assert_eq!(arm.state(), before);
            }
            assert!(arm.state().iter().all(|v| v.is_finite()));
        }
        assert!(
            faults > 0,
            "the unstable step never produced a non-finite state"
        );
    }

    #[test]
    fn configured_substeps_are_used_at_ordinary_speeds() {
        // Gravity compensation plus a sinusoid, LuGre at both joints, 3 s: the configured 10
        // substeps every period, no budget, and the motion equals a plain loop of 10 RK4
        // steps bit for bit.
        let mut arm = TwoLinkArm::new(ArmParams::default()).unwrap();
        let mut x = arm.state();
        let mut vmax: f64 = 0.0;
        for k in 0..3000 {
            let t = k as f64 * 1e-3;
            let u = arm.params().dynamics.gravity(&arm.position())
                + V2::from([1.5 * libm::sin(2.0 * t), 0.3 * libm::sin(3.0 * t)]);
            let r = arm.step(&u, 1e-3, 10, 1000);
            assert_eq!(
                r,
                StepReport {
                    substeps: 10,
                    budget_hit: false,
                    fault: false
                },
                "k = {k}"
            );
            for _ in 0..10 {
                x = crate::rk4_step(&x, 1e-4, |s| arm.derivative(s, &u));
            }
            assert_eq!(arm.state(), x, "k = {k}");
            vmax = vmax.max(arm.velocity().abs().max());
        }
        assert!(vmax > 0.5, "the arm should have moved: {vmax}");
    }

    #[test]
    fn plant_interface() {
        let arm = TwoLinkArm::new(ArmParams {
            initial: [0.1, 0.2, 0.3, -0.4, 1e-4, -2e-4],
            ..Default::default()
        })
        .unwrap();
        assert_eq!(arm.position(), V2::from([0.1, 0.2]));
        assert_eq!(arm.velocity(), V2::from([0.3, -0.4]));
        let lg = LuGre::default();
        assert_eq!(
            arm.friction(),
            V2::from([lg.friction(1e-4, 0.3), lg.friction(-2e-4, -0.4)])
        );
        assert_eq!(
            arm.inertia_lower_bound(),
            ArmDynamics::pelican().inertia_lower_bound()
        );
        let vc = JointFriction::ViscousCoulomb {
            viscous: 0.5,
            coulomb: 0.2,
        };
        assert_eq!(vc.rate_and_force(0.3, -2.0), (0.0, -1.2));
        assert_eq!(vc.friction(0.0, 0.0), 0.0);
        // Tip at the hanging rest: straight down, l1 + l2 below the shoulder.
        let tip = ArmDynamics::pelican().tip_position(&V2::zeros());
        assert_eq!(tip, V2::from([0.0, -0.52]));
    }

    #[test]
    fn rejects_bad_parameters() {
        let mut p = ArmParams::default();
        p.dynamics.mass[1] = 0.0;
        assert_eq!(
            p.validate(),
            Err(PlantError::JointNotPositive {
                name: "mass",
                joint: 1,
                value: 0.0
            })
        );
        let mut p = ArmParams::default();
        p.dynamics.inertia[0] = f64::NAN;
        assert!(matches!(
            p.validate(),
            Err(PlantError::JointNotPositive {
                name: "inertia",
                joint: 0,
                ..
            })
        ));
        let mut p = ArmParams::default();
        p.dynamics.com_distance[1] = f64::INFINITY;
        assert!(matches!(
            p.validate(),
            Err(PlantError::NotFinite {
                name: "com_distance",
                joint: Some(1),
                ..
            })
        ));
        let mut p = ArmParams::default();
        p.dynamics.g = -9.81;
        assert_eq!(
            p.validate(),
            Err(PlantError::Negative {
                name: "gravity",
                value: -9.81,
                joint: None
            })
        );
        let mut p = ArmParams::default();
        p.dynamics.mass = [1e300, 1e300];
        p.dynamics.length = [1e10, 1e10];
        // Outside the physical bounds (before their inertia bounds could overflow).
        assert!(matches!(
            p.validate(),
            Err(PlantError::OutOfRange {
                name: "mass",
                joint: Some(0),
                ..
            })
        ));
        let mut p = ArmParams::default();
        p.friction[1] = JointFriction::LuGre(LuGre {
            stiction: 0.1,
            ..LuGre::default()
        });
        let e = p.validate().unwrap_err();
        assert_eq!(
            e,
            PlantError::StictionBelowCoulomb {
                fs: 0.1,
                fc: 0.28,
                joint: Some(1)
            }
        );
        assert_eq!((e.parameter(), e.joint()), ("stiction", Some(1)));
        let mut p = ArmParams::default();
        p.friction[0] = JointFriction::LuGre(LuGre {
            sigma0: 0.0,
            ..LuGre::default()
        });
        assert!(matches!(
            p.validate(),
            Err(PlantError::JointNotPositive {
                name: "sigma0",
                joint: 0,
                ..
            })
        ));
        let mut p = ArmParams::default();
        p.friction[1] = JointFriction::ViscousCoulomb {
            viscous: -1.0,
            coulomb: 0.0,
        };
        assert_eq!(
            p.validate(),
            Err(PlantError::Negative {
                name: "viscous",
                value: -1.0,
                joint: Some(1)
            })
        );
        let mut p = ArmParams::default();
        p.initial[3] = f64::NAN;
        let e = p.validate().unwrap_err();
        assert!(matches!(
            e,
            PlantError::NotFinite {
                name: "qdot0",
                joint: Some(1),
                ..
            }
        ));
        assert!(TwoLinkArm::new(p).is_err());
        // Display names the joint; the motor's messages are unchanged.
        let text = |e: PlantError| std::format!("{e}");
        let sigma1 = PlantError::Negative {
            name: "sigma1",
            value: -0.5,
            joint: None,
        };
        assert_eq!(text(sigma1), "sigma1 = -0.5 must be finite and >= 0");
        assert_eq!(
            text(sigma1.at_joint(1)),
            "sigma1[1] = -0.5 must be finite and >= 0"
        );
        assert_eq!(sigma1.at_joint(1).joint(), Some(1));
        let stiction = PlantError::StictionBelowCoulomb {
            fs: 0.1,
            fc: 0.28,
            joint: Some(0),
        };
        assert_eq!(
            text(stiction),
            "stiction[0] Fs = 0.1 must be >= Coulomb level Fc = 0.28"
        );
        let pos = PlantError::NotPositive {
            name: "sigma0",
            value: 0.0,
        };
        assert_eq!(
            pos.at_joint(1),
            PlantError::JointNotPositive {
                name: "sigma0",
                joint: 1,
                value: 0.0
            }
        );
        assert_eq!(pos.joint(), None);
    }
}

/// Friction kind of one joint's table (`kind` of `[[plant.arm.friction]]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum FrictionKind {
    /// LuGre (5.2)–(5.4): `sigma0`, `sigma1`, `sigma2`, `coulomb`, `stiction`,
    /// `stribeck_velocity`.
    Lugre,
    /// F = viscous·q̇ + coulomb·sgn(q̇): `viscous`, `coulomb`.
    ViscousCoulomb,
}

/// One joint's friction as a table (one `[[plant.<model>.friction]]` per joint). The keys a
/// kind does not use are ignored; defaults are the motor's LuGre ([`JointFriction::default`])
/// and viscous = 0.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct JointFrictionConfig {
    /// lugre | viscous_coulomb.
    pub kind: FrictionKind,
    /// σ0 [Nm/rad] (LuGre).
    pub sigma0: f64,
    /// σ1 [Nm·s/rad] (LuGre).
    pub sigma1: f64,
    /// σ2 [Nm·s/rad] (LuGre).
    pub sigma2: f64,
    /// Fc [Nm] (both kinds).
    pub coulomb: f64,
    /// Fs [Nm] (LuGre).
    pub stiction: f64,
    /// vs [rad/s] (LuGre).
    pub stribeck_velocity: f64,
    /// Viscous coefficient [Nm·s/rad] (viscous_coulomb).
    pub viscous: f64,
}

impl Default for JointFrictionConfig {
    fn default() -> Self {
        Self::from_friction(&JointFriction::default())
    }
}

impl JointFrictionConfig {
    /// The table of a joint friction.
    pub fn from_friction(f: &JointFriction) -> Self {
        let l = LuGre::default();
        match *f {
            JointFriction::LuGre(l) => Self {
                kind: FrictionKind::Lugre,
                sigma0: l.sigma0,
                sigma1: l.sigma1,
                sigma2: l.sigma2,
                coulomb: l.coulomb,
                stiction: l.stiction,
                stribeck_velocity: l.stribeck_velocity,
                viscous: 0.0,
            },
            JointFriction::ViscousCoulomb { viscous, coulomb } => Self {
                kind: FrictionKind::ViscousCoulomb,
                sigma0: l.sigma0,
                sigma1: l.sigma1,
                sigma2: l.sigma2,
                coulomb,
                stiction: l.stiction,
                stribeck_velocity: l.stribeck_velocity,
                viscous,
            },
        }
    }

    /// The joint friction of this table (checked by the model's `validate`).
    pub fn friction(&self) -> JointFriction {
        match self.kind {
            FrictionKind::Lugre => JointFriction::LuGre(LuGre {
                sigma0: self.sigma0,
                sigma1: self.sigma1,
                sigma2: self.sigma2,
                coulomb: self.coulomb,
                stiction: self.stiction,
                stribeck_velocity: self.stribeck_velocity,
            }),
            FrictionKind::ViscousCoulomb => JointFriction::ViscousCoulomb {
                viscous: self.viscous,
                coulomb: self.coulomb,
            },
        }
    }
}

/// One friction table per joint of an N-joint model, checked for their number.
pub(crate) fn joint_frictions<const N: usize>(
    key: &str,
    tables: &[JointFrictionConfig],
) -> Result<[JointFriction; N], ParamError> {
    if tables.len() != N {
        return Err(ParamError::new(
            key,
            tables,
            alloc::format!(
                "needs one table per joint: the plant has n = {N}, {} given",
                tables.len()
            ),
        ));
    }
    Ok(core::array::from_fn(|j| tables[j].friction()))
}

/// The 2-link arm's table `[plant.arm]` (`plant.model = "two_link_arm"`). Defaults:
/// [`ArmParams::default`] (the Pelican arm, LuGre at both joints).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// Link masses mᵢ [kg].
    pub mass: Vec<f64>,
    /// Link lengths lᵢ [m].
    pub length: Vec<f64>,
    /// Distance from joint i to the centre of mass of link i, lcᵢ [m].
    pub com_distance: Vec<f64>,
    /// Link inertias about their centres of mass Iᵢ [kg·m²].
    pub inertia: Vec<f64>,
    /// g [m/s²] (0 = a horizontal arm).
    pub gravity: f64,
    /// One friction table per joint.
    pub friction: Vec<JointFrictionConfig>,
}

impl Default for ArmConfig {
    fn default() -> Self {
        let p = ArmParams::default();
        let d = p.dynamics;
        Self {
            mass: d.mass.to_vec(),
            length: d.length.to_vec(),
            com_distance: d.com_distance.to_vec(),
            inertia: d.inertia.to_vec(),
            gravity: d.g,
            friction: p
                .friction
                .iter()
                .map(JointFrictionConfig::from_friction)
                .collect(),
        }
    }
}

impl ArmConfig {
    /// The arm's parameters at x(0), checked by [`ArmParams::validate`]; an error names the
    /// key relative to `[plant]` (`arm.mass[1]`, `arm.friction[0].stiction`, …).
    pub fn params(&self, initial: &InitialState<2>) -> Result<ArmParams, ParamError> {
        use fuzzyloop_params::per_joint;
        let p = ArmParams {
            dynamics: ArmDynamics {
                mass: per_joint("arm.mass", &self.mass)?,
                length: per_joint("arm.length", &self.length)?,
                com_distance: per_joint("arm.com_distance", &self.com_distance)?,
                inertia: per_joint("arm.inertia", &self.inertia)?,
                g: self.gravity,
            },
            friction: joint_frictions("arm.friction", &self.friction)?,
            initial: crate::model::initial_state_array(initial),
        };
        p.validate().map_err(arm_param_error)?;
        Ok(p)
    }
}

/// An arm parameter under its `[plant]` key.
fn arm_param_error(e: PlantError) -> ParamError {
    crate::model::plant_param_error(e, |name, j| {
        let j = j.unwrap_or(0);
        match name {
            "gravity" => "arm.gravity".into(),
            "inertia_lower_bound" | "inertia_upper_bound" => "arm.inertia".into(),
            name @ ("mass" | "length" | "com_distance" | "inertia") => {
                alloc::format!("arm.{name}[{j}]")
            }
            name => alloc::format!("arm.friction[{j}].{name}"),
        }
    })
}

/// The nominal arm model as the controller's known part, n = 2:
/// M̂(q) q̈_r + Ĉ(q, q̇) q̇_r + ĝ(q) = [`ArmDynamics::model_torque`] of the nominal parameters,
/// m1 = their `inertia_lower_bound`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalArm {
    /// The nominal parameters (the plant's, scaled by 1 + `controller.model_error`).
    pub dynamics: ArmDynamics,
    /// m1 of the nominal model, computed once.
    inertia_lower_bound: f64,
}

impl NominalArm {
    /// The known part of the arm with nominal parameters `dynamics`.
    pub fn new(dynamics: ArmDynamics) -> Self {
        Self {
            dynamics,
            inertia_lower_bound: dynamics.inertia_lower_bound(),
        }
    }
}

impl KnownModel<2> for NominalArm {
    fn known_part(
        &self,
        q: &SVector<f64, 2>,
        qdot: &SVector<f64, 2>,
        qdot_r: &SVector<f64, 2>,
        qddot_r: &SVector<f64, 2>,
    ) -> SVector<f64, 2> {
        self.dynamics.model_torque(q, qdot, qdot_r, qddot_r)
    }

    fn inertia_lower_bound(&self) -> f64 {
        self.inertia_lower_bound
    }

    /// `ArmDynamics::validate`, reported as a non-positive `known_model` parameter.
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

impl PlantModel<2> for TwoLinkArm {
    const NAME: &'static str = "two_link_arm";
    const TABLE: &'static str = "arm";
    const DESCRIPTION: &'static str =
        "2-link planar arm (Pelican parameters), LuGre or viscous+Coulomb friction per joint (docs/arm.md)";
    const STATE: &'static [&'static str] = &["q", "qdot", "z"];
    type Params = ArmConfig;
    type Nominal = NominalArm;

    fn validate(params: &ArmConfig) -> Result<(), ParamError> {
        params.params(&InitialState::at_rest()).map(|_| ())
    }

    fn from_params(params: &ArmConfig, initial: &InitialState<2>) -> Result<Self, ParamError> {
        Self::new(params.params(initial)?).map_err(arm_param_error)
    }

    /// The plant's arm with every mass and inertia times 1 + `controller.model_error`.
    fn nominal(params: &ArmConfig, spec: &NominalSpec<'_>) -> Result<NominalArm, ParamError> {
        crate::model::no_known_inertia(spec, "arm")?;
        let e = crate::model::model_error(spec)?;
        let d = params
            .params(&InitialState::at_rest())?
            .dynamics
            .scaled(1.0 + e);
        d.validate().map_err(|err| {
            ParamError::new(
                "model_error",
                e,
                alloc::format!("the scaled nominal arm model is invalid: {err}"),
            )
        })?;
        Ok(NominalArm::new(d))
    }

    fn inertia_lower_bound_of(params: &ArmConfig) -> f64 {
        params
            .params(&InitialState::at_rest())
            .map(|p| p.dynamics.inertia_lower_bound())
            .unwrap_or(f64::NAN)
    }
}
