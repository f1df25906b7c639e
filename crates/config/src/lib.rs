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

use fuzzyloop_control::{
    defaults as law_defaults, validate_nominal_weights, validate_output_limit, BoundEstimation,
    ControlError, EstimatorParams, Gains, KnownInertia, KnownModel,
};
use fuzzyloop_fls::{FlsError, FuzzyBasis, Rule};
use fuzzyloop_plant::{
    validate_drive_limit, ArmDynamics, ArmParams, JointFriction, LuGre, MotorParams, PlantError,
    DEFAULT_DRIVE_LIMIT,
};
use fuzzyloop_trajectory::{FilterPoles, Reference, TrajectoryError, DEFAULT_STEP_TIME};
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
}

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
}

impl PlantModel {
    /// Degrees of freedom n.
    pub fn dof(self) -> usize {
        match self {
            Self::DcMotorLugre => 1,
            Self::TwoLinkArm => 2,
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
    /// The arm's parameters (`model = "two_link_arm"`); absent = [`ArmConfig::default`].
    /// Not printed when absent, so the motor's file is unchanged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm: Option<ArmConfig>,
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
            arm: None,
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

    /// The drive limit of a plant with n joints, checked by
    /// `fuzzyloop_plant::validate_drive_limit`; an error names the key.
    pub fn drive_limit<const N: usize>(&self) -> Result<[f64; N], ConfigError> {
        joints("plant.drive_limit", &self.drive_limit, N)?;
        validate_drive_limit(&self.drive_limit).map_err(plant_error)?;
        Ok(core::array::from_fn(|j| self.drive_limit[j]))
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
    /// The rules P, N on q̇ and W0 of `fuzzyloop_control::defaults`.
    fn default() -> Self {
        let rules = law_defaults::FLS_RULES;
        Self {
            centres: rules.iter().map(|r| r.centre.to_vec()).collect(),
            widths: rules.iter().map(|r| r.width.to_vec()).collect(),
            nominal_weights: vec![law_defaults::NOMINAL_WEIGHTS.to_vec()],
        }
    }
}

impl FlsConfig {
    /// The rules, each checked by [`Rule::new`], their number by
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
            joints(&format!("controller.fls.centres[{l}]"), &self.centres[l], N)?;
            joints(&format!("controller.fls.widths[{l}]"), &self.widths[l], N)?;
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
    /// [`FilterPoles::default`] and [`Reference::default`] of `fuzzyloop_trajectory`.
    fn default() -> Self {
        let poles = FilterPoles::default();
        // Parameters the default reference does not use keep the neutral value 0.
        let (reference, amplitude, frequency, offset, step_time) = match Reference::default() {
            Reference::Sine {
                amplitude,
                frequency,
                offset,
            } => (
                ReferenceKind::Sine,
                amplitude,
                frequency,
                offset,
                DEFAULT_STEP_TIME,
            ),
            Reference::Square {
                amplitude,
                frequency,
                offset,
            } => (
                ReferenceKind::Square,
                amplitude,
                frequency,
                offset,
                DEFAULT_STEP_TIME,
            ),
            Reference::Step { amplitude, time } => (ReferenceKind::Step, amplitude, 0.0, 0.0, time),
            Reference::Constant { value } => {
                (ReferenceKind::Constant, 0.0, 0.0, value, DEFAULT_STEP_TIME)
            }
        };
        Self {
            a: poles.a,
            b: poles.b,
            reference,
            amplitude: vec![amplitude],
            frequency,
            offset: vec![offset],
            step_time,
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
        for j in 0..N {
            let key = |e: TrajectoryError| match e.parameter() {
                "amplitude" => format!("trajectory.amplitude[{j}]"),
                "offset" | "value" => format!("trajectory.offset[{j}]"),
                "time" => "trajectory.step_time".to_string(),
                other => format!("trajectory.{other}"),
            };
            for probe in [
                Reference::Sine {
                    amplitude: self.amplitude[j],
                    frequency: self.frequency,
                    offset: self.offset[j],
                },
                Reference::Step {
                    amplitude: self.amplitude[j],
                    time: self.step_time,
                },
            ] {
                probe.validate().map_err(|e| trajectory_error(e, &key(e)))?;
            }
        }
        Ok(core::array::from_fn(|j| match self.reference {
            ReferenceKind::Sine => Reference::Sine {
                amplitude: self.amplitude[j],
                frequency: self.frequency,
                offset: self.offset[j],
            },
            ReferenceKind::Square => Reference::Square {
                amplitude: self.amplitude[j],
                frequency: self.frequency,
                offset: self.offset[j],
            },
            ReferenceKind::Step => Reference::Step {
                amplitude: self.amplitude[j],
                time: self.step_time,
            },
            ReferenceKind::Constant => Reference::Constant {
                value: self.offset[j],
            },
        }))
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
    /// Start a new log segment once the current one reaches this many bytes (0 = never;
    /// else at least [`MIN_ROTATE_SIZE`]). docs/log-format.md, "Segments".
    pub rotate_size: u64,
    /// Start a new log segment after this long [s] (0 = never; number or "1h").
    #[serde(deserialize_with = "seconds")]
    pub rotate_interval: f64,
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

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, v, "must be finite and > 0"))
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
        PlantError::StictionBelowCoulomb { fc, .. } => {
            format!("must be >= plant.arm.friction[{j}].coulomb ({fc})")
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
            message: e.to_string(),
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
            path: Some(p),
            message: e.to_string(),
        })?;
        cfg.fill_model_defaults();
        let warnings = cfg.validate()?;
        Ok((cfg, warnings))
    }

    /// Make the selected model's optional table explicit: an arm config without
    /// `[plant.arm]` gets [`ArmConfig::default`], so that `config print` shows the arm's
    /// parameters and printing and parsing back round-trips. The motor's config is untouched.
    pub fn fill_model_defaults(&mut self) {
        if self.plant.model == PlantModel::TwoLinkArm && self.plant.arm.is_none() {
            self.plant.arm = Some(ArmConfig::default());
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
        let e = self.controller.model_error.unwrap_or(0.0);
        if !(e.is_finite() && e > -1.0) {
            return Err(invalid(
                "controller.model_error",
                e,
                "must be finite and > -1 (masses and inertias times 1 + model_error)",
            ));
        }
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

    /// m1 of the controller's known model (the gain limit 2·m1/Ts), for the warnings.
    fn known_inertia_lower_bound(&self) -> f64 {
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
        }
    }

    /// Check every rule; Ok carries warnings (legal but suspicious settings). The rules on
    /// values are the domain crates' (`validate` of each parameter set); here the shape of
    /// the file and run-level settings are checked.
    pub fn validate(&self) -> Result<Vec<ConfigWarning>, ConfigError> {
        let t = &self.timing;
        positive("timing.period", t.period)?;
        positive("timing.duration", t.duration)?;
        if t.substeps == 0 {
            return Err(invalid("timing.substeps", t.substeps, "must be >= 1"));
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

        match self.plant.model {
            PlantModel::DcMotorLugre => {
                self.plant.motor_params()?;
                if let Some(e) = self.controller.model_error {
                    return Err(invalid(
                        "controller.model_error",
                        e,
                        "only for plant.model = \"two_link_arm\"; the motor's known model is controller.known_inertia",
                    ));
                }
                self.validate_joints::<1>()?;
            }
            PlantModel::TwoLinkArm => {
                self.plant.arm_params()?;
                if !self.controller.known_inertia.is_empty() {
                    return Err(invalid(
                        "controller.known_inertia",
                        &self.controller.known_inertia,
                        "only for the motor; the arm's known model is set by controller.model_error",
                    ));
                }
                self.validate_joints::<2>()?;
            }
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

        Ok(self.warnings())
    }

    /// The per-joint keys (drive limit, controller, trajectory) for a plant with N joints.
    fn validate_joints<const N: usize>(&self) -> Result<(), ConfigError> {
        self.plant.drive_limit::<N>()?;
        let c = &self.controller;
        c.gains::<N>()?;
        c.output_limit::<N>()?;
        match self.plant.model {
            PlantModel::DcMotorLugre => {
                self.known_model::<N>()?;
            }
            PlantModel::TwoLinkArm => {
                self.arm_known_dynamics()?;
            }
        }
        c.bound_estimation()?;
        if c.max_catch_up == 0 {
            return Err(invalid(
                "controller.max_catch_up",
                c.max_catch_up,
                "must be >= 1",
            ));
        }
        c.fls.rules::<N>()?;
        c.fls.nominal_weights::<N>()?;
        self.trajectory.poles()?;
        self.trajectory.references::<N>()?;
        Ok(())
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
            let m1 = self.known_inertia_lower_bound();
            let limit = fuzzyloop_control::discrete_gain_limit(m1, self.timing.period);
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

[controller]
law = "robust"
lambda = [20.0]
k = [0.1]
u_limit = [5.0]
known_inertia = []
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
centres = [[0.05], [-0.05]]
widths = [[0.05], [0.05]]
nominal_weights = [[0.1, -0.1]]

[trajectory]
a = 5.0
b = 20.0
reference = "sine"
amplitude = [1.0]
frequency = 0.2
offset = [0.0]
step_time = 0.0

[rt]
plant_priority = 80
controller_priority = 79
plant_cpu = 0
controller_cpu = 1
lock_memory = true
require = false
watchdog_periods = 10
connect_timeout = 5.0
busy_wait = false

[ipc]
instance = "fuzzyloop"
logger_buffer = 1024

[logging]
dir = "runs"
rotate_size = 268435456
rotate_interval = 0.0
"#;
        assert_eq!(Config::default().to_toml_string(), expected);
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
        let e = Config::from_toml_str("[logging]\nrotate_size = 100\n").unwrap_err();
        assert!(
            e.to_string().contains("logging.rotate_size") && e.to_string().contains("100"),
            "{e}"
        );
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
