//! One TOML file describes a whole run: timing, plant, controller, trajectory, real-time
//! setup, IPC and logging. Every key has a default, and the defaults are exactly paper.md's,
//! so an empty file (or none) is the paper run.
//!
//! This crate composes the parameter tables; it defines none of a model's or a law's: each
//! plant model owns its table (`[plant.<table>]`, `fuzzyloop_plant::PlantModel::Params`),
//! each law its table (`[controller.<law>]`, `fuzzyloop_control::LawFamily::Params`), with
//! defaults and checks that name their keys; [`registry`] lists them once. Here: the shape of
//! the file, the keys every model or law shares, and the run-level settings (duration,
//! budgets, real-time setup, IPC, logging).
//!
//! ```
//! let cfg = fuzzyloop_config::Config::from_toml_str("[controller.robust]\nk = [0.2]\n").unwrap();
//! assert_eq!(cfg.controller.robust.as_ref().unwrap().k, vec![0.2]);
//! assert_eq!(cfg.timing.period, std::time::Duration::from_millis(1));
//! let err = fuzzyloop_config::Config::from_toml_str("[controller.robust]\ndelta1 = 0.0\n").unwrap_err();
//! assert!(err.to_string().contains("controller.robust.delta1"));
//! ```

mod controller;
mod duration;
mod error;
mod locate;
pub mod migrate;
mod plant;
pub mod reference;
pub mod registry;
mod runtime;
mod toml_key;
mod trajectory;

pub use controller::{
    ControllerConfig, KnownModelKind, LawKind, LawVisitor, VelocityConfig, VelocityEstimatorKind,
};
pub use duration::{from_seconds, parse_duration, to_seconds};
pub use error::{ConfigError, ConfigWarning};
pub use fuzzyloop_control::{BoundsKind, FlsConfig, FlsInput, FlsStructure, MAX_RULES};
pub use fuzzyloop_plant::{ArmConfig, ChainConfig, FrictionKind, JointFrictionConfig};
pub use plant::{
    with_dof, DofVisitor, DriveConfig, PlantConfig, PlantModel, PlantVisitor, SensorConfig,
    VelocitySensorKind, SUPPORTED_DOF,
};
pub use runtime::{
    bounds, CpuDmaLatency, IpcConfig, LogFormat, LoggingConfig, PlantLoss, RtConfig, WaitMode,
    MIN_ROTATE_SIZE,
};
pub use trajectory::{JointValues, ReferenceKind, TrajectoryConfig};

use error::{invalid, param_error, positive, within};
use fuzzyloop_control::{defaults as law_defaults, KnownModel};
use fuzzyloop_plant::hil::VelocitySensor;
use fuzzyloop_plant::NominalSpec;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// A whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Ts [s] (a number of seconds or a string such as "1ms").
    #[serde(with = "duration::secs")]
    #[schemars(schema_with = "duration::schema")]
    pub period: Duration,
    /// Length of a run [s] (a number of seconds or a string such as "10s").
    #[serde(with = "duration::secs")]
    #[schemars(schema_with = "duration::schema")]
    pub duration: Duration,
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
            // The law's Ts through the file's own conversion (a constant: a test checks it).
            period: duration::from_seconds(law_defaults::PERIOD)
                .expect("fuzzyloop_control::defaults::PERIOD is a valid duration"),
            // The length of the paper's run (Figs 1–4): a property of the run, not of a model.
            duration: Duration::from_secs(10),
            substeps: fuzzyloop_plant::DEFAULT_SUBSTEPS,
            max_substeps: fuzzyloop_plant::DEFAULT_MAX_SUBSTEPS,
        }
    }
}

impl Config {
    /// Parse and validate TOML text (warnings are dropped; see [`Config::validate`]).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        Ok(ValidConfig::from_toml_str(text)?.into_inner())
    }

    /// Read, parse and validate a file; returns the config and its warnings.
    pub fn load(path: &std::path::Path) -> Result<(Self, Vec<ConfigWarning>), ConfigError> {
        let (c, w) = ValidConfig::load(path)?;
        Ok((c.into_inner(), w))
    }

    /// Parse TOML text without validating (a moved key is still refused, naming where it went).
    pub fn parse_toml(text: &str, path: Option<&str>) -> Result<Self, ConfigError> {
        migrate::check_moved_keys(text, path)?;
        let mut cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.map(str::to_string),
            message: toml_key::message(text, &e),
        })?;
        cfg.fill_model_defaults();
        Ok(cfg)
    }

    /// Validate (the selected tables made explicit first) into a [`ValidConfig`], dropping
    /// the warnings.
    pub fn validated(self) -> Result<ValidConfig, ConfigError> {
        Ok(ValidConfig::new(self)?.0)
    }

    /// Make the selected model's and law's tables explicit: an arm config without
    /// `[plant.arm]` gets the arm's defaults, so that `config print` shows the arm's
    /// parameters and printing and parsing back round-trips.
    pub fn fill_model_defaults(&mut self) {
        self.plant.fill_model_defaults();
        self.controller.fill_law_defaults();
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

    /// Number of periods of a run: round(duration / period), in whole nanoseconds.
    pub fn periods(&self) -> u64 {
        let (d, p) = (
            self.timing.duration.as_nanos(),
            self.timing.period.as_nanos().max(1),
        );
        u64::try_from((d + p / 2) / p).unwrap_or(u64::MAX)
    }

    /// What the controller's nominal model is built from (`controller.model_error`,
    /// `controller.known_inertia`).
    pub fn nominal_spec(&self) -> NominalSpec<'_> {
        let c = &self.controller;
        NominalSpec {
            model_error: c.model_error,
            known_inertia: (!c.known_inertia.is_empty()).then_some(c.known_inertia.as_slice()),
        }
    }

    /// m1 of the law when `controller.known_model = "none"`: `controller.inertia_lower_bound`
    /// (checked: finite, > 0), or absent, the configured plant model's own m1.
    pub fn unmodelled_inertia_lower_bound(&self) -> Result<f64, ConfigError> {
        let m1 = match self.controller.inertia_lower_bound {
            Some(v) => v,
            None => self.plant.inertia_lower_bound(),
        };
        if !(m1.is_finite() && m1 > 0.0) {
            return Err(invalid(
                "controller.inertia_lower_bound",
                m1,
                error::RULE_POSITIVE,
            ));
        }
        Ok(m1)
    }

    /// The configured model's nominal model for the controller checked; Ok(m1) of it.
    fn check_nominal(&self) -> Result<f64, ConfigError> {
        struct Nominal<'a>(NominalSpec<'a>);
        impl PlantVisitor for Nominal<'_> {
            type Output = Result<f64, ConfigError>;
            fn visit<const N: usize, M: fuzzyloop_plant::PlantModel<N>>(
                self,
                params: &M::Params,
            ) -> Self::Output {
                let k = M::nominal(params, &self.0).map_err(|e| param_error(e, "controller"))?;
                k.validate().map_err(|e| {
                    param_error(
                        fuzzyloop_control::family::control_param_error(e),
                        "controller",
                    )
                })?;
                Ok(k.inertia_lower_bound())
            }
        }
        self.plant.visit(Nominal(self.nominal_spec()))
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
                self.check_nominal()?;
            }
        }
        Ok(())
    }

    /// m1 of the controller's known model (the gain limit 2·m1/Ts), for the warnings.
    fn known_inertia_lower_bound(&self) -> f64 {
        if self.controller.known_model == KnownModelKind::None {
            return self.unmodelled_inertia_lower_bound().unwrap_or(f64::NAN);
        }
        self.check_nominal().unwrap_or(f64::NAN)
    }

    /// Check every rule; Ok carries warnings (legal but suspicious settings). The rules on
    /// values are the domain crates' (`validate` of each parameter set); here the shape of
    /// the file and run-level settings are checked.
    pub fn validate(&self) -> Result<Vec<ConfigWarning>, ConfigError> {
        let t = &self.timing;
        // The rules and their messages are in seconds, as the file writes them.
        let period = to_seconds(t.period);
        let run_length = to_seconds(t.duration);
        positive("timing.period", period)?;
        positive("timing.duration", run_length)?;
        // Every key that sets time or work in the real-time path is bounded, so that no value
        // can hang a SCHED_FIFO process or overflow a count (bounds module).
        within("timing.period", period, bounds::PERIOD_S)?;
        within("timing.duration", run_length, bounds::DURATION_S)?;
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
        if t.max_substeps as f64 > bounds::SUBSTEP_RATE * period {
            return Err(invalid(
                "timing.max_substeps",
                t.max_substeps,
                format!(
                    "at most {:.0} substeps per second of period ({:.0} at timing.period = {} s): \
                     more could not finish within the period on any machine",
                    bounds::SUBSTEP_RATE,
                    (bounds::SUBSTEP_RATE * period).floor(),
                    period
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
                run_length,
                "must be at least one period",
            ));
        }
        // A reference above the Nyquist frequency 1/(2·Ts) is aliased: a sine sampled at its
        // zeros looks like perfect tracking (issue 24, item 6). Warned above 1/(20·Ts).
        for (j, &f) in self.trajectory.frequency.values().iter().enumerate() {
            let nyquist = 0.5 / period;
            if f.is_finite() && f > nyquist {
                return Err(invalid(
                    &self.trajectory.frequency.key("trajectory.frequency", j),
                    f,
                    format!(
                        "must be at most the Nyquist frequency 1/(2*timing.period) = {nyquist} Hz: above it the sampled reference is aliased (a sine sampled at its zeros looks perfectly tracked)"
                    ),
                ));
            }
        }

        self.plant.check_model()?;
        {
            struct Joints<'a>(&'a Config);
            impl DofVisitor for Joints<'_> {
                type Output = Result<(), ConfigError>;
                fn visit<const N: usize>(self) -> Self::Output {
                    self.0.validate_joints::<N>()
                }
            }
            with_dof(self.dof(), Joints(self)).unwrap_or(Ok(()))?;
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
            ("rt.bridge_priority", rt.bridge_priority),
        ] {
            if prio > 99 {
                return Err(invalid(
                    key,
                    prio,
                    "SCHED_FIFO priorities are 1..=99 (0 = normal scheduling)",
                ));
            }
        }
        rt.check_bridge_priority(rt.bridge_priority)
            .map_err(|rule| invalid("rt.bridge_priority", rt.bridge_priority, rule))?;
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
        if rt.watchdog_periods as f64 * period > bounds::WATCHDOG_S {
            return Err(invalid(
                "rt.watchdog_periods",
                rt.watchdog_periods,
                format!(
                    "the safe state must come within {} s of the last command ({} periods of {} s is more)",
                    bounds::WATCHDOG_S,
                    rt.watchdog_periods,
                    period
                ),
            ));
        }
        let connect_timeout = to_seconds(rt.connect_timeout);
        positive("rt.connect_timeout", connect_timeout)?;
        within("rt.connect_timeout", connect_timeout, bounds::TIMEOUT_S)?;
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
        let spin_max = bounds::SPIN_FRACTION * period;
        for (key, v, lo_open) in [
            ("rt.spin_window", to_seconds(rt.spin_window), true),
            ("rt.spin_lead", to_seconds(rt.spin_lead), false),
        ] {
            // (A Duration is finite and >= 0: the parser refused the rest, naming the key.)
            if (lo_open && v == 0.0) || v > spin_max {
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
                    "plant and controller share CPU {}: the spinning side would hold the CPU the other needs to answer; use wait = \"event\" on one CPU, or pin them apart (e.g. rt.controller_cpu = 1)",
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
        let peer_timeout = to_seconds(self.ipc.peer_timeout);
        positive("ipc.peer_timeout", peer_timeout)?;
        within("ipc.peer_timeout", peer_timeout, bounds::TIMEOUT_S)?;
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
        lg.log_format()?;

        Ok(self.warnings())
    }

    /// The per-joint keys (drive limit, controller, trajectory) for a plant with N joints.
    fn validate_joints<const N: usize>(&self) -> Result<(), ConfigError> {
        self.plant.drive_limit::<N>()?;
        let c = &self.controller;
        c.output_limit::<N>()?;
        self.check_known_model_keys()?;
        for law in c.laws_to_check() {
            c.check_law::<N>(law)?;
        }
        if c.max_catch_up == 0 || c.max_catch_up > bounds::MAX_CATCH_UP {
            return Err(invalid(
                "controller.max_catch_up",
                c.max_catch_up,
                format!("must be 1..={}", bounds::MAX_CATCH_UP),
            ));
        }
        self.trajectory.poles()?;
        self.trajectory.references::<N>()?;
        Ok(())
    }

    fn warnings(&self) -> Vec<ConfigWarning> {
        let mut w = Vec::new();
        let tenth_nyquist = 0.05 / to_seconds(self.timing.period);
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
        {
            struct Warn<'a>(&'a Config, usize, f64);
            impl LawVisitor for Warn<'_> {
                type Output = Vec<fuzzyloop_control::LawWarning>;
                fn visit<F: fuzzyloop_control::LawFamily>(self, p: &F::Params) -> Self::Output {
                    // The laws' Ts is f64 seconds (their discrete-time formulas).
                    F::warnings(p, self.1, self.2, to_seconds(self.0.timing.period))
                }
            }
            let m1 = self.known_inertia_lower_bound();
            for lw in c.visit_law(c.law, Warn(self, self.dof(), m1)) {
                let table = format!("controller.{}", c.law.name());
                let keys: Vec<String> = (lw.keys.iter().map(|k| format!("{table}.{k}")))
                    .chain(lw.run_keys.iter().map(|k| k.to_string()))
                    .collect();
                w.push(ConfigWarning {
                    key: keys.join(", "),
                    message: lw.message,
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
    /// Validate `config` (its selected model's and law's tables made explicit first); Ok
    /// carries its warnings.
    pub fn new(mut config: Config) -> Result<(Self, Vec<ConfigWarning>), ConfigError> {
        config.fill_model_defaults();
        let warnings = config.validate()?;
        Ok((Self(config), warnings))
    }

    /// Parse and validate TOML text (warnings dropped).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg = Config::parse_toml(text, None)?;
        cfg.validate()?;
        Ok(Self(cfg))
    }

    /// Read, parse and validate a file; returns the config and its warnings.
    pub fn load(path: &std::path::Path) -> Result<(Self, Vec<ConfigWarning>), ConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: p.clone(),
            source,
        })?;
        Self::from_file_text(&text, &p)
    }

    /// Parse and validate the text of the file `path` (already read); a value error names
    /// the file and the line of its key ([`ConfigError::InFile`]). Returns the config and its
    /// warnings.
    pub fn from_file_text(
        text: &str,
        path: &str,
    ) -> Result<(Self, Vec<ConfigWarning>), ConfigError> {
        let cfg = Config::parse_toml(text, Some(path))?;
        let warnings = cfg.validate().map_err(|e| match e {
            ConfigError::Invalid { ref key, .. } => ConfigError::InFile {
                line: locate::key_line(text, key),
                path: path.to_string(),
                invalid: Box::new(e),
            },
            e => e,
        })?;
        Ok((Self(cfg), warnings))
    }

    /// The same run with another law (its table filled with its defaults when absent),
    /// validated again.
    pub fn with_law(&self, law: LawKind) -> Result<Self, ConfigError> {
        let mut cfg = self.0.clone();
        cfg.controller.law = law;
        Ok(Self::new(cfg)?.0)
    }

    /// A changed copy, validated again; Ok carries its warnings.
    pub fn modified(
        &self,
        change: impl FnOnce(&mut Config),
    ) -> Result<(Self, Vec<ConfigWarning>), ConfigError> {
        let mut cfg = self.0.clone();
        change(&mut cfg);
        Self::new(cfg)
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

impl Default for ValidConfig {
    /// The paper run (paper.md §5). Valid by construction: `tests::defaults_are_valid`.
    fn default() -> Self {
        let mut cfg = Config::default();
        cfg.fill_model_defaults();
        Self(cfg)
    }
}

impl AsRef<Config> for ValidConfig {
    fn as_ref(&self) -> &Config {
        &self.0
    }
}

#[cfg(test)]
mod tests;
