//! A single pendulum driven at its pivot (`plant.model = "pendulum"`, n = 1, table
//! `[plant.pendulum]`): paper eq. 2.2 with M = J, C = 0, g(q) = m·g·l·sin q and
//! F(q̇) = b·q̇ + Fc·tanh(q̇/v_c),
//!
//! J q̈ + b q̇ + Fc tanh(q̇/v_c) + m g l sin q = u,  J = m l² + J_a,
//!
//! a point mass m at distance l from the pivot plus an added inertia J_a (rotor, rod). q = 0
//! hangs straight down (the stable rest state). State x = (q, q̇); no internal friction state.
//!
//! Coulomb friction is Fc·tanh(q̇/v_c), not Fc·sgn(q̇): a sign function is discontinuous at
//! q̇ = 0, so an RK4 substep that crosses 0 evaluates its stages on both sides, the step loses
//! its order and the state chatters around q̇ = 0. tanh is smooth with slope at most Fc/v_c,
//! which enters the stiffness estimate (the substep count is raised so that h·Fc/(v_c·J) stays
//! small), and reaches 99.5 % of Fc at |q̇| = 3·v_c. The price is that it cannot hold the
//! pendulum at rest against gravity (it creeps at q̇ ≈ v_c·atanh(m g l sin q / Fc)); the
//! default v_c = 0.01 rad/s keeps that creep well under the tracking errors of interest.
//!
//! ```
//! use fuzzyloop_plant::pendulum::{Pendulum, PendulumParams};
//! use fuzzyloop_plant::{InitialState, Plant, PlantModel};
//! use nalgebra::SVector;
//! let p = PendulumParams::default();
//! let mut pend = Pendulum::from_params(&p, &InitialState::at_rest()).unwrap();
//! pend.step(&SVector::zeros(), 1e-3, 10, 1000);
//! assert_eq!(pend.position()[0], 0.0); // hanging at rest, no input: it stays
//! assert_eq!(<Pendulum as PlantModel<1>>::NAME, "pendulum");
//! ```

use crate::bounds;
use crate::lugre::guarded_rk4;
use crate::{InitialState, NominalSpec, Plant, PlantModel, StepReport};
use fuzzyloop_control::{ControlError, KnownModel};
use fuzzyloop_params::ParamError;
use nalgebra::SVector;

type V1 = SVector<f64, 1>;

/// The pendulum's table `[plant.pendulum]`. Defaults (*chosen*): 0.5 kg at 0.3 m, Earth's g,
/// light viscous and Coulomb friction: J = 0.045 kg·m², m·g·l = 1.47 Nm (under the default
/// drive limit of 5 Nm), small-angle period 2π√(l/g) = 1.10 s, gain limit 2·J/Ts = 90 at 1 ms.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct PendulumParams {
    /// m, the point mass at the end [kg].
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::MASS.0, max = bounds::MASS.1)))]
    pub mass: f64,
    /// l, pivot to the mass [m].
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::LENGTH.0, max = bounds::LENGTH.1)))]
    pub length: f64,
    /// J_a, inertia about the pivot added to m·l² (rotor, rod) [kg·m²] (≥ 0).
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::INERTIA.1)))]
    pub added_inertia: f64,
    /// g, gravitational acceleration [m/s²] (≥ 0; 0: a horizontal pendulum).
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::GRAVITY)))]
    pub gravity: f64,
    /// b, viscous friction [Nm·s/rad] (≥ 0).
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::DAMPING)))]
    pub viscous: f64,
    /// Fc, Coulomb friction level [Nm] (≥ 0), smoothed as Fc·tanh(q̇/v_c).
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::TORQUE)))]
    pub coulomb: f64,
    /// v_c, the velocity scale of the smoothed Coulomb friction [rad/s] (> 0): the friction is
    /// 76 % of Fc at q̇ = v_c and 99.5 % at 3·v_c.
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::STRIBECK_VELOCITY.0, max = bounds::STRIBECK_VELOCITY.1)))]
    pub coulomb_velocity: f64,
}

impl Default for PendulumParams {
    fn default() -> Self {
        Self {
            mass: 0.5,
            length: 0.3,
            added_inertia: 0.0,
            gravity: 9.81,
            viscous: 0.01,
            coulomb: 0.05,
            coulomb_velocity: 0.01,
        }
    }
}

/// `value` within [min, max] in magnitude and of the sign its rule says; the key relative to
/// `[plant]`.
fn check(name: &str, value: f64, (min, max): (f64, f64), positive: bool) -> Result<(), ParamError> {
    let key = alloc::format!("pendulum.{name}");
    if positive {
        fuzzyloop_params::positive(&key, value)?;
    } else {
        fuzzyloop_params::non_negative(&key, value)?;
    }
    let lo = if positive { min } else { 0.0 };
    fuzzyloop_params::within(&key, value, lo, max, "its physical bounds")
}

impl PendulumParams {
    /// Every parameter finite, of its sign and within [`bounds`]; an error names
    /// `pendulum.<key>`.
    pub fn check(&self) -> Result<(), ParamError> {
        check("mass", self.mass, bounds::MASS, true)?;
        check("length", self.length, bounds::LENGTH, true)?;
        check("added_inertia", self.added_inertia, bounds::INERTIA, false)?;
        check("gravity", self.gravity, (0.0, bounds::GRAVITY), false)?;
        check("viscous", self.viscous, (0.0, bounds::DAMPING), false)?;
        check("coulomb", self.coulomb, (0.0, bounds::TORQUE), false)?;
        check(
            "coulomb_velocity",
            self.coulomb_velocity,
            bounds::STRIBECK_VELOCITY,
            true,
        )
    }

    /// J = m·l² + J_a [kg·m²] (m1 = m2 = J: M is constant).
    pub fn inertia(&self) -> f64 {
        self.mass * self.length * self.length + self.added_inertia
    }

    /// m·g·l [Nm]: the gravity torque amplitude, g(q) = m·g·l·sin q.
    pub fn gravity_torque(&self) -> f64 {
        self.mass * self.gravity * self.length
    }

    /// F(q̇) = b·q̇ + Fc·tanh(q̇/v_c) [Nm].
    pub fn friction(&self, qdot: f64) -> f64 {
        self.viscous * qdot + self.coulomb * libm::tanh(qdot / self.coulomb_velocity)
    }

    /// E = ½·J·q̇² + m·g·l·(1 − cos q) [J].
    pub fn energy(&self, q: f64, qdot: f64) -> f64 {
        0.5 * self.inertia() * qdot * qdot + self.gravity_torque() * (1.0 - libm::cos(q))
    }

    /// Masses and inertias times `factor` (the nominal model "off by e" is `scaled(1 + e)`):
    /// J and m·g·l scale by exactly `factor`.
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            mass: self.mass * factor,
            added_inertia: self.added_inertia * factor,
            ..*self
        }
    }
}

/// The pendulum as a plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    params: PendulumParams,
    /// (q, q̇).
    state: [f64; 2],
    inertia: f64,
    /// dt × this = the substeps asked for: the fastest rate of the linearised dynamics,
    /// √(m g l/J) (gravity) + (b + Fc/v_c)/J (friction, at its steepest, q̇ = 0) [1/s].
    rate: f64,
}

impl Pendulum {
    /// The state (q, q̇).
    pub fn state(&self) -> [f64; 2] {
        self.state
    }

    /// The parameters.
    pub fn params(&self) -> &PendulumParams {
        &self.params
    }

    /// Mechanical energy at the current state [J].
    pub fn energy(&self) -> f64 {
        self.params.energy(self.state[0], self.state[1])
    }

    /// ẋ = (q̇, (u − F(q̇) − m g l sin q)/J).
    #[inline]
    fn derivative(&self, x: &[f64; 2], u: f64) -> [f64; 2] {
        let p = &self.params;
        let torque = u - p.friction(x[1]) - p.gravity_torque() * libm::sin(x[0]);
        [x[1], torque / self.inertia]
    }
}

impl Plant<1> for Pendulum {
    fn position(&self) -> V1 {
        V1::from([self.state[0]])
    }
    fn velocity(&self) -> V1 {
        V1::from([self.state[1]])
    }
    fn friction(&self) -> V1 {
        V1::from([self.params.friction(self.state[1])])
    }
    /// Guarded RK4 as the other models; the demand is constant (the rate above), so at the
    /// defaults the configured substeps are used unchanged (0.11 substeps demanded at 1 ms).
    fn step(&mut self, u: &V1, dt: f64, substeps: u32, max_substeps: u32) -> StepReport {
        let u0 = u[0];
        let mut state = self.state;
        let report = guarded_rk4(
            &mut state,
            u0.is_finite(),
            dt * self.rate,
            dt,
            substeps,
            max_substeps,
            |x| self.derivative(x, u0),
        );
        self.state = state;
        report
    }
    fn inertia_lower_bound(&self) -> f64 {
        self.inertia
    }
}

/// The nominal pendulum as the controller's known part: Ĵ q̈_r + m̂ g l sin q (C = 0, no
/// friction: that is for the FLS and the robust terms).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalPendulum {
    /// Ĵ [kg·m²].
    pub inertia: f64,
    /// m̂·g·l [Nm].
    pub gravity_torque: f64,
}

impl KnownModel<1> for NominalPendulum {
    #[inline]
    fn known_part(&self, q: &V1, _qdot: &V1, _qdot_r: &V1, qddot_r: &V1) -> V1 {
        V1::from([self.inertia * qddot_r[0] + self.gravity_torque * libm::sin(q[0])])
    }

    fn inertia_lower_bound(&self) -> f64 {
        self.inertia
    }

    fn validate(&self) -> Result<(), ControlError> {
        if !(self.inertia.is_finite() && self.inertia > 0.0) {
            return Err(ControlError::NotPositive {
                name: "model_error",
                value: self.inertia,
            });
        }
        if !(self.gravity_torque.is_finite() && self.gravity_torque >= 0.0) {
            return Err(ControlError::Negative {
                name: "model_error",
                value: self.gravity_torque,
            });
        }
        Ok(())
    }
}

impl PlantModel<1> for Pendulum {
    const NAME: &'static str = "pendulum";
    const TABLE: &'static str = "pendulum";
    const DESCRIPTION: &'static str =
        "single pendulum with gravity, viscous and smoothed Coulomb friction (docs/extending.md)";
    const STATE: &'static [&'static str] = &["q", "qdot"];
    type Params = PendulumParams;
    type Nominal = NominalPendulum;

    fn validate(params: &PendulumParams) -> Result<(), ParamError> {
        params.check()
    }

    fn from_params(params: &PendulumParams, initial: &InitialState<1>) -> Result<Self, ParamError> {
        params.check()?;
        crate::model::no_internal_state(initial)?;
        let (q, qdot) = (initial.position[0], initial.velocity[0]);
        fuzzyloop_params::within(
            "initial_position[0]",
            q,
            -bounds::POSITION,
            bounds::POSITION,
            "its physical bounds",
        )?;
        fuzzyloop_params::within(
            "initial_velocity[0]",
            qdot,
            -bounds::VELOCITY,
            bounds::VELOCITY,
            "its physical bounds",
        )?;
        let inertia = params.inertia();
        let rate = libm::sqrt(params.gravity_torque() / inertia)
            + (params.viscous + params.coulomb / params.coulomb_velocity) / inertia;
        Ok(Self {
            params: *params,
            state: [q, qdot],
            inertia,
            rate,
        })
    }

    /// The plant's J and m·g·l times 1 + `controller.model_error`; `controller.known_inertia`
    /// is refused (as for the arm and the chain).
    fn nominal(
        params: &PendulumParams,
        spec: &NominalSpec<'_>,
    ) -> Result<NominalPendulum, ParamError> {
        crate::model::no_known_inertia(spec, "pendulum")?;
        let e = crate::model::model_error(spec)?;
        let p = params.scaled(1.0 + e);
        let nominal = NominalPendulum {
            inertia: p.inertia(),
            gravity_torque: p.gravity_torque(),
        };
        nominal.validate().map_err(|_| {
            ParamError::new(
                "model_error",
                e,
                "the scaled nominal pendulum must have a finite, positive inertia",
            )
        })?;
        Ok(nominal)
    }

    fn inertia_lower_bound_of(params: &PendulumParams) -> f64 {
        match params.check() {
            Ok(()) => params.inertia(),
            Err(_) => f64::NAN,
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::borrow::ToOwned;

    #[test]
    fn validation_names_the_key() {
        let bad = |f: fn(&mut PendulumParams)| {
            let mut p = PendulumParams::default();
            f(&mut p);
            <Pendulum as PlantModel<1>>::validate(&p)
                .unwrap_err()
                .key()
                .to_owned()
        };
        assert_eq!(bad(|p| p.mass = 0.0), "pendulum.mass");
        assert_eq!(bad(|p| p.length = f64::NAN), "pendulum.length");
        assert_eq!(bad(|p| p.viscous = -1.0), "pendulum.viscous");
        assert_eq!(
            bad(|p| p.coulomb_velocity = 0.0),
            "pendulum.coulomb_velocity"
        );
        assert_eq!(bad(|p| p.gravity = 1e3), "pendulum.gravity");
        let z = InitialState {
            internal: [0.1],
            ..InitialState::at_rest()
        };
        let e = Pendulum::from_params(&PendulumParams::default(), &z).unwrap_err();
        assert_eq!(e.key(), "initial_bristle[0]");
    }

    #[test]
    fn nominal_scales_and_refuses_known_inertia() {
        let p = PendulumParams::default();
        let spec = NominalSpec {
            model_error: Some(0.2),
            known_inertia: None,
        };
        let n = Pendulum::nominal(&p, &spec).unwrap();
        assert!((n.inertia - 1.2 * p.inertia()).abs() < 1e-15);
        assert!((n.gravity_torque - 1.2 * p.gravity_torque()).abs() < 1e-15);
        let k = n.known_part(
            &V1::from([0.5]),
            &V1::zeros(),
            &V1::zeros(),
            &V1::from([2.0]),
        );
        assert_eq!(k[0], n.inertia * 2.0 + n.gravity_torque * libm::sin(0.5));
        let ji = [0.1];
        let spec = NominalSpec {
            model_error: None,
            known_inertia: Some(&ji),
        };
        assert_eq!(
            Pendulum::nominal(&p, &spec).unwrap_err().key(),
            "known_inertia"
        );
        assert_eq!(Pendulum::inertia_lower_bound_of(&p), p.inertia());
    }

    #[test]
    fn bad_input_is_a_fault_and_keeps_the_state() {
        let init = InitialState {
            position: [0.3],
            ..InitialState::at_rest()
        };
        let mut pend = Pendulum::from_params(&PendulumParams::default(), &init).unwrap();
        let r = pend.step(&V1::from([f64::NAN]), 1e-3, 10, 1000);
        assert!(r.fault && r.substeps == 0);
        assert_eq!(pend.state(), [0.3, 0.0]);
        let r = pend.step(&V1::zeros(), 1e-3, 10, 1000);
        assert_eq!((r.substeps, r.fault, r.budget_hit), (10, false, false));
    }
}
