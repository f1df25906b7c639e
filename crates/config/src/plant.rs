//! `[plant]`: the emulated plant. The keys every model has (initial state, drive limit, the
//! sensor and drive models of "HIL realism") are here; each model's own parameters are its
//! table `[plant.<table>]`, owned by the model's file in the plant crate and listed once in
//! the [registry](crate::registry).

use crate::error::{invalid, joints, param_error, ConfigError, RULE_NON_NEGATIVE, RULE_POSITIVE};
use crate::registry::same_str;
use fuzzyloop_plant::hil::{DriveParams, HilError, SensorParams, VelocitySensor};
use fuzzyloop_plant::{validate_drive_limit, InitialState, PlantError, DEFAULT_DRIVE_LIMIT};
use serde::{Deserialize, Serialize};

/// What the sensor sends as q̇ (`plant.sensor.velocity`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum VelocitySensorKind {
    /// A tachometer: q̇ with noise of σ = `velocity_noise` (0: exact).
    Tachometer,
    /// No velocity sensor: the controller must estimate q̇ (`controller.velocity.estimator`).
    None,
}

/// The plant emulator's sensor model (`[plant.sensor]`, docs/architecture.md "HIL realism";
/// `fuzzyloop_plant::hil::SensorParams`). Everything off by default: the exact q and q̇.
/// One setting for every joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Encoder counts per revolution [1/rev]; 0 = no quantisation. q is measured in steps of
    /// 2π/counts rad.
    pub counts_per_rev: u32,
    /// σ of additive Gaussian noise on q, before quantisation [rad] (≥ 0; 0 = none).
    pub position_noise: f64,
    /// "tachometer" (q̇ sent, with `velocity_noise`) or "none" (q̇ not sent).
    pub velocity: VelocitySensorKind,
    /// σ of the tachometer's additive Gaussian noise [rad/s] (≥ 0; 0 = none).
    pub velocity_noise: f64,
    /// Seed of the noise generator (0 ..= 2^63 − 1): the same seed gives the same run.
    pub seed: u64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        let p = SensorParams::default();
        Self {
            counts_per_rev: p.counts_per_rev,
            position_noise: p.position_noise,
            velocity: match p.velocity {
                VelocitySensor::Tachometer => VelocitySensorKind::Tachometer,
                VelocitySensor::None => VelocitySensorKind::None,
            },
            velocity_noise: p.velocity_noise,
            seed: p.seed,
        }
    }
}

/// The drive's dynamics beyond `plant.drive_limit` (`[plant.drive]`,
/// `fuzzyloop_plant::hil::DriveParams`). Everything off by default. One setting for every joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// Slew-rate limit of the torque [Nm/s] (≥ 0; 0 = none).
    pub slew_rate: f64,
    /// Time constant of the first-order current (torque) loop [s] (≥ 0; 0 = none).
    pub current_lag: f64,
    /// Transport delay of the command [periods of timing.period] (0 ..= 64; 0 = none).
    pub delay_periods: u32,
}

impl Default for DriveConfig {
    fn default() -> Self {
        let p = DriveParams::default();
        Self {
            slew_rate: p.slew_rate,
            current_lag: p.current_lag,
            delay_periods: p.delay_periods,
        }
    }
}

/// A rejected sensor or drive parameter under `prefix` (`plant.sensor`, `plant.drive`).
pub(crate) fn hil_error(e: HilError, prefix: &str) -> ConfigError {
    let key = format!("{prefix}.{}", e.parameter());
    match e {
        HilError::Negative { value, .. } => invalid(&key, value, RULE_NON_NEGATIVE),
        HilError::DelayTooLong { periods } => invalid(
            &key,
            periods,
            format!(
                "must be at most {} periods (the drive's delay line)",
                fuzzyloop_plant::hil::MAX_DELAY_PERIODS
            ),
        ),
        HilError::Period { value } => invalid("timing.period", value, RULE_POSITIVE),
    }
}

/// Code generic in the plant model: `visit::<N, M>(params)` is called with the configured
/// model's type and n (see [`PlantConfig::visit`]).
pub trait PlantVisitor {
    /// What the visit returns.
    type Output;
    /// Run for model `M` of n = N with its table `params`.
    fn visit<const N: usize, M: fuzzyloop_plant::PlantModel<N>>(
        self,
        params: &M::Params,
    ) -> Self::Output;
}

/// Code generic in n: `visit::<N>()` is called with N equal to the runtime n (see
/// [`with_dof`]).
pub trait DofVisitor {
    /// What the visit returns.
    type Output;
    /// Run for n = N.
    fn visit<const N: usize>(self) -> Self::Output;
}

/// How many distinct values `v` holds (for [`SUPPORTED_DOF`], at compile time).
const fn distinct_count(v: &[usize]) -> usize {
    let mut count = 0;
    let mut i = 0;
    while i < v.len() {
        if first_at(v, i) {
            count += 1;
        }
        i += 1;
    }
    count
}

/// Whether `v[i]` does not occur before `i`.
const fn first_at(v: &[usize], i: usize) -> bool {
    let mut j = 0;
    while j < i {
        if v[j] == v[i] {
            return false;
        }
        j += 1;
    }
    true
}

/// The distinct values of `v` in order of first occurrence (`D` = [`distinct_count`]).
const fn distinct<const D: usize>(v: &[usize]) -> [usize; D] {
    let mut out = [0; D];
    let (mut i, mut k) = (0, 0);
    while i < v.len() {
        if first_at(v, i) {
            out[k] = v[i];
            k += 1;
        }
        i += 1;
    }
    out
}

macro_rules! config_plants {
    ($($table:ident : $var:ident => $ty:ty, $n:literal;)*) => {
        $(
            const _: () = assert!(
                same_str(stringify!($table), <$ty as fuzzyloop_plant::PlantModel<$n>>::TABLE),
                "a registry line's table key must be the model's TABLE"
            );
        )*

        /// Which plant model (`plant.model`), one variant per line of the registry.
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum PlantModel {
            $(
                #[doc = concat!("`", stringify!($table), "`: see the model's `DESCRIPTION`.")]
                $var,
            )*
        }

        impl PlantModel {
            /// Every registered model, in registry order.
            pub const ALL: &'static [PlantModel] = &[$(PlantModel::$var),*];

            /// Its `plant.model` value.
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$var => <$ty as fuzzyloop_plant::PlantModel<$n>>::NAME,)*
                }
            }

            /// The key of its table under `[plant]`.
            pub fn table(self) -> &'static str {
                match self {
                    $(Self::$var => stringify!($table),)*
                }
            }

            /// One line on what it is.
            pub fn description(self) -> &'static str {
                match self {
                    $(Self::$var => <$ty as fuzzyloop_plant::PlantModel<$n>>::DESCRIPTION,)*
                }
            }

            /// Degrees of freedom n.
            pub fn dof(self) -> usize {
                match self {
                    $(Self::$var => $n,)*
                }
            }

            /// The model called `name`.
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|m| m.name() == name)
            }
        }

        /// The n of every registry line, in registry order, repeats included.
        const LINE_DOF: &[usize] = &[$($n),*];
        const DISTINCT_DOF: usize = distinct_count(LINE_DOF);
        const DISTINCT: [usize; DISTINCT_DOF] = distinct::<DISTINCT_DOF>(LINE_DOF);

        /// The numbers of degrees of freedom the registry's models have (the n the engine,
        /// the samples and the services are instantiated for), each once, in registry order:
        /// two models may share an n (the motor and the pendulum, n = 1).
        pub const SUPPORTED_DOF: &[usize] = &DISTINCT;

        /// Call `v.visit::<n>()`; None for an n no registered model has.
        pub fn with_dof<V: DofVisitor>(n: usize, v: V) -> Option<V::Output> {
            $(
                if n == $n {
                    return Some(v.visit::<$n>());
                }
            )*
            None
        }

        /// The plant (paper.md §5 table for the default motor).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[derive(schemars::JsonSchema)]
        #[serde(deny_unknown_fields, default)]
        pub struct PlantConfig {
            /// The model (`dc_motor_lugre`, `two_link_arm`, … : `fuzzyloop config keys plant`).
            pub model: PlantModel,
            /// q(0) per joint [rad].
            pub initial_position: Vec<f64>,
            /// q̇(0) per joint [rad/s].
            pub initial_velocity: Vec<f64>,
            /// z(0) per joint [rad]: the internal friction state of models that have one
            /// (LuGre's bristle deflection); 0 for the others.
            pub initial_bristle: Vec<f64>,
            /// The drive's own symmetric torque limit per joint [Nm] (finite, > 0; default
            /// [5.0]): the plant applies at most ±drive_limit whatever the controller sends.
            pub drive_limit: Vec<f64>,
            /// The sensor model (encoder, noise, tachometer); off by default.
            pub sensor: SensorConfig,
            /// The drive's delay, slew-rate limit and current lag; off by default.
            pub drive: DriveConfig,
            $(
                #[doc = concat!("`[plant.", stringify!($table), "]`, the parameters of `plant.model = ` its name; absent = its defaults (filled in for the selected model when the file is loaded, so that `config print` shows them). Only the selected model's table may be given.")]
                #[serde(skip_serializing_if = "Option::is_none")]
                pub $table: Option<<$ty as fuzzyloop_plant::PlantModel<$n>>::Params>,
            )*
        }

        impl Default for PlantConfig {
            fn default() -> Self {
                Self {
                    model: PlantModel::ALL[0],
                    initial_position: vec![0.0],
                    initial_velocity: vec![0.0],
                    initial_bristle: vec![0.0],
                    drive_limit: vec![DEFAULT_DRIVE_LIMIT],
                    sensor: SensorConfig::default(),
                    drive: DriveConfig::default(),
                    $($table: None,)*
                }
            }
        }

        impl PlantConfig {
            /// Run `v` for the configured model with its table (its defaults when absent).
            pub fn visit<V: PlantVisitor>(&self, v: V) -> V::Output {
                match self.model {
                    $(
                        PlantModel::$var => match &self.$table {
                            Some(p) => v.visit::<$n, $ty>(p),
                            None => v.visit::<$n, $ty>(&Default::default()),
                        },
                    )*
                }
            }

            /// Make the selected model's table explicit ([`Config::fill_model_defaults`](crate::Config::fill_model_defaults)).
            pub fn fill_model_defaults(&mut self) {
                match self.model {
                    $(
                        PlantModel::$var => {
                            if self.$table.is_none() {
                                self.$table = Some(Default::default());
                            }
                        }
                    )*
                }
            }

            /// Every model's table, its defaults where absent (the key reference lists them
            /// all).
            pub(crate) fn fill_every_table(&mut self) {
                $(
                    if self.$table.is_none() {
                        self.$table = Some(Default::default());
                    }
                )*
            }

            /// Only the selected model's table may be given: another model's table is a
            /// mistake (it would be silently ignored).
            pub(crate) fn check_tables(&self) -> Result<(), ConfigError> {
                $(
                    if self.model != PlantModel::$var && self.$table.is_some() {
                        return Err(invalid(
                            concat!("plant.", stringify!($table)),
                            PlantModel::$var.name(),
                            format!(
                                "is the table of plant.model = \"{}\", but plant.model = \"{}\": remove it or select that model",
                                PlantModel::$var.name(),
                                self.model.name()
                            ),
                        ));
                    }
                )*
                Ok(())
            }
        }
    };
}

crate::plant_models!(config_plants);

crate::by_name!(PlantModel, "plant model");

impl PlantConfig {
    /// x(0) for n = N from `initial_position`, `initial_velocity`, `initial_bristle` (one
    /// value per joint each; finite); an error names the key.
    pub fn initial_state<const N: usize>(&self) -> Result<InitialState<N>, ConfigError> {
        let get = |key: &str, v: &[f64]| -> Result<[f64; N], ConfigError> {
            joints(key, v, N)?;
            for (j, x) in v.iter().enumerate() {
                if !x.is_finite() {
                    return Err(invalid(
                        &format!("{key}[{j}]"),
                        x,
                        crate::error::RULE_FINITE,
                    ));
                }
            }
            Ok(core::array::from_fn(|j| v[j]))
        };
        Ok(InitialState {
            position: get("plant.initial_position", &self.initial_position)?,
            velocity: get("plant.initial_velocity", &self.initial_velocity)?,
            internal: get("plant.initial_bristle", &self.initial_bristle)?,
        })
    }

    /// The configured model's table checked ([`fuzzyloop_plant::PlantModel::validate`]) and
    /// built at x(0), so that every parameter and the initial state are checked once; an
    /// error names the key.
    pub fn check_model(&self) -> Result<(), ConfigError> {
        struct Check<'a>(&'a PlantConfig);
        impl PlantVisitor for Check<'_> {
            type Output = Result<(), ConfigError>;
            fn visit<const N: usize, M: fuzzyloop_plant::PlantModel<N>>(
                self,
                params: &M::Params,
            ) -> Self::Output {
                M::validate(params).map_err(|e| param_error(e, "plant"))?;
                let initial = self.0.initial_state::<N>()?;
                M::from_params(params, &initial).map_err(|e| param_error(e, "plant"))?;
                Ok(())
            }
        }
        self.check_tables()?;
        self.visit(Check(self))
    }

    /// m1 of m1·I ≤ M(q) of the configured plant (for the gain limit 2·m1/Ts).
    pub fn inertia_lower_bound(&self) -> f64 {
        struct M1;
        impl PlantVisitor for M1 {
            type Output = f64;
            fn visit<const N: usize, M: fuzzyloop_plant::PlantModel<N>>(
                self,
                params: &M::Params,
            ) -> f64 {
                M::inertia_lower_bound_of(params)
            }
        }
        self.visit(M1)
    }

    /// The drive limit of a plant with n joints, checked by
    /// `fuzzyloop_plant::validate_drive_limit`; an error names the key.
    pub fn drive_limit<const N: usize>(&self) -> Result<[f64; N], ConfigError> {
        joints("plant.drive_limit", &self.drive_limit, N)?;
        validate_drive_limit(&self.drive_limit).map_err(|e| match e {
            PlantError::JointNotPositive { joint, value, .. } => {
                invalid(&format!("plant.drive_limit[{joint}]"), value, RULE_POSITIVE)
            }
            e => invalid("plant.drive_limit", e.value(), e.to_string()),
        })?;
        Ok(core::array::from_fn(|j| self.drive_limit[j]))
    }

    /// The sensor model, checked by `SensorParams::validate`; an error names the
    /// `plant.sensor.` key.
    pub fn sensor_params(&self) -> Result<SensorParams, ConfigError> {
        let c = &self.sensor;
        if c.seed > i64::MAX as u64 {
            return Err(invalid(
                "plant.sensor.seed",
                c.seed,
                "must be at most 2^63 - 1 (a TOML integer)",
            ));
        }
        let p = SensorParams {
            counts_per_rev: c.counts_per_rev,
            position_noise: c.position_noise,
            velocity: match c.velocity {
                VelocitySensorKind::Tachometer => VelocitySensor::Tachometer,
                VelocitySensorKind::None => VelocitySensor::None,
            },
            velocity_noise: c.velocity_noise,
            seed: c.seed,
        };
        p.validate().map_err(|e| hil_error(e, "plant.sensor"))?;
        Ok(p)
    }

    /// The drive's dynamics, checked by `DriveParams::validate`; an error names the
    /// `plant.drive.` key.
    pub fn drive_params(&self) -> Result<DriveParams, ConfigError> {
        let c = &self.drive;
        let p = DriveParams {
            slew_rate: c.slew_rate,
            current_lag: c.current_lag,
            delay_periods: c.delay_periods,
        };
        p.validate().map_err(|e| hil_error(e, "plant.drive"))?;
        Ok(p)
    }
}

#[cfg(test)]
mod dof_tests {
    use super::*;

    #[test]
    fn supported_dof_lists_each_n_once_in_registry_order() {
        const V: &[usize] = &[1, 2, 6, 1, 2];
        assert_eq!(distinct_count(V), 3);
        assert_eq!(distinct::<3>(V), [1, 2, 6]);
        for (i, n) in SUPPORTED_DOF.iter().enumerate() {
            assert!(!SUPPORTED_DOF[..i].contains(n), "{SUPPORTED_DOF:?}");
        }
        for m in PlantModel::ALL {
            assert!(SUPPORTED_DOF.contains(&m.dof()));
        }
    }
}
