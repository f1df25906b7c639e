//! One TOML file describes a whole run: timing, plant, controller, trajectory, real-time
//! setup, IPC and logging. Every key has a default, and the defaults are exactly paper.md's,
//! so an empty file (or none) is the paper run.
//!
//! ```
//! let cfg = fuzzyloop_config::Config::from_toml_str("[controller]\nk = [0.2]\n").unwrap();
//! assert_eq!(cfg.controller.k, vec![0.2]);
//! assert_eq!(cfg.timing.period, 1e-3);
//! let err = fuzzyloop_config::Config::from_toml_str("[controller]\ndelta1 = 0.0\n").unwrap_err();
//! assert!(err.to_string().contains("controller.delta1"));
//! ```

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
}

fn invalid(key: &str, value: impl std::fmt::Debug, rule: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        value: format!("{value:?}"),
        rule: rule.into(),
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
    /// Ts [s].
    pub period: f64,
    /// Length of a run [s].
    pub duration: f64,
    /// RK4 substeps of the plant per period.
    pub substeps: u32,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            period: 1e-3,
            duration: 10.0,
            substeps: 10,
        }
    }
}

/// Which plant model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantModel {
    /// DC motor with gearbox and LuGre friction (5.1)–(5.4), n = 1.
    DcMotorLugre,
}

impl PlantModel {
    /// Degrees of freedom n.
    pub fn dof(self) -> usize {
        match self {
            Self::DcMotorLugre => 1,
        }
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
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            model: PlantModel::DcMotorLugre,
            inertia: 0.0023,
            sigma0: 260.0,
            sigma1: 0.6,
            sigma2: 0.012,
            coulomb: 0.28,
            stiction: 0.34,
            stribeck_velocity: 0.01,
            initial_position: vec![0.0],
            initial_velocity: vec![0.0],
            initial_bristle: vec![0.0],
        }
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

/// How ρ_W and ε_N are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundsKind {
    /// Estimated on line, (4.21)–(4.24).
    Adaptive,
    /// Given as `rho_w`, `eps_n`, (4.9)–(4.10).
    Known,
}

/// The fuzzy logic system (5.6)–(5.8): input q̇, one Gaussian set per rule and input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlsConfig {
    /// Centres x̄ˡ, one list (per input) per rule [rad/s].
    pub centres: Vec<Vec<f64>>,
    /// Widths σˡ, same shape as `centres` [rad/s].
    pub widths: Vec<Vec<f64>>,
    /// W0, one row per joint, one column per rule [Nm].
    pub nominal_weights: Vec<Vec<f64>>,
}

impl Default for FlsConfig {
    fn default() -> Self {
        Self {
            centres: vec![vec![0.05], vec![-0.05]],
            widths: vec![vec![0.05], vec![0.05]],
            nominal_weights: vec![vec![0.1, -0.1]],
        }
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
    /// The inertia the controller believes (known part J q̈_r); empty = the plant's.
    pub known_inertia: Vec<f64>,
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
    /// The FLS.
    pub fls: FlsConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            law: LawKind::Robust,
            lambda: vec![20.0],
            k: vec![0.1],
            u_limit: vec![5.0],
            known_inertia: vec![],
            bounds: BoundsKind::Adaptive,
            gamma1: 2.0,
            gamma2: 2.0,
            sigma1: 0.1,
            sigma2: 0.1,
            delta1: 0.1,
            delta2: 0.1,
            rho0: 0.0,
            eps0: 0.0,
            rho_w: 0.5,
            eps_n: 0.5,
            freeze_adaptation_on_miss: true,
            fls: FlsConfig::default(),
        }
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
    /// Frequency [Hz].
    pub frequency: f64,
    /// Offset per joint [rad].
    pub offset: Vec<f64>,
    /// Step time [s].
    pub step_time: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            a: 5.0,
            b: 20.0,
            reference: ReferenceKind::Sine,
            amplitude: vec![1.0],
            frequency: 0.2,
            offset: vec![0.0],
            step_time: 0.0,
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
    /// How long the plant waits for the controller before ticking [s].
    pub connect_timeout: f64,
    /// Controller waits by spinning on the subscriber instead of sleeping on the event.
    pub busy_wait: bool,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            plant_priority: 80,
            controller_priority: 79,
            plant_cpu: 0,
            controller_cpu: 1,
            lock_memory: true,
            require: false,
            watchdog_periods: 10,
            connect_timeout: 5.0,
            busy_wait: false,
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
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            instance: "fuzzyloop".into(),
            logger_buffer: 1024,
        }
    }
}

/// Logger output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// Parent directory of run directories.
    pub dir: String,
}

impl Default for LoggingConfig {
    fn default() -> Self {
        Self { dir: "runs".into() }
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

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(key, v, "must be a finite number"))
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, v, "must be finite and > 0"))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, v, "must be finite and >= 0"))
    }
}

fn per_joint(
    key: &str,
    v: &[f64],
    n: usize,
    each: fn(&str, f64) -> Result<(), ConfigError>,
) -> Result<(), ConfigError> {
    if v.len() != n {
        return Err(invalid(
            key,
            v,
            format!(
                "needs one value per joint: the plant has n = {n}, {} given",
                v.len()
            ),
        ));
    }
    for (i, x) in v.iter().enumerate() {
        each(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

/// Most rules an FLS may have (the compile-time capacity of the controller).
pub const MAX_RULES: usize = 16;

impl Config {
    /// Parse and validate TOML text (warnings are dropped; see [`Config::validate`]).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: None,
            message: e.to_string(),
        })?;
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
        let cfg: Config = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: Some(p),
            message: e.to_string(),
        })?;
        let warnings = cfg.validate()?;
        Ok((cfg, warnings))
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

    /// Check every rule; Ok carries warnings (legal but suspicious settings).
    pub fn validate(&self) -> Result<Vec<ConfigWarning>, ConfigError> {
        let n = self.dof();
        let t = &self.timing;
        positive("timing.period", t.period)?;
        positive("timing.duration", t.duration)?;
        if t.substeps == 0 {
            return Err(invalid("timing.substeps", t.substeps, "must be >= 1"));
        }
        if t.duration < t.period {
            return Err(invalid(
                "timing.duration",
                t.duration,
                "must be at least one period",
            ));
        }

        let p = &self.plant;
        positive("plant.inertia", p.inertia)?;
        positive("plant.sigma0", p.sigma0)?;
        non_negative("plant.sigma1", p.sigma1)?;
        non_negative("plant.sigma2", p.sigma2)?;
        positive("plant.coulomb", p.coulomb)?;
        non_negative("plant.stiction", p.stiction)?;
        positive("plant.stribeck_velocity", p.stribeck_velocity)?;
        if p.stiction < p.coulomb {
            return Err(invalid(
                "plant.stiction",
                p.stiction,
                format!("must be >= plant.coulomb ({})", p.coulomb),
            ));
        }
        per_joint("plant.initial_position", &p.initial_position, n, finite)?;
        per_joint("plant.initial_velocity", &p.initial_velocity, n, finite)?;
        per_joint("plant.initial_bristle", &p.initial_bristle, n, finite)?;

        let c = &self.controller;
        per_joint("controller.lambda", &c.lambda, n, positive)?;
        per_joint("controller.k", &c.k, n, positive)?;
        per_joint("controller.u_limit", &c.u_limit, n, positive)?;
        if !c.known_inertia.is_empty() {
            per_joint("controller.known_inertia", &c.known_inertia, n, positive)?;
        }
        positive("controller.gamma1", c.gamma1)?;
        positive("controller.gamma2", c.gamma2)?;
        positive("controller.sigma1", c.sigma1)?;
        positive("controller.sigma2", c.sigma2)?;
        positive("controller.delta1", c.delta1)?;
        positive("controller.delta2", c.delta2)?;
        non_negative("controller.rho0", c.rho0)?;
        non_negative("controller.eps0", c.eps0)?;
        non_negative("controller.rho_w", c.rho_w)?;
        non_negative("controller.eps_n", c.eps_n)?;

        let f = &c.fls;
        let rules = f.centres.len();
        if rules == 0 || rules > MAX_RULES {
            return Err(invalid(
                "controller.fls.centres",
                &f.centres,
                format!("needs 1 to {MAX_RULES} rules, {rules} given"),
            ));
        }
        if f.widths.len() != rules {
            return Err(invalid(
                "controller.fls.widths",
                &f.widths,
                format!(
                    "needs one entry per rule: {rules} rules, {} given",
                    f.widths.len()
                ),
            ));
        }
        for l in 0..rules {
            per_joint(
                &format!("controller.fls.centres[{l}]"),
                &f.centres[l],
                n,
                finite,
            )?;
            per_joint(
                &format!("controller.fls.widths[{l}]"),
                &f.widths[l],
                n,
                positive,
            )?;
        }
        if f.nominal_weights.len() != n {
            return Err(invalid(
                "controller.fls.nominal_weights",
                &f.nominal_weights,
                format!(
                    "needs one row per joint: n = {n}, {} given",
                    f.nominal_weights.len()
                ),
            ));
        }
        for (j, row) in f.nominal_weights.iter().enumerate() {
            let key = format!("controller.fls.nominal_weights[{j}]");
            if row.len() != rules {
                return Err(invalid(
                    &key,
                    row,
                    format!(
                        "needs one weight per rule: {rules} rules, {} given",
                        row.len()
                    ),
                ));
            }
            for (l, w) in row.iter().enumerate() {
                finite(&format!("{key}[{l}]"), *w)?;
            }
        }

        let tr = &self.trajectory;
        positive("trajectory.a", tr.a)?;
        positive("trajectory.b", tr.b)?;
        non_negative("trajectory.frequency", tr.frequency)?;
        finite("trajectory.step_time", tr.step_time)?;
        per_joint("trajectory.amplitude", &tr.amplitude, n, finite)?;
        per_joint("trajectory.offset", &tr.offset, n, finite)?;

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
        positive("rt.connect_timeout", rt.connect_timeout)?;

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
        if self.ipc.logger_buffer == 0 {
            return Err(invalid(
                "ipc.logger_buffer",
                self.ipc.logger_buffer,
                "must be >= 1",
            ));
        }
        if self.logging.dir.is_empty() {
            return Err(invalid(
                "logging.dir",
                &self.logging.dir,
                "must not be empty",
            ));
        }

        Ok(self.warnings())
    }

    fn warnings(&self) -> Vec<ConfigWarning> {
        let mut w = Vec::new();
        let c = &self.controller;
        if c.law == LawKind::Robust {
            // Initial loop gain near s = 0 with the largest possible ‖ξ‖ = 1 (paper.md §4).
            let (rho, eps) = match c.bounds {
                BoundsKind::Adaptive => (c.rho0, c.eps0),
                BoundsKind::Known => (c.rho_w, c.eps_n),
            };
            let kmax = c.k.iter().cloned().fold(0.0, f64::max);
            let gain = kmax + rho * rho / c.delta1 + eps * eps / c.delta2;
            let m1 = self
                .known_inertia()
                .iter()
                .cloned()
                .fold(f64::INFINITY, f64::min);
            let limit = 2.0 * m1 / self.timing.period;
            if gain > limit {
                w.push(ConfigWarning {
                    key: "controller.delta1".into(),
                    message: format!(
                        "initial loop gain near s = 0, K + rho^2/delta1 + eps^2/delta2 = {gain:.3}, exceeds the discrete-time limit 2*J/Ts = {limit:.3}: \
                         the loop will chatter and the bound estimates grow; raise delta1/delta2, lower rho0/eps0 (or rho_w/eps_n) or shorten timing.period"
                    ),
                });
            }
        }
        w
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
            (c.trajectory.a, c.trajectory.b, c.trajectory.frequency),
            (5.0, 20.0, 0.2)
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
        ];
        for (text, key) in cases {
            let msg = err_of(text);
            assert!(msg.contains(&format!("`{key}`")), "{text:?} gave {msg:?}");
        }
    }

    #[test]
    fn unknown_keys_are_rejected_by_name() {
        let msg = err_of("[controller]\ndelta3 = 0.1");
        assert!(msg.contains("delta3"), "{msg}");
        let msg = err_of("[plantt]\ninertia = 1.0");
        assert!(msg.contains("plantt"), "{msg}");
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
}
