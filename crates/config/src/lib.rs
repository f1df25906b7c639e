//! One TOML file describes a whole run: timing, plant, controller, trajectory, real-time
//! setup, IPC and logging. Every key has a default, and the defaults are exactly paper.md's,
//! so an empty file (or none) is the paper run.
//!
//! The numbers are not kept here: each default is taken from the crate that owns the
//! parameter (`fuzzyloop_plant::MotorParams::default`, `fuzzyloop_control::defaults`,
//! `fuzzyloop_trajectory::{FilterPoles, Reference}::default`), and each rule on a value is
//! that crate's `validate`; this crate checks the shape of the file (one value per joint, one
//! entry per rule) and maps the domain errors to its dotted keys. Only run-level settings
//! (duration, budgets, real-time setup, IPC, logging) are defined here.
//!
//! ```
//! let cfg = fuzzyloop_config::Config::from_toml_str("[controller]\nk = [0.2]\n").unwrap();
//! assert_eq!(cfg.controller.k, vec![0.2]);
//! assert_eq!(cfg.timing.period, 1e-3);
//! let err = fuzzyloop_config::Config::from_toml_str("[controller]\ndelta1 = 0.0\n").unwrap_err();
//! assert!(err.to_string().contains("controller.delta1"));
//! ```

use fuzzyloop_control::velocity::{VelocityEstimation, DEFAULT_ALPHA, DEFAULT_BETA};
use fuzzyloop_control::{
    defaults as law_defaults, validate_nominal_weights, validate_output_limit, BoundEstimation,
    ControlError, EstimatorParams, Gains, KnownInertia, KnownModel,
};
use fuzzyloop_fls::{FlsError, FuzzyBasis, PerJointBasis, Rule};
use fuzzyloop_plant::hil::{DriveParams, HilError, SensorParams, VelocitySensor};
use fuzzyloop_plant::{
    validate_drive_limit, ArmDynamics, ArmParams, ChainDynamics, ChainParams, JointFriction, LuGre,
    MotorParams, PlantError, CHAIN_DOF, DEFAULT_DRIVE_LIMIT,
};
use fuzzyloop_trajectory::{
    FilterPoles, Reference, TrajectoryError, DEFAULT_PHASE, DEFAULT_STEP_TIME,
};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// A rejected configuration: which key, what value, which rule it breaks.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}")]
    Read {
        /// The path given.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, or a value of the wrong type.
    #[error("invalid config{}: {message}", path.as_ref().map(|p| format!(" {p}")).unwrap_or_default())]
    Parse {
        /// The file, if any.
        path: Option<String>,
        /// The parser's message (names the key and line).
        message: String,
    },
    /// A value breaks a rule.
    #[error("invalid config: `{key}` = {value}: {rule}")]
    Invalid {
        /// Dotted key, e.g. `controller.delta1`.
        key: String,
        /// The offending value as written.
        value: String,
        /// The rule it breaks.
        rule: String,
    },
    /// A value of a file breaks a rule: [`ConfigError::Invalid`] with the file and the line
    /// of the key (none when the key is not in the file: its default breaks the rule).
    #[error("invalid config {path}{}: {}", line.map(|l| format!(" line {l}")).unwrap_or_else(|| " (the key is not in the file: its default)".into()), invalid.to_string().trim_start_matches("invalid config: "))]
    InFile {
        /// The file.
        path: String,
        /// 1-based line of the key, table or array that holds the value.
        line: Option<usize>,
        /// The rule broken (an [`ConfigError::Invalid`]).
        invalid: Box<ConfigError>,
    },
}

mod locate;

fn invalid(key: &str, value: impl std::fmt::Debug, rule: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        value: format!("{value:?}"),
        rule: rule.into(),
    }
}

/// A duration as the config file's strings and the command line write it — `"1ms"`, `"10s"`,
/// `"1.5s"`, `"2m"`, `"100us"` (humantime) — in seconds. A unit is required: a bare `5` is
/// refused (the config file's plain numbers are seconds; see [`seconds`]).
pub fn parse_duration(s: &str) -> Result<f64, String> {
    let t = s.trim();
    if !t.is_empty() && t.parse::<f64>().is_ok() {
        return Err(format!(
            "invalid duration {s:?}: give a unit, e.g. {t}s or {t}ms"
        ));
    }
    humantime::parse_duration(t)
        .map(|d| d.as_secs_f64())
        .map_err(|e| format!("invalid duration {s:?}: {e} (use e.g. 10s, 500ms, 100us, 2m)"))
}

/// serde: a duration key of the file, seconds as a number (`period = 0.001`) or a string of
/// [`parse_duration`] (`period = "1ms"`). Written back as seconds.
fn seconds<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Secs {
        Number(f64),
        Text(String),
    }
    match Secs::deserialize(d)? {
        Secs::Number(v) => Ok(v),
        Secs::Text(t) => parse_duration(&t).map_err(serde::de::Error::custom),
    }
}

/// A whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Loop period, duration, integrator.
    pub timing: Timing,
    /// The emulated plant.
    pub plant: PlantConfig,
    /// The control law.
    pub controller: ControllerConfig,
    /// The desired trajectory.
    pub trajectory: TrajectoryConfig,
    /// Real-time setup of the processes.
    pub rt: RtConfig,
    /// Shared-memory transport.
    pub ipc: IpcConfig,
    /// Where and how the logger writes.
    pub logging: LoggingConfig,
}

/// Timing of the loop (paper.md §5: Ts = 1 ms, 10 s run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Ts [s] (a number of seconds or a string such as "1ms").
    #[serde(deserialize_with = "seconds")]
    pub period: f64,
    /// Length of a run [s] (a number of seconds or a string such as "10s").
    #[serde(deserialize_with = "seconds")]
    pub duration: f64,
    /// RK4 substeps of the plant per period (≥ 1; default 10).
    pub substeps: u32,
    /// Most RK4 substeps the plant may take in one period when its dynamics demand more than
    /// `substeps` (stiff bristle state at high speed); a period that needs more is integrated
    /// with this many and counted (≥ `substeps`; default 1000).
    pub max_substeps: u32,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            period: law_defaults::PERIOD,
            // The length of the paper's run (Figs 1–4): a property of the run, not of a model.
            duration: 10.0,
            substeps: fuzzyloop_plant::DEFAULT_SUBSTEPS,
            max_substeps: fuzzyloop_plant::DEFAULT_MAX_SUBSTEPS,
        }
    }
}

/// Which plant model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantModel {
    /// DC motor with gearbox and LuGre friction (5.1)–(5.4), n = 1.
    DcMotorLugre,
    /// 2-link planar arm (docs/arm.md), n = 2: parameters under `[plant.arm]`, initial state
    /// and drive limit in the per-joint `plant.initial_*` / `plant.drive_limit` keys.
    TwoLinkArm,
    /// The synthetic 6-joint chain (docs/arm.md, "The 6-joint chain"), n = 6: parameters under
    /// `[plant.chain]`, initial state and drive limit in the per-joint keys.
    SerialChain,
}

impl PlantModel {
    /// Degrees of freedom n.
    pub fn dof(self) -> usize {
        match self {
            Self::DcMotorLugre => 1,
            Self::TwoLinkArm => 2,
            Self::SerialChain => CHAIN_DOF,
        }
    }
}

/// Friction model of one arm joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrictionKind {
    /// LuGre (5.2)–(5.4): `sigma0`, `sigma1`, `sigma2`, `coulomb`, `stiction`,
    /// `stribeck_velocity`.
    Lugre,
    /// F = viscous·q̇ + coulomb·sgn(q̇): `viscous`, `coulomb`.
    ViscousCoulomb,
}

/// One arm joint's friction (`[[plant.arm.friction]]`, one table per joint). The keys a kind
/// does not use are ignored; defaults are the motor's LuGre ([`JointFriction::default`]) and
/// viscous = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    fn from_friction(f: &JointFriction) -> Self {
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

    /// The plant crate's friction of this joint (checked by the caller).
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

/// The 2-link arm's parameters (`[plant.arm]`, used when `plant.model = "two_link_arm"`).
/// Defaults: `fuzzyloop_plant::ArmParams::default()` (the Pelican arm, LuGre at both joints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// What the sensor sends as q̇ (`plant.sensor.velocity`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// The 6-joint chain's parameters (`[plant.chain]`, used when `plant.model =
/// "serial_chain"`). Defaults: `fuzzyloop_plant::ChainParams::default()`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChainConfig {
    /// Diagonal inertias Dᵢ [kg·m²], one per joint.
    pub inertia: Vec<f64>,
    /// ρ of the coupling K_ij = ρ^|i−j| (0 ≤ ρ < 1).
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

/// The drive's dynamics beyond `plant.drive_limit` (`[plant.drive]`,
/// `fuzzyloop_plant::hil::DriveParams`). Everything off by default. One setting for every joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
fn hil_error(e: HilError, prefix: &str) -> ConfigError {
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

/// The plant (paper.md §5 table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Model.
    pub model: PlantModel,
    /// J [kg·m²].
    pub inertia: f64,
    /// σ0 [Nm/rad].
    pub sigma0: f64,
    /// σ1 [Nm·s/rad].
    pub sigma1: f64,
    /// σ2 [Nm·s/rad].
    pub sigma2: f64,
    /// Fc [Nm].
    pub coulomb: f64,
    /// Fs [Nm].
    pub stiction: f64,
    /// vs [rad/s].
    pub stribeck_velocity: f64,
    /// q(0) per joint [rad].
    pub initial_position: Vec<f64>,
    /// q̇(0) per joint [rad/s].
    pub initial_velocity: Vec<f64>,
    /// z(0) per joint [rad].
    pub initial_bristle: Vec<f64>,
    /// The drive's own symmetric torque limit per joint [Nm] (finite, > 0; default [5.0]): the
    /// plant applies at most ±drive_limit whatever the controller sends.
    pub drive_limit: Vec<f64>,
    /// The sensor model (encoder, noise, tachometer); off by default.
    pub sensor: SensorConfig,
    /// The drive's delay, slew-rate limit and current lag; off by default.
    pub drive: DriveConfig,
    /// The arm's parameters (`model = "two_link_arm"`); absent = [`ArmConfig::default`].
    /// Not printed when absent, so the motor's file is unchanged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm: Option<ArmConfig>,
    /// The chain's parameters (`model = "serial_chain"`); absent = [`ChainConfig::default`].
    /// Not printed when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chain: Option<ChainConfig>,
}

impl Default for PlantConfig {
    fn default() -> Self {
        let m = MotorParams::default();
        let f = m.friction;
        Self {
            model: PlantModel::DcMotorLugre,
            inertia: m.inertia,
            sigma0: f.sigma0,
            sigma1: f.sigma1,
            sigma2: f.sigma2,
            coulomb: f.coulomb,
            stiction: f.stiction,
            stribeck_velocity: f.stribeck_velocity,
            initial_position: vec![m.initial[0]],
            initial_velocity: vec![m.initial[1]],
            initial_bristle: vec![m.initial[2]],
            drive_limit: vec![DEFAULT_DRIVE_LIMIT],
            sensor: SensorConfig::default(),
            drive: DriveConfig::default(),
            arm: None,
            chain: None,
        }
    }
}

impl PlantConfig {
    /// The DC motor's parameters (`model = "dc_motor_lugre"`, n = 1), checked by
    /// [`MotorParams::validate`]; an error names the key.
    pub fn motor_params(&self) -> Result<MotorParams, ConfigError> {
        const N: usize = 1;
        joints("plant.initial_position", &self.initial_position, N)?;
        joints("plant.initial_velocity", &self.initial_velocity, N)?;
        joints("plant.initial_bristle", &self.initial_bristle, N)?;
        let m = MotorParams {
            inertia: self.inertia,
            friction: LuGre {
                sigma0: self.sigma0,
                sigma1: self.sigma1,
                sigma2: self.sigma2,
                coulomb: self.coulomb,
                stiction: self.stiction,
                stribeck_velocity: self.stribeck_velocity,
            },
            initial: [
                self.initial_position[0],
                self.initial_velocity[0],
                self.initial_bristle[0],
            ],
        };
        m.validate().map_err(plant_error)?;
        Ok(m)
    }

    /// The arm's parameters (`model = "two_link_arm"`, n = 2) from `[plant.arm]` (or its
    /// defaults) and the per-joint initial state, checked by [`ArmParams::validate`]; an error
    /// names the key (`plant.arm.mass[1]`, `plant.arm.friction[0].stiction`, ...).
    pub fn arm_params(&self) -> Result<ArmParams, ConfigError> {
        const N: usize = 2;
        joints("plant.initial_position", &self.initial_position, N)?;
        joints("plant.initial_velocity", &self.initial_velocity, N)?;
        joints("plant.initial_bristle", &self.initial_bristle, N)?;
        let default = ArmConfig::default();
        let a = self.arm.as_ref().unwrap_or(&default);
        joints("plant.arm.mass", &a.mass, N)?;
        joints("plant.arm.length", &a.length, N)?;
        joints("plant.arm.com_distance", &a.com_distance, N)?;
        joints("plant.arm.inertia", &a.inertia, N)?;
        if a.friction.len() != N {
            return Err(invalid(
                "plant.arm.friction",
                &a.friction,
                format!(
                    "needs one table per joint: the plant has n = {N}, {} given",
                    a.friction.len()
                ),
            ));
        }
        let two = |v: &[f64]| [v[0], v[1]];
        let p = ArmParams {
            dynamics: ArmDynamics {
                mass: two(&a.mass),
                length: two(&a.length),
                com_distance: two(&a.com_distance),
                inertia: two(&a.inertia),
                g: a.gravity,
            },
            friction: [a.friction[0].friction(), a.friction[1].friction()],
            initial: [
                self.initial_position[0],
                self.initial_position[1],
                self.initial_velocity[0],
                self.initial_velocity[1],
                self.initial_bristle[0],
                self.initial_bristle[1],
            ],
        };
        p.validate().map_err(arm_error)?;
        Ok(p)
    }

    /// The chain's parameters (`model = "serial_chain"`, n = 6) from `[plant.chain]` (or its
    /// defaults) and the per-joint initial state, checked by [`ChainParams::validate`]; an
    /// error names the key (`plant.chain.inertia[4]`, `plant.chain.friction[2].stiction`, ...).
    pub fn chain_params(&self) -> Result<ChainParams, ConfigError> {
        const N: usize = CHAIN_DOF;
        joints("plant.initial_position", &self.initial_position, N)?;
        joints("plant.initial_velocity", &self.initial_velocity, N)?;
        joints("plant.initial_bristle", &self.initial_bristle, N)?;
        let default = ChainConfig::default();
        let c = self.chain.as_ref().unwrap_or(&default);
        joints("plant.chain.inertia", &c.inertia, N)?;
        joints("plant.chain.gravity_torque", &c.gravity_torque, N)?;
        if c.friction.len() != N {
            return Err(invalid(
                "plant.chain.friction",
                &c.friction,
                format!(
                    "needs one table per joint: the plant has n = {N}, {} given",
                    c.friction.len()
                ),
            ));
        }
        let mut initial = [0.0; 3 * N];
        for j in 0..N {
            initial[j] = self.initial_position[j];
            initial[N + j] = self.initial_velocity[j];
            initial[2 * N + j] = self.initial_bristle[j];
        }
        let p = ChainParams {
            dynamics: ChainDynamics {
                inertia: core::array::from_fn(|j| c.inertia[j]),
                coupling: c.coupling,
                gravity_torque: core::array::from_fn(|j| c.gravity_torque[j]),
            },
            friction: core::array::from_fn(|j| c.friction[j].friction()),
            initial,
        };
        p.validate().map_err(chain_error)?;
        Ok(p)
    }

    /// The drive limit of a plant with n joints, checked by
    /// `fuzzyloop_plant::validate_drive_limit`; an error names the key.
    pub fn drive_limit<const N: usize>(&self) -> Result<[f64; N], ConfigError> {
        joints("plant.drive_limit", &self.drive_limit, N)?;
        validate_drive_limit(&self.drive_limit).map_err(plant_error)?;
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

/// Which law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawKind {
    /// The robust fuzzy law (4.8).
    Robust,
    /// The baseline (5.5).
    Baseline,
}

/// The controller's known part of f(x) (4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KnownModelKind {
    /// The plant model's structure with the controller's parameters (motor:
    /// `controller.known_inertia`; arm and chain: the plant's scaled by 1 +
    /// `controller.model_error`).
    #[default]
    Nominal,
    /// No known part (0): m1 for the gain limit from `controller.inertia_lower_bound`.
    None,
}

/// How ρ_W and ε_N are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundsKind {
    /// Estimated on line, (4.21)–(4.24).
    Adaptive,
    /// Given as `rho_w`, `eps_n`, (4.9)–(4.10).
    Known,
}

/// How the FLS's rules cover the joints (docs/arm.md, "FLS structure").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlsConfig {
    /// grid | per_joint.
    pub structure: FlsStructure,
    /// velocity | position_velocity.
    pub input: FlsInput,
    /// Centres x̄ˡ, one list (per input) per rule [rad/s; rad for the q inputs].
    pub centres: Vec<Vec<f64>>,
    /// Widths σˡ, same shape as `centres` [rad/s; rad for the q inputs].
    pub widths: Vec<Vec<f64>>,
    /// W0, one row per joint, one column per rule [Nm].
    pub nominal_weights: Vec<Vec<f64>>,
}

impl Default for FlsConfig {
    /// The rules P, N on q̇ and W0 of `fuzzyloop_control::defaults`.
    fn default() -> Self {
        let rules = law_defaults::FLS_RULES;
        Self {
            structure: FlsStructure::Grid,
            input: FlsInput::Velocity,
            centres: rules.iter().map(|r| r.centre.to_vec()).collect(),
            widths: rules.iter().map(|r| r.width.to_vec()).collect(),
            nominal_weights: vec![law_defaults::NOMINAL_WEIGHTS.to_vec()],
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
    pub fn check<const N: usize>(&self) -> Result<(), ConfigError> {
        match (self.structure, self.input) {
            (FlsStructure::Grid, FlsInput::Velocity) => {
                self.rules::<N>()?;
            }
            (FlsStructure::Grid, FlsInput::PositionVelocity) => {
                return Err(invalid(
                    "controller.fls.input",
                    self.input,
                    "position_velocity needs controller.fls.structure = \"per_joint\" (a grid over (q_j, q̇_j) per joint); a whole-vector grid over 2n inputs is not offered",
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
    ) -> Result<PerJointBasis<N, I, MAX_RULES>, ConfigError> {
        let rules = self.centres.len();
        FuzzyBasis::<I, MAX_RULES>::check_rule_count(rules).map_err(|e| fls_error(e, self, 0))?;
        if I != self.inputs(N) / N {
            return Err(invalid(
                "controller.fls.input",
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
    fn check_shape(&self, inputs: usize) -> Result<(), ConfigError> {
        let rules = self.centres.len();
        if self.widths.len() != rules {
            return Err(invalid(
                "controller.fls.widths",
                &self.widths,
                format!(
                    "needs one entry per rule: {rules} rules, {} given",
                    self.widths.len()
                ),
            ));
        }
        for l in 0..rules {
            inputs_per_rule(
                &format!("controller.fls.centres[{l}]"),
                &self.centres[l],
                inputs,
            )?;
            inputs_per_rule(
                &format!("controller.fls.widths[{l}]"),
                &self.widths[l],
                inputs,
            )?;
        }
        Ok(())
    }

    /// The rules of `structure = "grid"`, each checked by [`Rule::new`], their number by
    /// [`FuzzyBasis::check_rule_count`] (capacity [`MAX_RULES`]); an error names the key.
    pub fn rules<const N: usize>(&self) -> Result<Vec<Rule<N>>, ConfigError> {
        let rules = self.centres.len();
        FuzzyBasis::<N, MAX_RULES>::check_rule_count(rules).map_err(|e| fls_error(e, self, 0))?;
        if self.widths.len() != rules {
            return Err(invalid(
                "controller.fls.widths",
                &self.widths,
                format!(
                    "needs one entry per rule: {rules} rules, {} given",
                    self.widths.len()
                ),
            ));
        }
        let mut out = Vec::with_capacity(rules);
        for l in 0..rules {
            inputs_per_rule(&format!("controller.fls.centres[{l}]"), &self.centres[l], N)?;
            inputs_per_rule(&format!("controller.fls.widths[{l}]"), &self.widths[l], N)?;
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
    ) -> Result<SMatrix<f64, N, MAX_RULES>, ConfigError> {
        let rules = self.centres.len();
        FuzzyBasis::<N, MAX_RULES>::check_rule_count(rules).map_err(|e| fls_error(e, self, 0))?;
        if self.nominal_weights.len() != N {
            return Err(invalid(
                "controller.fls.nominal_weights",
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
                return Err(invalid(
                    &format!("controller.fls.nominal_weights[{j}]"),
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
        validate_nominal_weights(&w0).map_err(control_error)?;
        Ok(w0)
    }
}

/// The controller (paper.md §5 defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// robust | baseline.
    pub law: LawKind,
    /// Λ per joint [1/s].
    pub lambda: Vec<f64>,
    /// K per joint [Nm·s/rad].
    pub k: Vec<f64>,
    /// Symmetric output limit per joint [Nm].
    pub u_limit: Vec<f64>,
    /// The inertia the controller believes (known part J q̈_r); empty = the plant's. Motor
    /// only.
    pub known_inertia: Vec<f64>,
    /// nominal | none: whether the law adds a known part of f(x) (4.4) — the motor's
    /// M q̈_r, the arm's M̂ q̈_r + Ĉ q̇_r + ĝ — or none at all (0; the FLS and the robust terms
    /// carry everything).
    pub known_model: KnownModelKind,
    /// `known_model = "none"` only: m1 of m1·I ≤ M(q) [kg·m²] for the discrete-time gain
    /// limit 2·m1/Ts (paper.md §4), finite and > 0; absent = the configured plant model's own
    /// m1 (motor: plant.inertia; arm and chain: their closed-form bound). Not printed when
    /// absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inertia_lower_bound: Option<f64>,
    /// Arm only: the fraction e by which the controller's nominal arm model is off — its
    /// known part M̂ q̈_r + Ĉ q̇_r + ĝ is the plant's arm with every mass and inertia times
    /// (1 + e) (`ArmDynamics::scaled`); absent = 0 (exact model). Finite and > −1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_error: Option<f64>,
    /// adaptive | known.
    pub bounds: BoundsKind,
    /// γ1.
    pub gamma1: f64,
    /// γ2.
    pub gamma2: f64,
    /// σ1.
    pub sigma1: f64,
    /// σ2.
    pub sigma2: f64,
    /// δ1.
    pub delta1: f64,
    /// δ2.
    pub delta2: f64,
    /// ρ̂(0).
    pub rho0: f64,
    /// ε̂(0).
    pub eps0: f64,
    /// ρ_W for `bounds = "known"`.
    pub rho_w: f64,
    /// ε_N for `bounds = "known"`.
    pub eps_n: f64,
    /// Freeze the bound estimators (4.21)–(4.22) while the plant reports that it did not apply
    /// the previous command (deadline miss, safe state): anti-windup for HIL use. No effect
    /// on a run without misses (and so none on `fuzzyloop sim`).
    pub freeze_adaptation_on_miss: bool,
    /// Most periods the controller advances its trajectory to catch up for one received state
    /// (states were lost, or a sequence number jumped ahead); bounds the work of a real-time
    /// period whatever a sample says (default 1000).
    pub max_catch_up: u32,
    /// The FLS.
    pub fls: FlsConfig,
    /// Where the law's q̇ comes from (`[controller.velocity]`).
    pub velocity: VelocityConfig,
}

/// Which q̇ the controller uses (`controller.velocity.estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocityEstimatorKind {
    /// The q̇ the plant sends (its tachometer, or the exact q̇ without a sensor model).
    Measured,
    /// (q_k − q_{k−1})/Ts from the measured positions.
    FiniteDifference,
    /// The alpha-beta filter on the measured positions (`alpha`, `beta`).
    AlphaBeta,
}

/// The controller's velocity source (`fuzzyloop_control::velocity`; default: measured).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VelocityConfig {
    /// measured | finite_difference | alpha_beta.
    pub estimator: VelocityEstimatorKind,
    /// α of the alpha-beta filter [1] (0 < α < 2).
    pub alpha: f64,
    /// β of the alpha-beta filter [1] (0 < β < 4 − 2α).
    pub beta: f64,
}

impl Default for VelocityConfig {
    fn default() -> Self {
        Self {
            estimator: VelocityEstimatorKind::Measured,
            alpha: DEFAULT_ALPHA,
            beta: DEFAULT_BETA,
        }
    }
}

impl Default for ControllerConfig {
    /// `fuzzyloop_control`'s paper defaults: [`Gains::default`], [`EstimatorParams::default`],
    /// [`BoundEstimation::known_defaults`], `defaults::U_LIMIT`.
    fn default() -> Self {
        // One joint: the default plant, the Sec. V motor, has n = 1.
        let g = Gains::<1>::default();
        let e = EstimatorParams::default();
        let (rho_w, eps_n) = match BoundEstimation::known_defaults() {
            BoundEstimation::Known { rho_w, eps_n, .. } => (rho_w, eps_n),
            BoundEstimation::Adaptive(p) => (p.rho0, p.eps0),
        };
        Self {
            law: LawKind::Robust,
            lambda: g.lambda.iter().copied().collect(),
            k: g.k.iter().copied().collect(),
            u_limit: vec![law_defaults::U_LIMIT],
            known_inertia: vec![],
            known_model: KnownModelKind::Nominal,
            inertia_lower_bound: None,
            model_error: None,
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
            max_catch_up: 1000,
            fls: FlsConfig::default(),
            velocity: VelocityConfig::default(),
        }
    }
}

impl ControllerConfig {
    /// Λ and K, checked by [`Gains::validate`]; an error names the key.
    pub fn gains<const N: usize>(&self) -> Result<Gains<N>, ConfigError> {
        joints("controller.lambda", &self.lambda, N)?;
        joints("controller.k", &self.k, N)?;
        let g = Gains {
            lambda: SVector::from_column_slice(&self.lambda),
            k: SVector::from_column_slice(&self.k),
        };
        g.validate().map_err(control_error)?;
        Ok(g)
    }

    /// The output limit, checked by `fuzzyloop_control::validate_output_limit`.
    pub fn output_limit<const N: usize>(&self) -> Result<SVector<f64, N>, ConfigError> {
        joints("controller.u_limit", &self.u_limit, N)?;
        let u = SVector::from_column_slice(&self.u_limit);
        validate_output_limit(&u).map_err(control_error)?;
        Ok(u)
    }

    /// γ, σ, δ, ρ̂(0), ε̂(0), checked by [`EstimatorParams::validate`].
    pub fn estimator_params(&self) -> Result<EstimatorParams, ConfigError> {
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
        p.validate().map_err(control_error)?;
        Ok(p)
    }

    /// The configured velocity estimator (None: the measured q̇), checked by its `validate`
    /// (the alpha-beta gains are checked whichever estimator is selected); an error names the
    /// `controller.velocity.` key.
    pub fn velocity_estimation(&self) -> Result<Option<VelocityEstimation>, ConfigError> {
        let v = &self.velocity;
        let ab = VelocityEstimation::AlphaBeta {
            alpha: v.alpha,
            beta: v.beta,
        };
        ab.validate()
            .map_err(|e| invalid(&format!("controller.velocity.{}", e.name), e.value, e.rule))?;
        Ok(match v.estimator {
            VelocityEstimatorKind::Measured => None,
            VelocityEstimatorKind::FiniteDifference => Some(VelocityEstimation::FiniteDifference),
            VelocityEstimatorKind::AlphaBeta => Some(ab),
        })
    }

    /// The configured [`BoundEstimation`] (`bounds`), checked by its `validate`. Both the
    /// adaptive and the known parameters are checked, whichever `bounds` selects.
    pub fn bound_estimation(&self) -> Result<BoundEstimation, ConfigError> {
        let adaptive = BoundEstimation::Adaptive(self.estimator_params()?);
        let known = BoundEstimation::Known {
            rho_w: self.rho_w,
            eps_n: self.eps_n,
            delta1: self.delta1,
            delta2: self.delta2,
        };
        known.validate().map_err(control_error)?;
        Ok(match self.bounds {
            BoundsKind::Adaptive => adaptive,
            BoundsKind::Known => known,
        })
    }
}

/// The reference signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceKind {
    /// amplitude·sin(2π f t) + offset.
    Sine,
    /// ±amplitude + offset at frequency f.
    Square,
    /// amplitude from step_time on.
    Step,
    /// offset.
    Constant,
    /// A logarithmic sweep from `frequency` to `chirp_end_frequency` over `chirp_duration`
    /// (then offset): the excitation of the frequency-response estimate.
    Chirp,
}

/// Desired trajectory (paper.md §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryConfig {
    /// Filter pole a [rad/s].
    pub a: f64,
    /// Filter pole b [rad/s].
    pub b: f64,
    /// sine | square | step | constant.
    pub reference: ReferenceKind,
    /// Amplitude per joint [rad].
    pub amplitude: Vec<f64>,
    /// Frequency [Hz] (≥ 0): one number for every joint, or one per joint.
    pub frequency: JointValues,
    /// Offset per joint [rad].
    pub offset: Vec<f64>,
    /// Phase of the sine / square [rad]: one number for every joint, or one per joint
    /// (default 0, the paper's sine).
    pub phase: JointValues,
    /// Step time [s].
    pub step_time: f64,
    /// Chirp: the frequency reached at the end of the sweep [Hz] (≥ `frequency`, the
    /// start); only `reference = "chirp"` uses it.
    pub chirp_end_frequency: f64,
    /// Chirp: the sweep time [s] (> 0; r = offset after it); only `reference = "chirp"`.
    pub chirp_duration: f64,
}

impl Default for TrajectoryConfig {
    /// [`FilterPoles::default`] and [`Reference::default`] of `fuzzyloop_trajectory`.
    fn default() -> Self {
        let poles = FilterPoles::default();
        // Parameters the default reference does not use keep the neutral value 0.
        let (reference, amplitude, frequency, offset, phase, step_time) = match Reference::default()
        {
            Reference::Sine {
                amplitude,
                frequency,
                offset,
                phase,
            } => (
                ReferenceKind::Sine,
                amplitude,
                frequency,
                offset,
                phase,
                DEFAULT_STEP_TIME,
            ),
            Reference::Square {
                amplitude,
                frequency,
                offset,
                phase,
            } => (
                ReferenceKind::Square,
                amplitude,
                frequency,
                offset,
                phase,
                DEFAULT_STEP_TIME,
            ),
            Reference::Step { amplitude, time } => (
                ReferenceKind::Step,
                amplitude,
                0.0,
                0.0,
                DEFAULT_PHASE,
                time,
            ),
            Reference::Constant { value } => (
                ReferenceKind::Constant,
                0.0,
                0.0,
                value,
                DEFAULT_PHASE,
                DEFAULT_STEP_TIME,
            ),
            Reference::Chirp(c) => (
                ReferenceKind::Chirp,
                c.amplitude,
                c.start_frequency,
                c.offset,
                c.phase,
                DEFAULT_STEP_TIME,
            ),
        };
        Self {
            a: poles.a,
            b: poles.b,
            reference,
            amplitude: vec![amplitude],
            frequency: JointValues::All(frequency),
            offset: vec![offset],
            phase: JointValues::All(phase),
            step_time,
            chirp_end_frequency: 0.0,
            chirp_duration: 0.0,
        }
    }
}

impl TrajectoryConfig {
    /// The filter poles, checked by [`FilterPoles::validate`].
    pub fn poles(&self) -> Result<FilterPoles, ConfigError> {
        let p = FilterPoles {
            a: self.a,
            b: self.b,
        };
        p.validate()
            .map_err(|e| trajectory_error(e, &format!("trajectory.{}", e.parameter())))?;
        Ok(p)
    }

    /// The configured reference of each joint, checked by [`Reference::validate`]. Every key
    /// is checked whichever `reference` selects (amplitude, frequency and offset by the sine's
    /// rules, step_time by the step's).
    pub fn references<const N: usize>(&self) -> Result<[Reference; N], ConfigError> {
        joints("trajectory.amplitude", &self.amplitude, N)?;
        joints("trajectory.offset", &self.offset, N)?;
        let frequency = self.frequency.per_joint::<N>("trajectory.frequency")?;
        let phase = self.phase.per_joint::<N>("trajectory.phase")?;
        for j in 0..N {
            let key = |e: TrajectoryError| match e.parameter() {
                "amplitude" => format!("trajectory.amplitude[{j}]"),
                "offset" | "value" => format!("trajectory.offset[{j}]"),
                "time" => "trajectory.step_time".to_string(),
                "end_frequency" => "trajectory.chirp_end_frequency".to_string(),
                "duration" => "trajectory.chirp_duration".to_string(),
                name @ ("frequency" | "phase") => {
                    let v = if name == "frequency" {
                        &self.frequency
                    } else {
                        &self.phase
                    };
                    v.key(&format!("trajectory.{name}"), j)
                }
                other => format!("trajectory.{other}"),
            };
            for probe in [
                Reference::Sine {
                    amplitude: self.amplitude[j],
                    frequency: frequency[j],
                    offset: self.offset[j],
                    phase: phase[j],
                },
                Reference::Step {
                    amplitude: self.amplitude[j],
                    time: self.step_time,
                },
            ] {
                probe.validate().map_err(|e| trajectory_error(e, &key(e)))?;
            }
            if self.reference == ReferenceKind::Chirp {
                self.chirp(j, &frequency, &phase)
                    .validate()
                    .map_err(|e| trajectory_error(e, &key(e)))?;
            }
        }
        Ok(core::array::from_fn(|j| match self.reference {
            ReferenceKind::Sine => Reference::Sine {
                amplitude: self.amplitude[j],
                frequency: frequency[j],
                offset: self.offset[j],
                phase: phase[j],
            },
            ReferenceKind::Square => Reference::Square {
                amplitude: self.amplitude[j],
                frequency: frequency[j],
                offset: self.offset[j],
                phase: phase[j],
            },
            ReferenceKind::Step => Reference::Step {
                amplitude: self.amplitude[j],
                time: self.step_time,
            },
            ReferenceKind::Constant => Reference::Constant {
                value: self.offset[j],
            },
            ReferenceKind::Chirp => Reference::Chirp(self.chirp(j, &frequency, &phase)),
        }))
    }

    /// Joint j's chirp (start at `frequency`, end at `chirp_end_frequency`).
    fn chirp<const N: usize>(
        &self,
        j: usize,
        frequency: &[f64; N],
        phase: &[f64; N],
    ) -> fuzzyloop_trajectory::Chirp {
        fuzzyloop_trajectory::Chirp {
            amplitude: self.amplitude[j],
            start_frequency: frequency[j],
            end_frequency: self.chirp_end_frequency,
            duration: self.chirp_duration,
            offset: self.offset[j],
            phase: phase[j],
        }
    }
}

/// A per-joint setting written as one number for every joint (`frequency = 0.2`, so files
/// written before it was per joint stay valid) or one per joint (`frequency = [0.2, 0.3]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum JointValues {
    /// The same value on every joint.
    All(f64),
    /// One value per joint.
    Each(Vec<f64>),
}

impl JointValues {
    /// The values as written (one, or one per joint), without a joint count.
    pub fn values(&self) -> Vec<f64> {
        match self {
            Self::All(v) => vec![*v],
            Self::Each(v) => v.clone(),
        }
    }

    /// The value of each of N joints; a list must have exactly N entries.
    pub fn per_joint<const N: usize>(&self, key: &str) -> Result<[f64; N], ConfigError> {
        match self {
            Self::All(v) => Ok([*v; N]),
            Self::Each(v) => {
                joints(key, v, N)?;
                Ok(core::array::from_fn(|j| v[j]))
            }
        }
    }

    /// The key naming joint j's value: `key` for a scalar, `key[j]` for a list.
    fn key(&self, key: &str, j: usize) -> String {
        match self {
            Self::All(_) => key.to_string(),
            Self::Each(_) => format!("{key}[{j}]"),
        }
    }
}

/// Real-time setup (architecture.md "Timing and real-time setup").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// SCHED_FIFO priority of the plant (1..=99); 0 = normal scheduling.
    pub plant_priority: u8,
    /// SCHED_FIFO priority of the controller (1..=99); 0 = normal scheduling.
    pub controller_priority: u8,
    /// CPU of the plant; -1 = not pinned.
    pub plant_cpu: i32,
    /// CPU of the controller; -1 = not pinned.
    pub controller_cpu: i32,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub lock_memory: bool,
    /// Fail instead of warning when an RT setting cannot be applied.
    pub require: bool,
    /// Consecutive missed commands before the plant goes to u = 0.
    pub watchdog_periods: u32,
    /// How long the plant waits for the controller before ticking [s] (number or "5s").
    #[serde(deserialize_with = "seconds")]
    pub connect_timeout: f64,
    /// PM QoS: the plant and the controller each hold `/dev/cpu_dma_latency` at this many µs
    /// for their lifetime (`"off"`: no request). docs/latency.md says what each choice costs.
    pub cpu_dma_latency_us: CpuDmaLatency,
    /// How the plant waits for command k and the controller for state k (docs/latency.md).
    pub wait: WaitMode,
    /// `wait = "spin"`: the longest each side polls before falling back to the event wait [s]
    /// (number or "100us").
    #[serde(deserialize_with = "seconds")]
    pub spin_window: f64,
    /// `wait = "spin"`: how long before the next tick t_{k+1} the controller ends its absolute
    /// sleep and starts polling for x_{k+1} [s].
    #[serde(deserialize_with = "seconds")]
    pub spin_lead: f64,
    /// Retired (an unbounded spin at SCHED_FIFO starves the CPU's kernel threads): refused
    /// with a pointer to `wait = "spin"`. Read only to say so.
    #[serde(default, skip_serializing)]
    pub busy_wait: Option<bool>,
}

/// `rt.cpu_dma_latency_us`: off, or the latency in µs to request from the PM QoS interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CpuDmaLatency {
    /// No request: the idle governor picks any C-state (on a VM with haltpoll: halts the vCPU).
    #[default]
    Off,
    /// Hold /dev/cpu_dma_latency at this many µs (0: no deep idle at all).
    Us(u32),
}

impl CpuDmaLatency {
    /// The requested µs, if any.
    pub fn us(self) -> Option<u32> {
        match self {
            Self::Off => None,
            Self::Us(v) => Some(v),
        }
    }
}

impl std::fmt::Display for CpuDmaLatency {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Off => f.write_str("off"),
            Self::Us(v) => write!(f, "{v} us"),
        }
    }
}

impl std::str::FromStr for CpuDmaLatency {
    type Err = String;
    /// `off` or a number of µs (`0`, `10`, `10us`).
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim();
        if t.eq_ignore_ascii_case("off") {
            return Ok(Self::Off);
        }
        t.trim_end_matches("us")
            .trim()
            .parse::<u32>()
            .map(Self::Us)
            .map_err(|_| {
                format!("invalid cpu_dma_latency {s:?}: \"off\" or a whole number of µs, e.g. 0")
            })
    }
}

impl Serialize for CpuDmaLatency {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Off => s.serialize_str("off"),
            Self::Us(v) => s.serialize_u32(*v),
        }
    }
}

impl<'de> Deserialize<'de> for CpuDmaLatency {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Number(i64),
            Text(String),
        }
        match Raw::deserialize(d)? {
            Raw::Number(v) => u32::try_from(v).map(Self::Us).map_err(|_| {
                serde::de::Error::custom(format!(
                    "cpu_dma_latency_us = {v}: \"off\" or a number of µs >= 0"
                ))
            }),
            Raw::Text(t) => t.parse().map_err(serde::de::Error::custom),
        }
    }
}

/// `rt.wait`: the wait strategy of both sides of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WaitMode {
    /// Sleep on the iceoryx2 event (no CPU while waiting; each hand-over pays an OS wake-up).
    #[default]
    Event,
    /// Poll for at most `spin_window` (the plant after publishing x_k; the controller from
    /// `spin_lead` before t_{k+1}), then the event wait.
    Spin,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            plant_priority: 80,
            controller_priority: 79,
            plant_cpu: 0,
            // Its own CPU. Sharing the plant's CPU missed fewer deadlines and answered 7x faster
            // on the project VM, but a restarted controller once hung the plant for 60 s there
            // (docs/latency.md "Placement"): not the default until that is understood.
            controller_cpu: 1,
            lock_memory: true,
            require: false,
            watchdog_periods: 10,
            connect_timeout: 5.0,
            cpu_dma_latency_us: CpuDmaLatency::Off,
            wait: WaitMode::Event,
            spin_window: 100e-6,
            spin_lead: 20e-6,
            busy_wait: None,
        }
    }
}

/// Shared-memory transport.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Instance name: services are `<instance>/state`, `<instance>/command`, ...
    pub instance: String,
    /// Subscriber buffer of the logger, in samples.
    pub logger_buffer: usize,
    /// Silence on the state stream after which the controller and the logger ask iceoryx2
    /// whether the plant is still alive (dead-node detection, which also sees a SIGKILL) [s].
    pub peer_timeout: f64,
    /// What the controller does when its plant is gone (finished or dead).
    pub on_plant_loss: PlantLoss,
}

/// What the controller does once its plant is gone. (The logger always finishes its file and
/// exits — 1 if the plant died or another plant took over —, so that each plant run has its own
/// log; under systemd it is restarted into a new file.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantLoss {
    /// Finish cleanly (summary, flushed log) and exit: 0 when the plant finished its run,
    /// 1 when it died (so that systemd's `Restart=on-failure` restarts the unit).
    Exit,
    /// Stay, and start afresh (new estimates, a bumpless join) when a new plant appears. Never
    /// attaches the old run's state to the new plant.
    Wait,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            instance: "fuzzyloop".into(),
            logger_buffer: 1024,
            peer_timeout: 0.5,
            on_plant_loss: PlantLoss::Exit,
        }
    }
}

/// Logger output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// Parent directory of run directories.
    pub dir: String,
    /// Start a new log segment once the current one reaches this many bytes (0 = never;
    /// else at least [`MIN_ROTATE_SIZE`]). docs/log-format.md, "Segments".
    pub rotate_size: u64,
    /// Start a new log segment after this long [s] (0 = never; number or "1h").
    #[serde(deserialize_with = "seconds")]
    pub rotate_interval: f64,
    /// What the logger writes: `"csv"` (the log the report, plots and tools read) or
    /// `"both"` (the CSV and, segment by segment, an MCAP file of the same rows for Foxglove /
    /// PlotJuggler). docs/log-format.md, "MCAP". Read it with [`LoggingConfig::log_format`].
    pub format: String,
}

/// The logger's output files (`logging.format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    /// `log.csv` segments only.
    Csv,
    /// `log.csv` and `log.mcap` segments, the same rows.
    Both,
}

impl LogFormat {
    /// The accepted values of `logging.format`.
    pub const VALUES: &'static str = "\"csv\" or \"both\" (CSV + MCAP)";

    /// Whether an MCAP file is written next to each CSV segment.
    pub fn mcap(self) -> bool {
        self == LogFormat::Both
    }
}

impl LoggingConfig {
    /// `logging.format` as a [`LogFormat`]; an error names the key, the value and the rule.
    pub fn log_format(&self) -> Result<LogFormat, ConfigError> {
        match self.format.as_str() {
            "csv" => Ok(LogFormat::Csv),
            "both" => Ok(LogFormat::Both),
            other => Err(invalid(
                "logging.format",
                other,
                format!("must be {}", LogFormat::VALUES),
            )),
        }
    }
}

/// Smallest `logging.rotate_size` (a segment must hold its header and some rows).
pub const MIN_ROTATE_SIZE: u64 = 4096;

impl Default for LoggingConfig {
    fn default() -> Self {
        Self {
            dir: "runs".into(),
            // ~15 min of the motor's log at 1 kHz per segment: bounded files under --forever.
            rotate_size: 256 << 20,
            rotate_interval: 0.0,
            // CSV only by default: the report, plots and tools read the CSV, and an MCAP
            // (JSON, zstd) next to it is extra disk and CPU a user asks for
            // (docs/log-format.md, "MCAP").
            format: "csv".into(),
        }
    }
}

/// Something legal but probably not what the user wants.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigWarning {
    /// The key it concerns.
    pub key: String,
    /// What is wrong and what happens.
    pub message: String,
}

impl std::fmt::Display for ConfigWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}`: {}", self.key, self.message)
    }
}

/// The bounds of the keys that set time or work in the real-time path (one home; the values
/// are generous for any real use and small enough that nothing can hang or overflow).
mod toml_key;

pub mod bounds {
    /// |controller.gamma1|, gamma2, sigma1, sigma2, rho0, eps0, rho_w, eps_n: adaptation
    /// gains and bound estimates of (4.21)-(4.22); larger ones overflow the estimates.
    pub const ADAPTATION: f64 = 1e6;
    /// controller.delta1, delta2 of (4.19): rho^2/delta1 must stay a finite gain.
    pub const DELTA: (f64, f64) = (1e-9, 1e9);
    /// timing.period [s]: 10 µs (below, no OS tick of this class is kept) … 1 s.
    pub const PERIOD_S: (f64, f64) = (10e-6, 1.0);
    /// timing.duration [s]: up to a year (`--forever` for unbounded runs).
    pub const DURATION_S: (f64, f64) = (0.0, 366.0 * 86_400.0);
    /// timing.substeps per period.
    pub const MAX_SUBSTEPS: u32 = 10_000;
    /// timing.max_substeps per second of period: 10⁷/s (10 000 at 1 ms). An RK4 substep of the
    /// motor costs ~70 ns here, so the cap is ~0.7 of the period.
    pub const SUBSTEP_RATE: f64 = 1e7;
    /// rt.watchdog_periods · timing.period [s].
    pub const WATCHDOG_S: f64 = 10.0;
    /// rt.connect_timeout, ipc.peer_timeout [s].
    pub const TIMEOUT_S: (f64, f64) = (0.0, 3600.0);
    /// ipc.logger_buffer [samples].
    pub const LOGGER_BUFFER: usize = 1 << 20;
    /// controller.max_catch_up [periods per state].
    pub const MAX_CATCH_UP: u32 = 1_000_000;
    /// rt.cpu_dma_latency_us [µs]: 0 … 100 ms (beyond, no idle state is excluded anyway).
    pub const CPU_DMA_LATENCY_US: u32 = 100_000;
    /// rt.spin_window, rt.spin_lead as a fraction of timing.period: each side spins for at
    /// most half the period, so that its CPU's kernel threads still run every period.
    pub const SPIN_FRACTION: f64 = 0.5;
}

fn within(key: &str, v: f64, (lo, hi): (f64, f64)) -> Result<(), ConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(invalid(key, v, format!("must be within [{lo}, {hi}]")))
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, v, "must be finite and > 0"))
    }
}

/// The shape rule of an FLS rule's centre or width list: one value per input.
fn inputs_per_rule(key: &str, v: &[f64], inputs: usize) -> Result<(), ConfigError> {
    if v.len() == inputs {
        Ok(())
    } else {
        Err(invalid(
            key,
            v,
            format!(
                "needs one value per FLS input: {inputs} inputs (controller.fls.input and the plant's n), {} given",
                v.len()
            ),
        ))
    }
}

/// The shape rule of per-joint keys: exactly one value per joint.
fn joints(key: &str, v: &[f64], n: usize) -> Result<(), ConfigError> {
    if v.len() == n {
        Ok(())
    } else {
        Err(invalid(
            key,
            v,
            format!(
                "needs one value per joint: the plant has n = {n}, {} given",
                v.len()
            ),
        ))
    }
}

const RULE_POSITIVE: &str = "must be finite and > 0";
const RULE_NON_NEGATIVE: &str = "must be finite and >= 0";
const RULE_FINITE: &str = "must be a finite number";

/// The rule of a parameter outside its physical bounds (fuzzyloop_plant::lugre::bounds).
fn physical_rule(min: f64, max: f64) -> String {
    if min > 0.0 {
        format!("must be within its physical bounds: |value| in [{min:e}, {max:e}]")
    } else {
        format!("must be within its physical bounds: |value| <= {max:e}")
    }
}

/// A rejected motor parameter, under its `plant.` key (the motor is joint 0).
fn plant_error(e: PlantError) -> ConfigError {
    let key = match e.parameter() {
        "q0" => "plant.initial_position[0]".to_string(),
        "qdot0" => "plant.initial_velocity[0]".to_string(),
        "z0" => "plant.initial_bristle[0]".to_string(),
        name => match e {
            PlantError::JointNotPositive { joint, .. } => format!("plant.{name}[{joint}]"),
            _ => format!("plant.{name}"),
        },
    };
    let rule = match e {
        PlantError::NotPositive { .. } | PlantError::JointNotPositive { .. } => {
            RULE_POSITIVE.to_string()
        }
        PlantError::Negative { .. } => RULE_NON_NEGATIVE.to_string(),
        PlantError::NotFinite { .. } => RULE_FINITE.to_string(),
        PlantError::OutOfRange { min, max, .. } => physical_rule(min, max),
        PlantError::StictionBelowCoulomb { fc, .. } => format!("must be >= plant.coulomb ({fc})"),
    };
    invalid(&key, e.value(), rule)
}

/// A rejected arm parameter, under its key: the rigid-body parameters under `plant.arm.`, the
/// friction under `plant.arm.friction[j].`, the initial state under `plant.initial_*[j]`.
fn arm_error(e: PlantError) -> ConfigError {
    let j = e.joint().unwrap_or(0);
    let key = match e.parameter() {
        "q0" => format!("plant.initial_position[{j}]"),
        "qdot0" => format!("plant.initial_velocity[{j}]"),
        "z0" => format!("plant.initial_bristle[{j}]"),
        "gravity" => "plant.arm.gravity".to_string(),
        "inertia_lower_bound" | "inertia_upper_bound" => "plant.arm.inertia".to_string(),
        name @ ("mass" | "length" | "com_distance" | "inertia") => format!("plant.arm.{name}[{j}]"),
        name => format!("plant.arm.friction[{j}].{name}"),
    };
    let rule = match e {
        PlantError::NotPositive { .. } | PlantError::JointNotPositive { .. } => {
            RULE_POSITIVE.to_string()
        }
        PlantError::Negative { .. } => RULE_NON_NEGATIVE.to_string(),
        PlantError::NotFinite { .. } => RULE_FINITE.to_string(),
        PlantError::OutOfRange { min, max, .. } => physical_rule(min, max),
        PlantError::StictionBelowCoulomb { fc, .. } => {
            format!("must be >= plant.arm.friction[{j}].coulomb ({fc})")
        }
    };
    invalid(&key, e.value(), rule)
}

/// A rejected chain parameter, under its key (`plant.chain.…`, `plant.initial_*[j]`).
fn chain_error(e: PlantError) -> ConfigError {
    let j = e.joint().unwrap_or(0);
    let key = match e.parameter() {
        "q0" => format!("plant.initial_position[{j}]"),
        "qdot0" => format!("plant.initial_velocity[{j}]"),
        "z0" => format!("plant.initial_bristle[{j}]"),
        "coupling" => "plant.chain.coupling".to_string(),
        "inertia_lower_bound" => "plant.chain.inertia".to_string(),
        name @ ("inertia" | "gravity_torque") => format!("plant.chain.{name}[{j}]"),
        name => format!("plant.chain.friction[{j}].{name}"),
    };
    let rule = match e {
        PlantError::Negative {
            name: "coupling", ..
        } => "must be finite, >= 0 and < 1 (M positive definite)".to_string(),
        PlantError::NotPositive { .. } | PlantError::JointNotPositive { .. } => {
            RULE_POSITIVE.to_string()
        }
        PlantError::Negative { .. } => RULE_NON_NEGATIVE.to_string(),
        PlantError::NotFinite { .. } => RULE_FINITE.to_string(),
        PlantError::OutOfRange { min, max, .. } => physical_rule(min, max),
        PlantError::StictionBelowCoulomb { fc, .. } => {
            format!("must be >= plant.chain.friction[{j}].coulomb ({fc})")
        }
    };
    invalid(&key, e.value(), rule)
}

/// A rejected law parameter, under its `controller.` key.
fn control_error(e: ControlError) -> ConfigError {
    match e {
        ControlError::NotPositive { name, value } => {
            let key = match name {
                "period" => "timing.period".to_string(),
                name => format!("controller.{name}"),
            };
            invalid(&key, value, RULE_POSITIVE)
        }
        ControlError::Negative { name, value } => {
            invalid(&format!("controller.{name}"), value, RULE_NON_NEGATIVE)
        }
        ControlError::JointNotPositive { name, joint, value } => {
            invalid(&format!("controller.{name}[{joint}]"), value, RULE_POSITIVE)
        }
        ControlError::FlsInputs { inputs } => invalid(
            "controller.fls.input",
            inputs,
            "a per-joint FLS reads 1 (velocity) or 2 (position_velocity) inputs per joint",
        ),
        ControlError::NonFiniteWeight { joint, rule, value } => invalid(
            &format!("controller.fls.nominal_weights[{joint}][{rule}]"),
            value,
            RULE_FINITE,
        ),
    }
}

/// A rejected rule (rule `l` of `f`) or rule count, under its `controller.fls.` key.
fn fls_error(e: FlsError, f: &FlsConfig, l: usize) -> ConfigError {
    match e {
        FlsError::NonPositiveWidth { input, value } => invalid(
            &format!("controller.fls.widths[{l}][{input}]"),
            value,
            RULE_POSITIVE,
        ),
        FlsError::NonFiniteCentre { input, value } => invalid(
            &format!("controller.fls.centres[{l}][{input}]"),
            value,
            RULE_FINITE,
        ),
        FlsError::NoRules => invalid(
            "controller.fls.centres",
            &f.centres,
            format!("needs 1 to {MAX_RULES} rules, 0 given"),
        ),
        FlsError::TooManyRules { given, capacity } => invalid(
            "controller.fls.centres",
            &f.centres,
            format!("needs 1 to {capacity} rules, {given} given"),
        ),
    }
}

/// A rejected trajectory parameter under `key`.
fn trajectory_error(e: TrajectoryError, key: &str) -> ConfigError {
    let rule = match e {
        TrajectoryError::NonPositivePole { .. } | TrajectoryError::NonPositivePeriod { .. } => {
            RULE_POSITIVE
        }
        TrajectoryError::NotFinite { .. } => RULE_FINITE,
        TrajectoryError::NegativeFrequency { .. } => RULE_NON_NEGATIVE,
        TrajectoryError::BadChirp { name, .. } => match name {
            "end_frequency" => "must be finite and >= trajectory.frequency (the chirp's start)",
            "duration" => "must be finite and > 0 (the chirp's sweep time)",
            _ => "must be finite and > 0 (the chirp's start frequency)",
        },
    };
    invalid(key, e.value(), rule)
}

/// Most rules an FLS may have (the compile-time capacity of the controller).
pub const MAX_RULES: usize = 16;

impl Config {
    /// Parse and validate TOML text (warnings are dropped; see [`Config::validate`]).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let mut cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: None,
            message: toml_key::message(text, &e),
        })?;
        cfg.fill_model_defaults();
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read, parse and validate a file; returns the config and its warnings.
    pub fn load(path: &std::path::Path) -> Result<(Self, Vec<ConfigWarning>), ConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: p.clone(),
            source,
        })?;
        let mut cfg: Config = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: Some(p.clone()),
            message: toml_key::message(&text, &e),
        })?;
        cfg.fill_model_defaults();
        let warnings = cfg.validate().map_err(|e| match e {
            ConfigError::Invalid { ref key, .. } => ConfigError::InFile {
                line: locate::key_line(&text, key),
                path: p.clone(),
                invalid: Box::new(e),
            },
            e => e,
        })?;
        Ok((cfg, warnings))
    }

    /// Make the selected model's optional table explicit: an arm config without
    /// `[plant.arm]` gets [`ArmConfig::default`], so that `config print` shows the arm's
    /// parameters and printing and parsing back round-trips. The motor's config is untouched.
    pub fn fill_model_defaults(&mut self) {
        if self.plant.model == PlantModel::TwoLinkArm && self.plant.arm.is_none() {
            self.plant.arm = Some(ArmConfig::default());
        }
        if self.plant.model == PlantModel::SerialChain && self.plant.chain.is_none() {
            self.plant.chain = Some(ChainConfig::default());
        }
    }

    /// The config as TOML; parsing it back gives an equal config.
    pub fn to_toml_string(&self) -> String {
        // Serialising plain structs of numbers, strings and vectors cannot fail.
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise config: {e}\n"))
    }

    /// Degrees of freedom of the configured plant.
    pub fn dof(&self) -> usize {
        self.plant.model.dof()
    }

    /// Number of periods of a run: round(duration / period).
    pub fn periods(&self) -> u64 {
        (self.timing.duration / self.timing.period).round() as u64
    }

    /// The inertia the controller uses for its known part.
    pub fn known_inertia(&self) -> Vec<f64> {
        if self.controller.known_inertia.is_empty() {
            vec![self.plant.inertia; self.dof()]
        } else {
            self.controller.known_inertia.clone()
        }
    }

    /// The controller's known model M = diag(known inertia), checked by its `validate`.
    pub fn known_model<const N: usize>(&self) -> Result<KnownInertia<N>, ConfigError> {
        let own = !self.controller.known_inertia.is_empty();
        let inertia = self.known_inertia();
        if own {
            joints("controller.known_inertia", &inertia, N)?;
        } else if inertia.len() != N {
            // Only when N is not the plant's n: a caller's error, not the file's.
            return Err(invalid(
                "plant.model",
                self.plant.model,
                format!("the plant has n = {}, not {N}", inertia.len()),
            ));
        }
        let model = KnownInertia::new(SVector::from_column_slice(&inertia));
        model.validate().map_err(|e| match e {
            ControlError::JointNotPositive { value, .. } if !own => {
                invalid("plant.inertia", value, RULE_POSITIVE)
            }
            e => control_error(e),
        })?;
        Ok(model)
    }

    /// The controller's nominal arm model (`plant.model = "two_link_arm"`): the plant's
    /// [`ArmDynamics`] scaled by 1 + `controller.model_error`, checked by its `validate`.
    pub fn arm_known_dynamics(&self) -> Result<ArmDynamics, ConfigError> {
        if self.plant.model != PlantModel::TwoLinkArm {
            return Err(invalid(
                "plant.model",
                self.plant.model,
                "the nominal arm model needs plant.model = \"two_link_arm\"",
            ));
        }
        let e = self.model_error()?;
        let d = self.plant.arm_params()?.dynamics.scaled(1.0 + e);
        d.validate().map_err(|err| {
            invalid(
                "controller.model_error",
                e,
                format!("the scaled nominal arm model is invalid: {err}"),
            )
        })?;
        Ok(d)
    }

    /// `controller.model_error` (absent = 0), checked: finite and > −1.
    fn model_error(&self) -> Result<f64, ConfigError> {
        let e = self.controller.model_error.unwrap_or(0.0);
        if !(e.is_finite() && e > -1.0) {
            return Err(invalid(
                "controller.model_error",
                e,
                "must be finite and > -1 (masses and inertias times 1 + model_error)",
            ));
        }
        Ok(e)
    }

    /// The controller's nominal chain model (`plant.model = "serial_chain"`): the plant's
    /// [`ChainDynamics`] scaled by 1 + `controller.model_error`, checked by its `validate`.
    pub fn chain_known_dynamics(&self) -> Result<ChainDynamics, ConfigError> {
        if self.plant.model != PlantModel::SerialChain {
            return Err(invalid(
                "plant.model",
                self.plant.model,
                "the nominal chain model needs plant.model = \"serial_chain\"",
            ));
        }
        let e = self.model_error()?;
        let d = self.plant.chain_params()?.dynamics.scaled(1.0 + e);
        d.validate().map_err(|err| {
            invalid(
                "controller.model_error",
                e,
                format!("the scaled nominal chain model is invalid: {err}"),
            )
        })?;
        Ok(d)
    }

    /// m1 of the law when `controller.known_model = "none"`: `controller.inertia_lower_bound`
    /// (checked: finite, > 0), or absent, the configured plant model's own m1 (motor:
    /// `plant.inertia`; arm: `ArmDynamics::inertia_lower_bound` of `[plant.arm]`).
    pub fn unmodelled_inertia_lower_bound(&self) -> Result<f64, ConfigError> {
        let m1 = match self.controller.inertia_lower_bound {
            Some(v) => v,
            None => match self.plant.model {
                PlantModel::DcMotorLugre => self.plant.motor_params()?.inertia,
                PlantModel::TwoLinkArm => self.plant.arm_params()?.dynamics.inertia_lower_bound(),
                PlantModel::SerialChain => {
                    self.plant.chain_params()?.dynamics.inertia_lower_bound()
                }
            },
        };
        if !(m1.is_finite() && m1 > 0.0) {
            return Err(invalid("controller.inertia_lower_bound", m1, RULE_POSITIVE));
        }
        Ok(m1)
    }

    /// The known-model keys fit `controller.known_model`: with "none", neither
    /// `known_inertia` nor `model_error` (they describe a model the law does not use); with
    /// "nominal", no `inertia_lower_bound` (m1 is the model's).
    fn check_known_model_keys(&self) -> Result<(), ConfigError> {
        let c = &self.controller;
        match c.known_model {
            KnownModelKind::None => {
                if !c.known_inertia.is_empty() {
                    return Err(invalid(
                        "controller.known_inertia",
                        &c.known_inertia,
                        "only with controller.known_model = \"nominal\"",
                    ));
                }
                if let Some(e) = c.model_error {
                    return Err(invalid(
                        "controller.model_error",
                        e,
                        "only with controller.known_model = \"nominal\"",
                    ));
                }
                self.unmodelled_inertia_lower_bound()?;
            }
            KnownModelKind::Nominal => {
                if let Some(m1) = c.inertia_lower_bound {
                    return Err(invalid(
                        "controller.inertia_lower_bound",
                        m1,
                        "only with controller.known_model = \"none\" (a nominal model has its own m1)",
                    ));
                }
            }
        }
        Ok(())
    }

    /// m1 of the controller's known model (the gain limit 2·m1/Ts), for the warnings.
    fn known_inertia_lower_bound(&self) -> f64 {
        if self.controller.known_model == KnownModelKind::None {
            return self.unmodelled_inertia_lower_bound().unwrap_or(f64::NAN);
        }
        match self.plant.model {
            PlantModel::DcMotorLugre => self
                .known_inertia()
                .iter()
                .cloned()
                .fold(f64::INFINITY, f64::min),
            PlantModel::TwoLinkArm => self
                .arm_known_dynamics()
                .map(|d| d.inertia_lower_bound())
                .unwrap_or(f64::NAN),
            PlantModel::SerialChain => self
                .chain_known_dynamics()
                .map(|d| d.inertia_lower_bound())
                .unwrap_or(f64::NAN),
        }
    }

    /// Check every rule; Ok carries warnings (legal but suspicious settings). The rules on
    /// values are the domain crates' (`validate` of each parameter set); here the shape of
    /// the file and run-level settings are checked.
    pub fn validate(&self) -> Result<Vec<ConfigWarning>, ConfigError> {
        let t = &self.timing;
        positive("timing.period", t.period)?;
        positive("timing.duration", t.duration)?;
        // Every key that sets time or work in the real-time path is bounded, so that no value
        // can hang a SCHED_FIFO process or overflow a count (bounds module).
        within("timing.period", t.period, bounds::PERIOD_S)?;
        within("timing.duration", t.duration, bounds::DURATION_S)?;
        if t.substeps == 0 {
            return Err(invalid("timing.substeps", t.substeps, "must be >= 1"));
        }
        if t.substeps > bounds::MAX_SUBSTEPS {
            return Err(invalid(
                "timing.substeps",
                t.substeps,
                format!("must be <= {}", bounds::MAX_SUBSTEPS),
            ));
        }
        if t.max_substeps as f64 > bounds::SUBSTEP_RATE * t.period {
            return Err(invalid(
                "timing.max_substeps",
                t.max_substeps,
                format!(
                    "at most {:.0} substeps per second of period ({:.0} at timing.period = {} s): \
                     more could not finish within the period on any machine",
                    bounds::SUBSTEP_RATE,
                    (bounds::SUBSTEP_RATE * t.period).floor(),
                    t.period
                ),
            ));
        }
        if t.max_substeps < t.substeps {
            return Err(invalid(
                "timing.max_substeps",
                t.max_substeps,
                format!("must be >= timing.substeps ({})", t.substeps),
            ));
        }
        if t.duration < t.period {
            return Err(invalid(
                "timing.duration",
                t.duration,
                "must be at least one period",
            ));
        }
        // A reference above the Nyquist frequency 1/(2·Ts) is aliased: a sine sampled at its
        // zeros looks like perfect tracking (issue 24, item 6). Warned above 1/(20·Ts).
        for (j, &f) in self.trajectory.frequency.values().iter().enumerate() {
            let nyquist = 0.5 / t.period;
            if f.is_finite() && f > nyquist {
                let key = match self.trajectory.frequency {
                    JointValues::All(_) => "trajectory.frequency".to_string(),
                    JointValues::Each(_) => format!("trajectory.frequency[{j}]"),
                };
                return Err(invalid(
                    &key,
                    f,
                    format!(
                        "must be at most the Nyquist frequency 1/(2*timing.period) = {nyquist} Hz: above it the sampled reference is aliased (a sine sampled at its zeros looks perfectly tracked)"
                    ),
                ));
            }
        }
        // The adaptation gains and bound estimates of (4.21)-(4.22): above these the estimates
        // overflow within a few periods (gamma1 = 1e300 was accepted).
        let c = &self.controller;
        for (key, v) in [
            ("controller.gamma1", c.gamma1),
            ("controller.gamma2", c.gamma2),
            ("controller.sigma1", c.sigma1),
            ("controller.sigma2", c.sigma2),
            ("controller.rho0", c.rho0),
            ("controller.eps0", c.eps0),
            ("controller.rho_w", c.rho_w),
            ("controller.eps_n", c.eps_n),
        ] {
            if v.is_finite() && v.abs() > bounds::ADAPTATION {
                return Err(invalid(
                    key,
                    v,
                    format!("must be at most {:e}", bounds::ADAPTATION),
                ));
            }
        }
        for (key, v) in [
            ("controller.delta1", c.delta1),
            ("controller.delta2", c.delta2),
        ] {
            if v.is_finite() && v > 0.0 && !(bounds::DELTA.0..=bounds::DELTA.1).contains(&v) {
                return Err(invalid(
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

        match self.plant.model {
            PlantModel::DcMotorLugre => {
                self.plant.motor_params()?;
                if let Some(e) = self.controller.model_error {
                    return Err(invalid(
                        "controller.model_error",
                        e,
                        "only for plant.model = \"two_link_arm\" or \"serial_chain\"; the motor's known model is controller.known_inertia",
                    ));
                }
                self.validate_joints::<1>()?;
            }
            PlantModel::TwoLinkArm | PlantModel::SerialChain => {
                if self.plant.model == PlantModel::TwoLinkArm {
                    self.plant.arm_params()?;
                } else {
                    self.plant.chain_params()?;
                }
                if !self.controller.known_inertia.is_empty() {
                    return Err(invalid(
                        "controller.known_inertia",
                        &self.controller.known_inertia,
                        "only for the motor; the arm's and the chain's known model is set by controller.model_error",
                    ));
                }
                if self.plant.model == PlantModel::TwoLinkArm {
                    self.validate_joints::<2>()?;
                } else {
                    self.validate_joints::<CHAIN_DOF>()?;
                }
            }
        }

        let sensor = self.plant.sensor_params()?;
        self.plant.drive_params()?;
        let estimator = self.controller.velocity_estimation()?;
        if sensor.velocity == VelocitySensor::None && estimator.is_none() {
            return Err(invalid(
                "controller.velocity.estimator",
                self.controller.velocity.estimator,
                "the plant sends no velocity (plant.sensor.velocity = \"none\"): choose \"finite_difference\" or \"alpha_beta\"",
            ));
        }

        let rt = &self.rt;
        for (key, prio) in [
            ("rt.plant_priority", rt.plant_priority),
            ("rt.controller_priority", rt.controller_priority),
        ] {
            if prio > 99 {
                return Err(invalid(
                    key,
                    prio,
                    "SCHED_FIFO priorities are 1..=99 (0 = normal scheduling)",
                ));
            }
        }
        for (key, cpu) in [
            ("rt.plant_cpu", rt.plant_cpu),
            ("rt.controller_cpu", rt.controller_cpu),
        ] {
            if cpu < -1 {
                return Err(invalid(key, cpu, "a CPU index >= 0, or -1 for not pinned"));
            }
        }
        if rt.watchdog_periods == 0 {
            return Err(invalid(
                "rt.watchdog_periods",
                rt.watchdog_periods,
                "must be >= 1",
            ));
        }
        if rt.watchdog_periods as f64 * t.period > bounds::WATCHDOG_S {
            return Err(invalid(
                "rt.watchdog_periods",
                rt.watchdog_periods,
                format!(
                    "the safe state must come within {} s of the last command ({} periods of {} s is more)",
                    bounds::WATCHDOG_S,
                    rt.watchdog_periods,
                    t.period
                ),
            ));
        }
        positive("rt.connect_timeout", rt.connect_timeout)?;
        within("rt.connect_timeout", rt.connect_timeout, bounds::TIMEOUT_S)?;
        if let Some(v) = rt.busy_wait {
            return Err(invalid(
                "rt.busy_wait",
                v,
                "retired: an unbounded spin at SCHED_FIFO starves the CPU's kernel threads; use rt.wait = \"spin\" (bounded by rt.spin_window) or remove the key",
            ));
        }
        if let CpuDmaLatency::Us(v) = rt.cpu_dma_latency_us {
            if v > bounds::CPU_DMA_LATENCY_US {
                return Err(invalid(
                    "rt.cpu_dma_latency_us",
                    v,
                    format!("\"off\" or 0..={} µs", bounds::CPU_DMA_LATENCY_US),
                ));
            }
        }
        let spin_max = bounds::SPIN_FRACTION * t.period;
        for (key, v, lo_open) in [
            ("rt.spin_window", rt.spin_window, true),
            ("rt.spin_lead", rt.spin_lead, false),
        ] {
            if !v.is_finite() || v < 0.0 || (lo_open && v == 0.0) || v > spin_max {
                return Err(invalid(
                    key,
                    v,
                    format!(
                        "must be {} and at most {} x timing.period = {spin_max} s (the spinning side must leave its CPU every period)",
                        if lo_open { "> 0" } else { ">= 0" },
                        bounds::SPIN_FRACTION
                    ),
                ));
            }
        }
        if rt.wait == WaitMode::Spin && rt.plant_cpu >= 0 && rt.plant_cpu == rt.controller_cpu {
            return Err(invalid(
                "rt.wait",
                "spin",
                format!(
                    "plant and controller share CPU {}: the spinning side would hold the CPU the other needs to answer; use wait = \"event\" on one CPU, or pin them apart",
                    rt.plant_cpu
                ),
            ));
        }

        let inst = &self.ipc.instance;
        if inst.is_empty()
            || inst.len() > 64
            || !inst
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_')
        {
            return Err(invalid(
                "ipc.instance",
                inst,
                "1 to 64 characters of [A-Za-z0-9_-]",
            ));
        }
        if self.ipc.logger_buffer == 0 || self.ipc.logger_buffer > bounds::LOGGER_BUFFER {
            return Err(invalid(
                "ipc.logger_buffer",
                self.ipc.logger_buffer,
                format!("must be 1..={}", bounds::LOGGER_BUFFER),
            ));
        }
        positive("ipc.peer_timeout", self.ipc.peer_timeout)?;
        within("ipc.peer_timeout", self.ipc.peer_timeout, bounds::TIMEOUT_S)?;
        if self.logging.dir.is_empty() {
            return Err(invalid(
                "logging.dir",
                &self.logging.dir,
                "must not be empty",
            ));
        }
        let lg = &self.logging;
        if lg.rotate_size != 0 && lg.rotate_size < MIN_ROTATE_SIZE {
            return Err(invalid(
                "logging.rotate_size",
                lg.rotate_size,
                format!("0 (no rotation by size) or at least {MIN_ROTATE_SIZE} bytes"),
            ));
        }
        if !(lg.rotate_interval.is_finite() && lg.rotate_interval >= 0.0) {
            return Err(invalid(
                "logging.rotate_interval",
                lg.rotate_interval,
                "0 (no rotation by time) or a duration, e.g. \"1h\"",
            ));
        }
        lg.log_format()?;

        Ok(self.warnings())
    }

    /// The per-joint keys (drive limit, controller, trajectory) for a plant with N joints.
    fn validate_joints<const N: usize>(&self) -> Result<(), ConfigError> {
        self.plant.drive_limit::<N>()?;
        let c = &self.controller;
        c.gains::<N>()?;
        c.output_limit::<N>()?;
        self.check_known_model_keys()?;
        match (c.known_model, self.plant.model) {
            (KnownModelKind::None, _) => {}
            (KnownModelKind::Nominal, PlantModel::DcMotorLugre) => {
                self.known_model::<N>()?;
            }
            (KnownModelKind::Nominal, PlantModel::TwoLinkArm) => {
                self.arm_known_dynamics()?;
            }
            (KnownModelKind::Nominal, PlantModel::SerialChain) => {
                self.chain_known_dynamics()?;
            }
        }
        c.bound_estimation()?;
        if c.max_catch_up == 0 || c.max_catch_up > bounds::MAX_CATCH_UP {
            return Err(invalid(
                "controller.max_catch_up",
                c.max_catch_up,
                format!("must be 1..={}", bounds::MAX_CATCH_UP),
            ));
        }
        c.fls.check::<N>()?;
        self.trajectory.poles()?;
        self.trajectory.references::<N>()?;
        Ok(())
    }

    fn warnings(&self) -> Vec<ConfigWarning> {
        let mut w = Vec::new();
        let tenth_nyquist = 0.05 / self.timing.period;
        if let Some(f) = self
            .trajectory
            .frequency
            .values()
            .into_iter()
            .find(|&f| f > tenth_nyquist)
        {
            w.push(ConfigWarning {
                key: "trajectory.frequency".into(),
                message: format!(
                    "{f} Hz is above 1/(20*timing.period) = {tenth_nyquist} Hz: fewer than 20 samples per cycle; the tracking figures describe a coarsely sampled reference"
                ),
            });
        }
        let c = &self.controller;
        if c.law == LawKind::Robust {
            // Initial loop gain near s = 0 with the largest possible ‖ξ‖² (paper.md §4): 1 for
            // rules over the whole input, n for one basis per joint (each ‖ξʲ‖² ≤ 1).
            let (rho, eps) = match c.bounds {
                BoundsKind::Adaptive => (c.rho0, c.eps0),
                BoundsKind::Known => (c.rho_w, c.eps_n),
            };
            let xi_sq_max = match c.fls.structure {
                FlsStructure::Grid => 1.0,
                FlsStructure::PerJoint => self.dof() as f64,
            };
            let kmax = c.k.iter().cloned().fold(0.0, f64::max);
            let gain = kmax + rho * rho * xi_sq_max / c.delta1 + eps * eps / c.delta2;
            let m1 = self.known_inertia_lower_bound();
            let limit = fuzzyloop_control::discrete_gain_limit(m1, self.timing.period);
            if gain > limit {
                // Every key that enters the bound (any of them may be the one just changed).
                let (rho_key, eps_key) = match c.bounds {
                    BoundsKind::Adaptive => ("rho0", "eps0"),
                    BoundsKind::Known => ("rho_w", "eps_n"),
                };
                w.push(ConfigWarning {
                    key: format!(
                        "controller.k, controller.{rho_key}, controller.{eps_key}, controller.delta1, controller.delta2, timing.period"
                    ),
                    message: format!(
                        "initial loop gain near s = 0, K + rho^2*max|xi|^2/delta1 + eps^2/delta2 = {gain:.3}, exceeds the discrete-time limit 2*m1/Ts = {limit:.3}: \
                         the loop will chatter and the bound estimates grow; raise delta1/delta2, lower rho0/eps0 (or rho_w/eps_n) or shorten timing.period"
                    ),
                });
            }
        }
        if self.rt.wait == WaitMode::Spin && (self.rt.plant_cpu < 0 || self.rt.controller_cpu < 0) {
            w.push(ConfigWarning {
                key: "rt.wait".into(),
                message: "wait = \"spin\" with an unpinned plant or controller: if the scheduler puts both on one CPU, every spin window is lost waiting for the other; pin them to different CPUs (rt.plant_cpu, rt.controller_cpu)".into(),
            });
        }
        for (j, (drive, u)) in self.plant.drive_limit.iter().zip(&c.u_limit).enumerate() {
            if drive < u {
                w.push(ConfigWarning {
                    key: format!("plant.drive_limit[{j}]"),
                    message: format!(
                        "the drive limit {drive} Nm is below controller.u_limit[{j}] = {u} Nm: \
                         the plant clamps commands the controller believes it applies"
                    ),
                });
            }
        }
        w
    }
}

/// A [`Config`] that passed [`Config::validate`]: code that takes one need not validate again.
/// Read-only (`Deref<Target = Config>`); [`into_inner`](Self::into_inner) to change it (and
/// validate again).
#[derive(Debug, Clone, PartialEq)]
pub struct ValidConfig(Config);

impl ValidConfig {
    /// Validate `config`; Ok carries its warnings.
    pub fn new(config: Config) -> Result<(Self, Vec<ConfigWarning>), ConfigError> {
        let warnings = config.validate()?;
        Ok((Self(config), warnings))
    }

    /// The config.
    pub fn into_inner(self) -> Config {
        self.0
    }
}

impl std::ops::Deref for ValidConfig {
    type Target = Config;
    fn deref(&self) -> &Config {
        &self.0
    }
}

impl AsRef<Config> for ValidConfig {
    fn as_ref(&self) -> &Config {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err_of(toml_text: &str) -> String {
        Config::from_toml_str(toml_text).unwrap_err().to_string()
    }

    #[test]
    fn defaults_are_paper_md() {
        let c = Config::default();
        assert_eq!(
            (c.timing.period, c.timing.duration, c.timing.substeps),
            (1e-3, 10.0, 10)
        );
        assert_eq!((c.controller.lambda[0], c.controller.k[0]), (20.0, 0.1));
        assert_eq!(
            (
                c.controller.gamma1,
                c.controller.sigma1,
                c.controller.delta1
            ),
            (2.0, 0.1, 0.1)
        );
        assert_eq!(c.controller.fls.nominal_weights, vec![vec![0.1, -0.1]]);
        assert_eq!(
            (
                c.trajectory.a,
                c.trajectory.b,
                c.trajectory.frequency.clone()
            ),
            (5.0, 20.0, JointValues::All(0.2))
        );
        assert_eq!(c.validate().unwrap(), vec![]);
        assert_eq!(c.periods(), 10_000);
    }

    #[test]
    fn round_trips_through_toml() {
        let mut c = Config::default();
        c.controller.k = vec![0.123456789012345];
        c.plant.sigma2 = 1.0 / 3.0;
        let back = Config::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn each_invalid_value_names_its_key() {
        let cases = [
            ("[controller]\nlambda = [-20.0]", "controller.lambda[0]"),
            ("[controller]\nk = [0.0]", "controller.k[0]"),
            ("[controller]\ngamma1 = -2.0", "controller.gamma1"),
            ("[controller]\ngamma2 = 0.0", "controller.gamma2"),
            ("[controller]\nsigma1 = 0.0", "controller.sigma1"),
            ("[controller]\nsigma2 = -0.1", "controller.sigma2"),
            ("[controller]\ndelta1 = 0.0", "controller.delta1"),
            ("[controller]\ndelta2 = -1.0", "controller.delta2"),
            ("[timing]\nperiod = 0.0", "timing.period"),
            ("[timing]\nsubsteps = 0", "timing.substeps"),
            // The issue 14 probes: keys that set time or work in the real-time path.
            ("[timing]\nsubsteps = 20000", "timing.substeps"),
            ("[timing]\nperiod = 1e-9", "timing.period"),
            ("[timing]\nperiod = 5.0", "timing.period"),
            ("[timing]\nduration = 1e300", "timing.duration"),
            ("[timing]\nmax_substeps = 100000", "timing.max_substeps"),
            ("[rt]\nwatchdog_periods = 100000000", "rt.watchdog_periods"),
            ("[rt]\nconnect_timeout = 1e9", "rt.connect_timeout"),
            ("[ipc]\npeer_timeout = 0.0", "ipc.peer_timeout"),
            ("[ipc]\nlogger_buffer = 100000000", "ipc.logger_buffer"),
            (
                "[controller]\nmax_catch_up = 100000000",
                "controller.max_catch_up",
            ),
            (
                "[trajectory]\namplitude = [1e12]",
                "trajectory.amplitude[0]",
            ),
            ("[trajectory]\noffset = [-1e5]", "trajectory.offset[0]"),
            ("[plant]\ninertia = nan", "plant.inertia"),
            ("[plant]\nsigma0 = inf", "plant.sigma0"),
            ("[controller]\nrho0 = nan", "controller.rho0"),
            ("[trajectory]\namplitude = [inf]", "trajectory.amplitude[0]"),
            (
                "[controller.fls]\nnominal_weights = [[0.1, nan]]",
                "controller.fls.nominal_weights[0][1]",
            ),
            ("[controller]\nlambda = [20.0, 20.0]", "controller.lambda"),
            (
                "[controller.fls]\nnominal_weights = [[0.1, -0.1, 0.0]]",
                "controller.fls.nominal_weights[0]",
            ),
            (
                "[controller.fls]\nwidths = [[0.05]]",
                "controller.fls.widths",
            ),
            (
                "[plant]\ninitial_position = [0.0, 1.0]",
                "plant.initial_position",
            ),
            ("[ipc]\ninstance = \"a/b\"", "ipc.instance"),
            // Rules that live in the domain crates, mapped to their keys.
            ("[plant]\nstiction = 0.1", "plant.stiction"),
            ("[plant]\nsigma1 = -1.0", "plant.sigma1"),
            (
                "[plant]\ninitial_velocity = [nan]",
                "plant.initial_velocity[0]",
            ),
            (
                "[plant]\ninitial_bristle = [inf]",
                "plant.initial_bristle[0]",
            ),
            ("[controller]\nu_limit = [0.0]", "controller.u_limit[0]"),
            (
                "[controller]\nknown_inertia = [-1.0]",
                "controller.known_inertia[0]",
            ),
            ("[controller]\nrho_w = -1.0", "controller.rho_w"),
            ("[controller]\neps_n = nan", "controller.eps_n"),
            (
                "[controller.fls]\nwidths = [[0.05], [0.0]]",
                "controller.fls.widths[1][0]",
            ),
            (
                "[controller.fls]\ncentres = [[nan], [0.05]]",
                "controller.fls.centres[0][0]",
            ),
            (
                "[controller.fls]\ncentres = []\nwidths = []\nnominal_weights = [[]]",
                "controller.fls.centres",
            ),
            ("[trajectory]\na = 0.0", "trajectory.a"),
            ("[trajectory]\nb = nan", "trajectory.b"),
            ("[trajectory]\nfrequency = -1.0", "trajectory.frequency"),
            ("[trajectory]\nstep_time = nan", "trajectory.step_time"),
            ("[trajectory]\noffset = [nan]", "trajectory.offset[0]"),
            // New keys.
            ("[timing]\nmax_substeps = 5", "timing.max_substeps"),
            (
                "[timing]\nsubsteps = 20\nmax_substeps = 19",
                "timing.max_substeps",
            ),
            ("[plant]\ndrive_limit = [0.0]", "plant.drive_limit[0]"),
            ("[plant]\ndrive_limit = [nan]", "plant.drive_limit[0]"),
            ("[plant]\ndrive_limit = [-5.0]", "plant.drive_limit[0]"),
            ("[plant]\ndrive_limit = [5.0, 5.0]", "plant.drive_limit"),
            ("[controller]\nmax_catch_up = 0", "controller.max_catch_up"),
        ];
        for (text, key) in cases {
            let msg = err_of(text);
            assert!(msg.contains(&format!("`{key}`")), "{text:?} gave {msg:?}");
        }
    }

    #[test]
    fn new_keys_have_their_defaults_and_accept_legal_values() {
        let c = Config::default();
        assert_eq!(c.timing.max_substeps, 1000);
        assert_eq!(c.plant.drive_limit, vec![5.0]);
        assert_eq!(c.controller.max_catch_up, 1000);
        let c = Config::from_toml_str(
            "[timing]\nsubsteps = 20\nmax_substeps = 20\n[plant]\ndrive_limit = [7.5]\n[controller]\nmax_catch_up = 1\n",
        )
        .unwrap();
        assert_eq!(
            (
                c.timing.max_substeps,
                c.plant.drive_limit[0],
                c.controller.max_catch_up
            ),
            (20, 7.5, 1)
        );
    }

    #[test]
    fn defaults_are_built_from_the_domain_crates() {
        let c = Config::default();
        assert_eq!(c.plant.motor_params().unwrap(), MotorParams::default());
        assert_eq!(c.plant.drive_limit::<1>().unwrap(), [DEFAULT_DRIVE_LIMIT]);
        assert_eq!(c.controller.gains::<1>().unwrap(), Gains::default());
        assert_eq!(
            c.controller.estimator_params().unwrap(),
            EstimatorParams::default()
        );
        assert_eq!(
            c.controller.output_limit::<1>().unwrap()[0],
            law_defaults::U_LIMIT
        );
        let mut known = c.controller.clone();
        known.bounds = BoundsKind::Known;
        assert_eq!(
            known.bound_estimation().unwrap(),
            BoundEstimation::known_defaults()
        );
        assert_eq!(
            c.controller.fls.rules::<1>().unwrap(),
            law_defaults::FLS_RULES.to_vec()
        );
        let w0 = c.controller.fls.nominal_weights::<1>().unwrap();
        assert_eq!(
            (w0[(0, 0)], w0[(0, 1)], w0[(0, 2)]),
            (
                law_defaults::NOMINAL_WEIGHTS[0],
                law_defaults::NOMINAL_WEIGHTS[1],
                0.0
            )
        );
        assert_eq!(c.trajectory.poles().unwrap(), FilterPoles::default());
        assert_eq!(
            c.trajectory.references::<1>().unwrap(),
            [Reference::default()]
        );
        assert_eq!(c.known_model::<1>().unwrap().inertia[0], 0.0023);
        assert_eq!(c.timing.period, law_defaults::PERIOD);
        assert_eq!(c.timing.substeps, fuzzyloop_plant::DEFAULT_SUBSTEPS);
        assert_eq!(c.timing.max_substeps, fuzzyloop_plant::DEFAULT_MAX_SUBSTEPS);
    }

    #[test]
    fn default_toml_is_the_documented_schema() {
        // `fuzzyloop config print` without a file. A change here changes every user's view
        // of the schema: make it on purpose.
        let expected = r#"[timing]
period = 0.001
duration = 10.0
substeps = 10
max_substeps = 1000

[plant]
model = "dc_motor_lugre"
inertia = 0.0023
sigma0 = 260.0
sigma1 = 0.6
sigma2 = 0.012
coulomb = 0.28
stiction = 0.34
stribeck_velocity = 0.01
initial_position = [0.0]
initial_velocity = [0.0]
initial_bristle = [0.0]
drive_limit = [5.0]

[plant.sensor]
counts_per_rev = 0
position_noise = 0.0
velocity = "tachometer"
velocity_noise = 0.0
seed = 1

[plant.drive]
slew_rate = 0.0
current_lag = 0.0
delay_periods = 0

[controller]
law = "robust"
lambda = [20.0]
k = [0.1]
u_limit = [5.0]
known_inertia = []
known_model = "nominal"
bounds = "adaptive"
gamma1 = 2.0
gamma2 = 2.0
sigma1 = 0.1
sigma2 = 0.1
delta1 = 0.1
delta2 = 0.1
rho0 = 0.0
eps0 = 0.0
rho_w = 0.5
eps_n = 0.5
freeze_adaptation_on_miss = true
max_catch_up = 1000

[controller.fls]
structure = "grid"
input = "velocity"
centres = [[0.05], [-0.05]]
widths = [[0.05], [0.05]]
nominal_weights = [[0.1, -0.1]]

[controller.velocity]
estimator = "measured"
alpha = 0.84
beta = 0.36

[trajectory]
a = 5.0
b = 20.0
reference = "sine"
amplitude = [1.0]
frequency = 0.2
offset = [0.0]
phase = 0.0
step_time = 0.0
chirp_end_frequency = 0.0
chirp_duration = 0.0

[rt]
plant_priority = 80
controller_priority = 79
plant_cpu = 0
controller_cpu = 1
lock_memory = true
require = false
watchdog_periods = 10
connect_timeout = 5.0
cpu_dma_latency_us = "off"
wait = "event"
spin_window = 0.0001
spin_lead = 0.00002

[ipc]
instance = "fuzzyloop"
logger_buffer = 1024
peer_timeout = 0.5
on_plant_loss = "exit"

[logging]
dir = "runs"
rotate_size = 268435456
rotate_interval = 0.0
format = "csv"
"#;
        assert_eq!(Config::default().to_toml_string(), expected);
    }

    /// The latency keys of issue 10: PM QoS off or µs, the wait strategy, the spin bounds,
    /// spin on a shared CPU refused, the retired busy_wait named, and a round trip.
    #[test]
    fn latency_keys() {
        let c = Config::from_toml_str(
            "[rt]\ncontroller_cpu = 1\ncpu_dma_latency_us = 0\nwait = \"spin\"\nspin_window = \"50us\"\nspin_lead = \"10us\"\n",
        )
        .unwrap();
        assert_eq!(c.rt.cpu_dma_latency_us, CpuDmaLatency::Us(0));
        assert_eq!(c.rt.wait, WaitMode::Spin);
        assert!((c.rt.spin_window - 50e-6).abs() < 1e-12);
        assert!((c.rt.spin_lead - 10e-6).abs() < 1e-12);
        let back = Config::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back, c);
        let off = Config::from_toml_str("[rt]\ncpu_dma_latency_us = \"off\"\n").unwrap();
        assert_eq!(off.rt.cpu_dma_latency_us, CpuDmaLatency::Off);
        assert_eq!(Config::default().rt.cpu_dma_latency_us, CpuDmaLatency::Off);
        assert_eq!(Config::default().rt.wait, WaitMode::Event);
        let err = |toml: &str| Config::from_toml_str(toml).unwrap_err().to_string();
        assert!(err("[rt]\ncpu_dma_latency_us = -1\n").contains("cpu_dma_latency_us"));
        assert!(err("[rt]\ncpu_dma_latency_us = \"fast\"\n").contains("off"));
        assert!(err("[rt]\ncpu_dma_latency_us = 200000\n").contains("rt.cpu_dma_latency_us"));
        assert!(err("[rt]\nwait = \"yield\"\n").contains("wait"));
        let e = err("[rt]\nwait = \"spin\"\ncontroller_cpu = 1\nspin_window = \"600us\"\n");
        assert!(e.contains("rt.spin_window") && e.contains("0.0005"), "{e}");
        assert!(err("[rt]\nspin_window = 0\n").contains("rt.spin_window"));
        assert!(err("[rt]\nspin_lead = -1e-6\n").contains("rt.spin_lead"));
        let e = err("[rt]\nwait = \"spin\"\nplant_cpu = 1\ncontroller_cpu = 1\n");
        assert!(e.contains("rt.wait") && e.contains("share CPU 1"), "{e}");
        // Event waits on one CPU are fine.
        Config::from_toml_str("[rt]\nplant_cpu = 0\ncontroller_cpu = 0\n").unwrap();
        let e = err("[rt]\nbusy_wait = true\n");
        assert!(e.contains("rt.busy_wait") && e.contains("retired"), "{e}");
        let unpinned =
            Config::from_toml_str("[rt]\nwait = \"spin\"\ncontroller_cpu = -1\n").unwrap();
        assert!(unpinned.warnings().iter().any(|w| w.key == "rt.wait"));
    }

    /// Duration keys read numbers (seconds) and humantime strings alike, through the parser
    /// the command line uses; a bare number string and a bad rotation are refused by key.
    #[test]
    fn durations_and_rotation_keys() {
        let c = Config::from_toml_str(
            "[timing]\nperiod = \"1ms\"\nduration = \"2.5s\"\n[rt]\nconnect_timeout = \"500ms\"\n[logging]\nrotate_interval = \"1h\"\nrotate_size = 65536\n",
        )
        .unwrap();
        assert_eq!(c.timing.period, 1e-3);
        assert_eq!(c.timing.duration, 2.5);
        assert_eq!(c.rt.connect_timeout, 0.5);
        assert_eq!(c.logging.rotate_interval, 3600.0);
        assert_eq!(c.logging.rotate_size, 65536);
        // Written back as seconds, read again to the same config.
        assert_eq!(Config::from_toml_str(&c.to_toml_string()).unwrap(), c);
        assert_eq!(
            Config::from_toml_str("[timing]\nduration = 3\n")
                .unwrap()
                .timing
                .duration,
            3.0
        );
        assert_eq!(parse_duration("100us"), Ok(1e-4));
        let bare = parse_duration("5").unwrap_err();
        assert!(bare.contains("give a unit"), "{bare}");
        let e = Config::from_toml_str("[timing]\nperiod = \"fast\"\n").unwrap_err();
        assert!(e.to_string().contains("period"), "{e}");
        let c = Config::from_toml_str("[logging]\nformat = \"both\"\n").unwrap();
        assert_eq!(c.logging.log_format().unwrap(), LogFormat::Both);
        assert_eq!(
            Config::default().logging.log_format().unwrap(),
            LogFormat::Csv
        );
        let e = Config::from_toml_str("[logging]\nformat = \"parquet\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("logging.format") && e.contains("parquet") && e.contains("\"both\""),
            "{e}"
        );
        let e = Config::from_toml_str("[logging]\nrotate_size = 100\n").unwrap_err();
        assert!(
            e.to_string().contains("logging.rotate_size") && e.to_string().contains("100"),
            "{e}"
        );
    }

    #[test]
    fn hil_keys_are_validated_with_key_value_and_rule() {
        for (toml, key, rule) in [
            (
                "[plant.sensor]\nposition_noise = -1e-3",
                "plant.sensor.position_noise",
                ">= 0",
            ),
            (
                "[plant.sensor]\nvelocity_noise = nan",
                "plant.sensor.velocity_noise",
                ">= 0",
            ),
            (
                "[plant.drive]\nslew_rate = -1.0",
                "plant.drive.slew_rate",
                ">= 0",
            ),
            (
                "[plant.drive]\ncurrent_lag = inf",
                "plant.drive.current_lag",
                ">= 0",
            ),
            (
                "[plant.drive]\ndelay_periods = 65",
                "plant.drive.delay_periods",
                "at most 64",
            ),
            (
                "[controller.velocity]\nalpha = 2.5",
                "controller.velocity.alpha",
                "(0, 2)",
            ),
            (
                "[controller.velocity]\nalpha = 0.5\nbeta = 3.5",
                "controller.velocity.beta",
                "4 - 2*alpha",
            ),
            (
                "[plant.sensor]\nvelocity = \"none\"",
                "controller.velocity.estimator",
                "sends no velocity",
            ),
        ] {
            let e = Config::from_toml_str(toml).unwrap_err().to_string();
            assert!(
                e.contains(&format!("`{key}`")) && e.contains(rule),
                "{toml}: {e}"
            );
        }
        let mut c = Config::default();
        c.plant.sensor.seed = u64::MAX;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("plant.sensor.seed") && e.contains("18446744073709551615"),
            "{e}"
        );
        // A valid HIL config round-trips through `config print`.
        let text = "[plant.sensor]\ncounts_per_rev = 4096\nposition_noise = 1e-4\nvelocity = \"none\"\nseed = 7\n[plant.drive]\nslew_rate = 500.0\ncurrent_lag = 5e-4\ndelay_periods = 2\n[controller.velocity]\nestimator = \"alpha_beta\"\n";
        let c = Config::from_toml_str(text).unwrap();
        assert_eq!(
            c.plant.sensor_params().unwrap().step(),
            Some(core::f64::consts::TAU / 4096.0)
        );
        assert_eq!(c.plant.drive_params().unwrap().delay_periods, 2);
        assert!(matches!(
            c.controller.velocity_estimation().unwrap(),
            Some(VelocityEstimation::AlphaBeta { alpha, beta }) if alpha == DEFAULT_ALPHA && beta == DEFAULT_BETA
        ));
        assert_eq!(Config::from_toml_str(&c.to_toml_string()).unwrap(), c);
        // Off by default: the paper run.
        let d = Config::default();
        assert!(!d.plant.sensor_params().unwrap().is_active());
        assert_eq!(d.plant.drive_params().unwrap(), DriveParams::default());
        assert_eq!(d.controller.velocity_estimation().unwrap(), None);
    }

    #[test]
    fn warns_when_the_drive_limit_is_below_the_output_limit() {
        let mut c = Config::default();
        c.plant.drive_limit = vec![2.0];
        let w = c.validate().unwrap();
        assert_eq!(w.len(), 1, "{w:?}");
        assert_eq!(w[0].key, "plant.drive_limit[0]");
        assert!(w[0].message.contains("controller.u_limit[0]"), "{}", w[0]);
        c.plant.drive_limit = vec![5.0];
        assert_eq!(c.validate().unwrap(), vec![]);
    }

    #[test]
    fn valid_config_is_validated_once() {
        let (v, w) = ValidConfig::new(Config::default()).unwrap();
        assert!(w.is_empty());
        assert_eq!(v.periods(), 10_000);
        assert_eq!(v.into_inner(), Config::default());
        let mut bad = Config::default();
        bad.controller.delta1 = 0.0;
        let e = ValidConfig::new(bad).unwrap_err();
        assert!(e.to_string().contains("`controller.delta1`"), "{e}");
    }

    #[test]
    fn unknown_keys_are_rejected_by_name() {
        let msg = err_of("[controller]\ndelta3 = 0.1");
        assert!(msg.contains("delta3"), "{msg}");
        let msg = err_of("[plantt]\ninertia = 1.0");
        assert!(msg.contains("plantt"), "{msg}");
    }

    const ARM: &str = "[plant]\nmodel = \"two_link_arm\"\ninitial_position = [0.0, 0.0]\ninitial_velocity = [0.0, 0.0]\ninitial_bristle = [0.0, 0.0]\ndrive_limit = [20.0, 5.0]\n[controller]\nlambda = [20.0, 20.0]\nk = [0.5, 0.1]\nu_limit = [20.0, 5.0]\n[controller.fls]\ncentres = [[0.05, 0.05], [-0.05, -0.05]]\nwidths = [[0.05, 0.05], [0.05, 0.05]]\nnominal_weights = [[0.1, -0.1], [0.1, -0.1]]\n[trajectory]\namplitude = [0.5, 0.5]\noffset = [0.0, 0.0]\n";

    #[test]
    fn arm_defaults_are_the_plant_crates() {
        let c = Config::from_toml_str(ARM).unwrap();
        assert_eq!(c.dof(), 2);
        assert_eq!(c.plant.arm, Some(ArmConfig::default()));
        assert_eq!(c.plant.arm_params().unwrap(), ArmParams::default());
        // Exact model unless model_error is given.
        assert_eq!(
            c.arm_known_dynamics().unwrap(),
            ArmParams::default().dynamics
        );
        let mut off = c.clone();
        off.controller.model_error = Some(0.2);
        assert_eq!(
            off.arm_known_dynamics().unwrap(),
            ArmParams::default().dynamics.scaled(1.2)
        );
        // Printed with its [plant.arm] table; read back, the same config.
        let text = off.to_toml_string();
        assert!(
            text.contains("[plant.arm]") && text.contains("[[plant.arm.friction]]"),
            "{text}"
        );
        assert_eq!(Config::from_toml_str(&text).unwrap(), off);
        // A viscous + Coulomb joint.
        let vc = Config::from_toml_str(&format!(
            "{ARM}[plant.arm]\n[[plant.arm.friction]]\nkind = \"lugre\"\n[[plant.arm.friction]]\nkind = \"viscous_coulomb\"\nviscous = 0.01\ncoulomb = 0.1\n"
        ))
        .unwrap();
        assert_eq!(
            vc.plant.arm_params().unwrap().friction[1],
            JointFriction::ViscousCoulomb {
                viscous: 0.01,
                coulomb: 0.1
            }
        );
    }

    #[test]
    fn arm_errors_name_their_keys() {
        let cases = [
            ("[plant.arm]\nmass = [6.5, -1.0]", "plant.arm.mass[1]"),
            ("[plant.arm]\nlength = [0.0, 0.26]", "plant.arm.length[0]"),
            ("[plant.arm]\ninertia = [0.1, nan]", "plant.arm.inertia[1]"),
            ("[plant.arm]\ncom_distance = [inf, 0.02]", "plant.arm.com_distance[0]"),
            ("[plant.arm]\ngravity = -9.81", "plant.arm.gravity"),
            ("[plant.arm]\nmass = [1.0]", "plant.arm.mass"),
            (
                "[plant.arm]\n[[plant.arm.friction]]\nkind = \"lugre\"",
                "plant.arm.friction",
            ),
            (
                "[plant.arm]\n[[plant.arm.friction]]\n[[plant.arm.friction]]\nstiction = 0.1",
                "plant.arm.friction[1].stiction",
            ),
            (
                "[plant.arm]\n[[plant.arm.friction]]\nsigma0 = 0.0\n[[plant.arm.friction]]",
                "plant.arm.friction[0].sigma0",
            ),
            (
                "[plant.arm]\n[[plant.arm.friction]]\n[[plant.arm.friction]]\nkind = \"viscous_coulomb\"\nviscous = -1.0",
                "plant.arm.friction[1].viscous",
            ),
        ];
        for (extra, key) in cases {
            let text = format!("{ARM}{extra}\n");
            let msg = err_of(&text);
            assert!(msg.contains(&format!("`{key}`")), "{extra:?} gave {msg:?}");
        }
        let msg = err_of(&ARM.replace(
            "initial_velocity = [0.0, 0.0]",
            "initial_velocity = [0.0, nan]",
        ));
        assert!(msg.contains("`plant.initial_velocity[1]`"), "{msg}");
        let msg = err_of(&ARM.replace("lambda = [20.0, 20.0]", "lambda = [20.0]"));
        assert!(
            msg.contains("`controller.lambda`") && msg.contains("n = 2"),
            "{msg}"
        );
        let msg = err_of(&ARM.replace("k = [0.5, 0.1]", "k = [0.5, 0.1]\nmodel_error = -1.0"));
        assert!(msg.contains("`controller.model_error`"), "{msg}");
        let msg = err_of(&ARM.replace(
            "k = [0.5, 0.1]",
            "k = [0.5, 0.1]\nknown_inertia = [1.0, 1.0]",
        ));
        assert!(msg.contains("`controller.known_inertia`"), "{msg}");
        // The motor has no model_error.
        let msg = err_of("[controller]\nmodel_error = 0.2");
        assert!(msg.contains("`controller.model_error`"), "{msg}");
    }

    #[test]
    fn per_joint_frequency_and_phase_scalar_or_list_are_validated_and_printed() {
        // A scalar applies to every joint (old files stay valid); a list has one per joint.
        let base = "[plant]\nmodel = \"two_link_arm\"\ninitial_position = [0.0, 0.0]\ninitial_velocity = [0.0, 0.0]\ninitial_bristle = [0.0, 0.0]\ndrive_limit = [20.0, 5.0]\n[controller]\nlambda = [20.0, 20.0]\nk = [0.5, 0.1]\nu_limit = [20.0, 5.0]\n[controller.fls]\ncentres = [[0.05, 0.05], [-0.05, -0.05]]\nwidths = [[0.05, 0.05], [0.05, 0.05]]\nnominal_weights = [[0.1, -0.1], [0.1, -0.1]]\n[trajectory]\namplitude = [0.5, 0.5]\noffset = [0.0, 0.0]\n";
        let c = Config::from_toml_str(&format!("{base}frequency = 0.3\nphase = 1.0\n")).unwrap();
        let r = c.trajectory.references::<2>().unwrap();
        for rj in r {
            assert_eq!(
                rj,
                Reference::Sine {
                    amplitude: 0.5,
                    frequency: 0.3,
                    offset: 0.0,
                    phase: 1.0
                }
            );
        }
        let c = Config::from_toml_str(&format!(
            "{base}frequency = [0.2, 0.4]\nphase = [0.0, 2.5]\n"
        ))
        .unwrap();
        let r = c.trajectory.references::<2>().unwrap();
        assert!(
            matches!(r[1], Reference::Sine { frequency, phase, .. } if frequency == 0.4 && phase == 2.5)
        );
        let printed = c.to_toml_string();
        assert!(
            printed.contains("frequency = [0.2, 0.4]") && printed.contains("phase = [0.0, 2.5]"),
            "{printed}"
        );
        assert_eq!(Config::from_toml_str(&printed).unwrap(), c);
        // Errors name the key (and the joint for a list), the value and the rule.
        let e = err_of(&format!("{base}frequency = [0.2, -0.4]\n"));
        assert!(
            e.contains("`trajectory.frequency[1]` = -0.4") && e.contains(">= 0"),
            "{e}"
        );
        let e = err_of(&format!("{base}frequency = [0.2]\n"));
        assert!(
            e.contains("`trajectory.frequency`") && e.contains("one value per joint"),
            "{e}"
        );
        let e = err_of(&format!("{base}phase = nan\n"));
        assert!(
            e.contains("`trajectory.phase` = NaN") && e.contains("finite"),
            "{e}"
        );
        let e = err_of(&format!("{base}phase = [0.0, inf]\n"));
        assert!(e.contains("`trajectory.phase[1]`"), "{e}");
    }

    #[test]
    fn fls_structure_and_input_keys() {
        let base = "[plant]\nmodel = \"two_link_arm\"\ninitial_position = [0.0, 0.0]\ninitial_velocity = [0.0, 0.0]\ninitial_bristle = [0.0, 0.0]\ndrive_limit = [20.0, 5.0]\n[controller]\nlambda = [20.0, 20.0]\nk = [0.5, 0.1]\nu_limit = [20.0, 5.0]\n[trajectory]\namplitude = [0.5, 0.5]\noffset = [0.0, 0.0]\n[controller.fls]\nnominal_weights = [[0.1, -0.1], [0.1, -0.1]]\n";
        // per_joint on q̇: rule l of joint j is centres[l][j].
        let c = Config::from_toml_str(&format!("{base}structure = \"per_joint\"\ncentres = [[0.05, 0.07], [-0.05, -0.07]]\nwidths = [[0.05, 0.06], [0.05, 0.06]]\n")).unwrap();
        let b = c.controller.fls.per_joint_basis::<2, 1>().unwrap();
        assert_eq!(
            b.joint(1).rules(),
            &[
                Rule::new([0.07], [0.06]).unwrap(),
                Rule::new([-0.07], [0.06]).unwrap()
            ]
        );
        // per_joint on (q, q̇): lists are [q1, q2, q̇1, q̇2]; joint 1 reads entries 1 and 3.
        let c = Config::from_toml_str(&format!("{base}structure = \"per_joint\"\ninput = \"position_velocity\"\ncentres = [[0.0, 0.1, 0.05, 0.07], [0.0, -0.1, -0.05, -0.07]]\nwidths = [[1.0, 2.0, 0.05, 0.06], [1.0, 2.0, 0.05, 0.06]]\n")).unwrap();
        let b = c.controller.fls.per_joint_basis::<2, 2>().unwrap();
        assert_eq!(
            b.joint(1).rules()[1],
            Rule::new([-0.1, -0.07], [2.0, 0.06]).unwrap()
        );
        // A bad width is named at its place in the file.
        let e = err_of(&format!("{base}structure = \"per_joint\"\ninput = \"position_velocity\"\ncentres = [[0.0, 0.1, 0.05, 0.07], [0.0, -0.1, -0.05, -0.07]]\nwidths = [[1.0, 2.0, 0.05, 0.06], [1.0, 2.0, 0.05, 0.0]]\n"));
        assert!(e.contains("`controller.fls.widths[1][3]` = 0.0"), "{e}");
        let e = err_of(&format!("{base}structure = \"per_joint\"\ninput = \"position_velocity\"\ncentres = [[0.05, 0.07], [-0.05, -0.07]]\nwidths = [[0.05, 0.06], [0.05, 0.06]]\n"));
        assert!(
            e.contains("`controller.fls.centres[0]`") && e.contains("4 inputs"),
            "{e}"
        );
        // No whole-vector grid over (q, q̇).
        let e = err_of(&format!("{base}input = \"position_velocity\"\ncentres = [[0.0, 0.1, 0.05, 0.07], [0.0, 0.1, -0.05, -0.07]]\nwidths = [[1.0, 2.0, 0.05, 0.06], [1.0, 2.0, 0.05, 0.06]]\n"));
        assert!(
            e.contains("`controller.fls.input`") && e.contains("per_joint"),
            "{e}"
        );
        let e = err_of(&format!("{base}structure = \"rows\"\n"));
        assert!(e.contains("structure"), "{e}");
    }

    #[test]
    fn known_model_none_and_its_inertia_lower_bound() {
        // Absent: the plant's own m1 (the motor: plant.inertia).
        let c = Config::from_toml_str("[controller]\nknown_model = \"none\"\n").unwrap();
        assert_eq!(c.unmodelled_inertia_lower_bound().unwrap(), 0.0023);
        let c = Config::from_toml_str(
            "[controller]\nknown_model = \"none\"\ninertia_lower_bound = 0.002\n",
        )
        .unwrap();
        assert_eq!(c.unmodelled_inertia_lower_bound().unwrap(), 0.002);
        assert!(c.to_toml_string().contains("inertia_lower_bound = 0.002"));
        let e = err_of("[controller]\nknown_model = \"none\"\ninertia_lower_bound = -1.0\n");
        assert!(
            e.contains("`controller.inertia_lower_bound` = -1.0") && e.contains("> 0"),
            "{e}"
        );
        let e = err_of("[controller]\ninertia_lower_bound = 0.002\n");
        assert!(
            e.contains("`controller.inertia_lower_bound`") && e.contains("none"),
            "{e}"
        );
        let e = err_of("[controller]\nknown_model = \"none\"\nknown_inertia = [0.003]\n");
        assert!(
            e.contains("`controller.known_inertia`") && e.contains("nominal"),
            "{e}"
        );
    }

    #[test]
    fn chain_defaults_and_errors_name_their_keys() {
        let six = |v: &str| format!("[{v}, {v}, {v}, {v}, {v}, {v}]");
        let base = format!("[plant]\nmodel = \"serial_chain\"\ninitial_position = {z}\ninitial_velocity = {z}\ninitial_bristle = {z}\ndrive_limit = {d}\n[controller]\nlambda = {l}\nk = {k}\nu_limit = {d}\n[controller.fls]\nstructure = \"per_joint\"\ncentres = [{p}, {n}]\nwidths = [{w}, {w}]\nnominal_weights = [[0.1, -0.1], [0.1, -0.1], [0.1, -0.1], [0.1, -0.1], [0.1, -0.1], [0.1, -0.1]]\n[trajectory]\namplitude = {a}\noffset = {z}\n",
            z = six("0.0"), d = six("10.0"), l = six("20.0"), k = six("0.1"), p = six("0.05"), n = six("-0.05"), w = six("0.05"), a = six("0.3"));
        let c = Config::from_toml_str(&base).unwrap();
        assert_eq!(c.dof(), 6);
        assert_eq!(c.plant.chain_params().unwrap(), ChainParams::default());
        // Filled in, so config print shows it and round-trips.
        let mut filled: Config = toml::from_str(&base).unwrap();
        filled.fill_model_defaults();
        assert_eq!(filled.plant.chain, Some(ChainConfig::default()));
        assert_eq!(
            Config::from_toml_str(&filled.to_toml_string()).unwrap(),
            filled
        );
        for (extra, key) in [
            ("[plant.chain]\ncoupling = 1.0\n", "plant.chain.coupling"),
            (
                "[plant.chain]\ninertia = [0.1, 0.1, 0.1, 0.1, 0.0, 0.1]\n",
                "plant.chain.inertia[4]",
            ),
            (
                "[plant.chain]\ngravity_torque = [1.0]\n",
                "plant.chain.gravity_torque",
            ),
        ] {
            let e = err_of(&format!("{base}{extra}"));
            assert!(e.contains(&format!("`{key}`")), "{extra}: {e}");
        }
        let e = err_of(&base.replace(
            "initial_velocity = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
            "initial_velocity = [0.0]",
        ));
        assert!(
            e.contains("`plant.initial_velocity`") && e.contains("n = 6"),
            "{e}"
        );
        // The nominal model is the plant's scaled by 1 + model_error.
        let c = Config::from_toml_str(
            &base.replace("[controller]\n", "[controller]\nmodel_error = 0.2\n"),
        )
        .unwrap();
        assert_eq!(
            c.chain_known_dynamics().unwrap(),
            ChainDynamics::default().scaled(1.2)
        );
    }

    #[test]
    fn warns_when_initial_gain_is_over_the_limit() {
        let mut c = Config::default();
        c.controller.rho0 = 0.5;
        c.controller.eps0 = 0.5;
        c.controller.delta1 = 0.01;
        c.controller.delta2 = 0.01;
        let w = c.validate().unwrap();
        assert_eq!(w.len(), 1);
        assert!(
            w[0].message.contains("exceeds the discrete-time limit"),
            "{}",
            w[0]
        );
        assert_eq!(Config::default().validate().unwrap(), vec![]);
    }

    #[test]
    fn per_joint_warning_counts_every_joints_basis() {
        // ‖ξ‖² reaches n = 2 with one basis per joint, 1 with a grid. The arm with its exact
        // model (limit 2·m1/Ts = 21.8), K = 0.5, ρ0 = 0.5, δ1 = 0.1, ε0 = 3, δ2 = 0.5: per joint
        // 0.5 + 0.25·2/0.1 + 9/0.5 = 23.5 (over), grid 0.5 + 2.5 + 18 = 21.0 (under).
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/arm.toml"
        ))
        .unwrap();
        let mut c = Config::from_toml_str(&text).unwrap();
        c.controller.model_error = None;
        c.controller.rho0 = 0.5;
        c.controller.delta1 = 0.1;
        c.controller.eps0 = 3.0;
        c.controller.delta2 = 0.5;
        let w = c.validate().unwrap();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].message.contains("23.500"), "{}", w[0]);
        c.controller.fls.structure = FlsStructure::Grid;
        c.controller.fls.centres = vec![vec![0.05, 0.05], vec![-0.05, -0.05]];
        assert_eq!(c.validate().unwrap(), vec![]);
    }
}
