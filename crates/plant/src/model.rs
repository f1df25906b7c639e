//! What makes a plant model selectable by `plant.model`: the [`PlantModel`] trait. A model is
//! one file of this crate (its dynamics, its parameter table, its nominal model for the
//! controller) plus one line of the registry (`fuzzyloop_config::registry`); nothing else in
//! the workspace names it (docs/extending.md).
//!
//! ```
//! use fuzzyloop_plant::{DcMotorLuGre, InitialState, Plant, PlantModel};
//! let params = <DcMotorLuGre as PlantModel<1>>::Params::default();
//! <DcMotorLuGre as PlantModel<1>>::validate(&params).unwrap();
//! let motor = DcMotorLuGre::from_params(&params, &InitialState::at_rest()).unwrap();
//! assert_eq!(motor.position()[0], 0.0);
//! assert_eq!(<DcMotorLuGre as PlantModel<1>>::NAME, "dc_motor_lugre");
//! ```

use crate::Plant;
use fuzzyloop_control::KnownModel;
use fuzzyloop_params::ParamError;

/// The initial state x(0) common to every model, per joint: q(0), q̇(0) and the internal
/// friction state z(0) (LuGre's bristle deflection; models without one require 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialState<const N: usize> {
    /// q(0) [rad].
    pub position: [f64; N],
    /// q̇(0) [rad/s].
    pub velocity: [f64; N],
    /// z(0) [rad] (`plant.initial_bristle`).
    pub internal: [f64; N],
}

impl<const N: usize> InitialState<N> {
    /// At rest at the origin.
    pub const fn at_rest() -> Self {
        Self {
            position: [0.0; N],
            velocity: [0.0; N],
            internal: [0.0; N],
        }
    }
}

/// How far the controller's nominal model is off the plant (`[controller]` keys).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NominalSpec<'a> {
    /// `controller.model_error` e: every mass and inertia times 1 + e (absent: 0).
    pub model_error: Option<f64>,
    /// `controller.known_inertia`: the inertia per joint the controller believes, for models
    /// whose nominal model is a diagonal inertia (the motor; absent: the plant's).
    pub known_inertia: Option<&'a [f64]>,
}

/// A plant model the emulator can run and the controller can know: n = N joints, a parameter
/// table `[plant.<TABLE>]`, and a nominal model for the controller's known part of f(x) (4.4).
pub trait PlantModel<const N: usize>: Plant<N> + Send + Sized + 'static {
    /// The `plant.model` value.
    const NAME: &'static str;
    /// The key of its parameter table under `[plant]`.
    const TABLE: &'static str;
    /// n, the degrees of freedom (= N; the registry dispatches this n).
    const DOF: usize = N;
    /// One line for `config keys`, docs and error messages.
    const DESCRIPTION: &'static str;
    /// The state layout per joint, in the order of the model's state vector (`["q", "qdot",
    /// "z"]`): a model without `"z"` has no internal friction state and refuses a non-zero
    /// `plant.initial_bristle`.
    const STATE: &'static [&'static str];

    /// The parameter table (serde: defaults for absent keys, unknown keys refused).
    type Params: core::fmt::Debug
        + Clone
        + PartialEq
        + Default
        + serde::Serialize
        + serde::de::DeserializeOwned
        + Send
        + Sync
        + 'static;

    /// The controller's known part of f(x) (4.4) for this plant, with nominal parameters.
    type Nominal: KnownModel<N> + core::fmt::Debug + Clone + Copy + PartialEq + Send + 'static;

    /// Check the table; an error's key is relative to `[plant]` (`motor.inertia`,
    /// `arm.friction[1].stiction`).
    fn validate(params: &Self::Params) -> Result<(), ParamError>;

    /// The model at x(0); errors as [`validate`](Self::validate), the initial state's under
    /// `initial_position[j]`, `initial_velocity[j]`, `initial_bristle[j]`.
    fn from_params(params: &Self::Params, initial: &InitialState<N>) -> Result<Self, ParamError>;

    /// The controller's nominal model; an error's key is relative to `[controller]`
    /// (`model_error`, `known_inertia[0]`).
    fn nominal(params: &Self::Params, spec: &NominalSpec<'_>) -> Result<Self::Nominal, ParamError>;

    /// m1 of m1·I ≤ M(q) of the plant with these parameters (the gain limit 2·m1/Ts of
    /// paper.md §4 when the controller has no model of its own).
    fn inertia_lower_bound_of(params: &Self::Params) -> f64;
}

/// The model has no internal friction state: z(0) must be 0.
pub fn no_internal_state<const N: usize>(initial: &InitialState<N>) -> Result<(), ParamError> {
    for (j, z) in initial.internal.iter().enumerate() {
        if *z != 0.0 {
            return Err(ParamError::new(
                alloc::format!("initial_bristle[{j}]"),
                z,
                "this model has no internal friction state: must be 0 (or absent)",
            ));
        }
    }
    Ok(())
}

/// `controller.known_inertia` is only for models whose nominal model is a diagonal inertia.
pub fn no_known_inertia(spec: &NominalSpec<'_>, model: &str) -> Result<(), ParamError> {
    match spec.known_inertia {
        Some(v) => Err(ParamError::new(
            "known_inertia",
            v,
            alloc::format!(
                "only for plant.model = \"dc_motor_lugre\"; the {model}'s known model is set by controller.model_error"
            ),
        )),
        None => Ok(()),
    }
}

/// `controller.model_error` e (absent = 0), checked: finite and > −1.
pub fn model_error(spec: &NominalSpec<'_>) -> Result<f64, ParamError> {
    let e = spec.model_error.unwrap_or(0.0);
    if e.is_finite() && e > -1.0 {
        Ok(e)
    } else {
        Err(ParamError::new(
            "model_error",
            e,
            "must be finite and > -1 (masses and inertias times 1 + model_error)",
        ))
    }
}

/// A [`PlantError`](crate::PlantError) of a model's parameters as a [`ParamError`] under its
/// key relative to `[plant]`: the initial state under `initial_*[j]`, everything else where
/// `key_of(name, joint)` puts it (the model knows its table's layout).
pub fn plant_param_error(
    e: crate::PlantError,
    key_of: impl Fn(&'static str, Option<usize>) -> alloc::string::String,
) -> ParamError {
    use crate::PlantError;
    use alloc::format;
    let j = e.joint();
    let key = match e.parameter() {
        "q0" => format!("initial_position[{}]", j.unwrap_or(0)),
        "qdot0" => format!("initial_velocity[{}]", j.unwrap_or(0)),
        "z0" => format!("initial_bristle[{}]", j.unwrap_or(0)),
        name => key_of(name, j),
    };
    let rule = match e {
        PlantError::NotPositive { .. } | PlantError::JointNotPositive { .. } => {
            fuzzyloop_params::RULE_POSITIVE.into()
        }
        PlantError::Negative { .. } => fuzzyloop_params::RULE_NON_NEGATIVE.into(),
        PlantError::NotFinite { .. } => fuzzyloop_params::RULE_FINITE.into(),
        PlantError::StictionBelowCoulomb { fc, .. } => {
            let coulomb = key_of("coulomb", j);
            format!("must be >= plant.{coulomb} ({fc})")
        }
        PlantError::OutOfRange { min, max, .. } => physical_rule(min, max),
    };
    ParamError::new(key, e.value(), rule)
}

/// The rule of a parameter outside its physical bounds ([`crate::bounds`]).
fn physical_rule(min: f64, max: f64) -> alloc::string::String {
    use alloc::format;
    if min > 0.0 {
        format!("must be within its physical bounds: |value| in [{min:e}, {max:e}]")
    } else {
        format!("must be within its physical bounds: |value| <= {max:e}")
    }
}

/// x(0) as the interleaved state array [q…, q̇…, z…] of an N-joint model with S = 3N.
pub fn initial_state_array<const N: usize, const S: usize>(initial: &InitialState<N>) -> [f64; S] {
    debug_assert_eq!(S, 3 * N);
    core::array::from_fn(|k| match k / N {
        0 => initial.position[k % N],
        1 => initial.velocity[k % N],
        _ => initial.internal[k % N],
    })
}
