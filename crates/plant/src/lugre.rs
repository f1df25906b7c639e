use crate::{rk4_step, Plant, StepReport};
use nalgebra::SVector;

/// Why plant parameters were rejected. Each variant names the parameter (the field name of
/// [`MotorParams`] / [`LuGre`] / [`ArmDynamics`](crate::ArmDynamics) /
/// [`JointFriction`](crate::JointFriction), `q0`, `qdot0`, `z0` for the initial state) and,
/// for a parameter of one joint of a multi-joint plant, the joint (`joint`, see
/// [`PlantError::joint`]; `None` for the motor's and for whole-plant parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlantError {
    /// A parameter that must be finite and > 0 was not (per joint:
    /// [`JointNotPositive`](Self::JointNotPositive)).
    NotPositive { name: &'static str, value: f64 },
    /// A parameter that must be finite and ≥ 0 was not.
    Negative {
        name: &'static str,
        value: f64,
        joint: Option<usize>,
    },
    /// A parameter that must be finite (any sign) was not.
    NotFinite {
        name: &'static str,
        value: f64,
        joint: Option<usize>,
    },
    /// A per-joint parameter (`drive_limit`, the arm's `mass`, …) that must be finite and > 0
    /// was not.
    JointNotPositive {
        name: &'static str,
        joint: usize,
        value: f64,
    },
    /// Fs < Fc: the Stribeck curve g(v) (5.3) would rise with speed.
    StictionBelowCoulomb {
        fs: f64,
        fc: f64,
        joint: Option<usize>,
    },
    /// A parameter outside its physical bounds ([`bounds`]): finite and of the right sign, but
    /// no machine of this bench has it (an inertia of 1e-30 kg·m² made every period a plant
    /// fault), or an initial state the integrator cannot hold.
    OutOfRange {
        name: &'static str,
        value: f64,
        min: f64,
        max: f64,
        joint: Option<usize>,
    },
}

/// Physical bounds of the plant parameters (issue 24, item 5): wide enough for every machine
/// from a miniature servo to a large industrial joint, narrow enough that the RK4 integrator
/// at the bench's periods and the f64 state stay meaningful. Each is `(min, max)` of the
/// magnitude (signed parameters: |value|), in SI units. docs/config.md lists them.
pub mod bounds {
    /// Inertias, motor or joint [kg·m²] (a miniature servo's rotor is ~1e-7).
    pub const INERTIA: (f64, f64) = (1e-8, 1e4);
    /// Link masses [kg].
    pub const MASS: (f64, f64) = (1e-4, 1e4);
    /// Link lengths and centre-of-mass distances [m].
    pub const LENGTH: (f64, f64) = (1e-4, 1e2);
    /// Gravitational acceleration [m/s²] (0: horizontal; up to 10 g).
    pub const GRAVITY: f64 = 100.0;
    /// Gravity torque amplitudes, Coulomb and stiction levels [Nm].
    pub const TORQUE: f64 = 1e5;
    /// LuGre σ0, bristle stiffness [Nm/rad].
    pub const SIGMA0: (f64, f64) = (1e-6, 1e9);
    /// LuGre Coulomb and stiction levels Fc, Fs [Nm]: above 0 by enough that the substeps'
    /// constants σ1·σ0/Fc (scaled by 1/J, [`LuGreTerms`](super::LuGreTerms)) stay finite
    /// (≤ 1e6·1e9/1e-9·1e8 = 1e32); a friction of a nano-newton-metre is none.
    pub const FRICTION_LEVEL: (f64, f64) = (1e-9, TORQUE);
    /// LuGre σ1 and viscous coefficients (σ2, viscous) [Nm·s/rad].
    pub const DAMPING: f64 = 1e6;
    /// Stribeck velocity [rad/s].
    pub const STRIBECK_VELOCITY: (f64, f64) = (1e-6, 1e3);
    /// |q(0)| [rad] (a thousand turns at most).
    pub const POSITION: f64 = 1e4;
    /// |q̇(0)| [rad/s].
    pub const VELOCITY: f64 = 1e4;
    /// |z(0)|, bristle deflection [rad] (σ0·z is a torque: Fs/σ0 ~ 1e-3 in the paper).
    pub const BRISTLE: f64 = 1.0;
}

/// `Ok` when min <= |value| <= max (value already checked finite and of its sign).
pub(crate) fn in_range(
    name: &'static str,
    value: f64,
    (min, max): (f64, f64),
    joint: Option<usize>,
) -> Result<(), PlantError> {
    let a = libm::fabs(value);
    // 0 is allowed where min is 0 (a frictionless joint, no gravity).
    if a <= max && (a >= min || (min == 0.0 && a == 0.0)) {
        Ok(())
    } else {
        Err(PlantError::OutOfRange {
            name,
            value,
            min,
            max,
            joint,
        })
    }
}

impl PlantError {
    /// The parameter it concerns (`"stiction"` for
    /// [`StictionBelowCoulomb`](Self::StictionBelowCoulomb)).
    pub fn parameter(&self) -> &'static str {
        match *self {
            Self::NotPositive { name, .. }
            | Self::Negative { name, .. }
            | Self::NotFinite { name, .. }
            | Self::JointNotPositive { name, .. } => name,
            Self::StictionBelowCoulomb { .. } => "stiction",
            Self::OutOfRange { name, .. } => name,
        }
    }

    /// The offending value.
    pub fn value(&self) -> f64 {
        match *self {
            Self::NotPositive { value, .. }
            | Self::Negative { value, .. }
            | Self::NotFinite { value, .. }
            | Self::JointNotPositive { value, .. } => value,
            Self::StictionBelowCoulomb { fs, .. } => fs,
            Self::OutOfRange { value, .. } => value,
        }
    }

    /// The joint whose parameter it is (`None` for a parameter of the whole plant and for
    /// the motor's).
    pub fn joint(&self) -> Option<usize> {
        match *self {
            Self::NotPositive { .. } => None,
            Self::JointNotPositive { joint, .. } => Some(joint),
            Self::Negative { joint, .. }
            | Self::NotFinite { joint, .. }
            | Self::StictionBelowCoulomb { joint, .. }
            | Self::OutOfRange { joint, .. } => joint,
        }
    }

    /// The same error attributed to `joint` ([`NotPositive`](Self::NotPositive) becomes
    /// [`JointNotPositive`](Self::JointNotPositive), the others get `joint: Some(joint)`).
    /// Reports a joint's friction parameters, checked by [`LuGre::validate`], under that
    /// joint.
    pub fn at_joint(self, joint: usize) -> Self {
        match self {
            Self::NotPositive { name, value } | Self::JointNotPositive { name, value, .. } => {
                Self::JointNotPositive { name, joint, value }
            }
            Self::Negative { name, value, .. } => Self::Negative {
                name,
                value,
                joint: Some(joint),
            },
            Self::NotFinite { name, value, .. } => Self::NotFinite {
                name,
                value,
                joint: Some(joint),
            },
            Self::StictionBelowCoulomb { fs, fc, .. } => Self::StictionBelowCoulomb {
                fs,
                fc,
                joint: Some(joint),
            },
            Self::OutOfRange {
                name,
                value,
                min,
                max,
                ..
            } => Self::OutOfRange {
                name,
                value,
                min,
                max,
                joint: Some(joint),
            },
        }
    }
}

/// `name` or `name[joint]`.
struct Named(&'static str, Option<usize>);

impl core::fmt::Display for Named {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.1 {
            Some(joint) => write!(f, "{}[{joint}]", self.0),
            None => write!(f, "{}", self.0),
        }
    }
}

impl core::fmt::Display for PlantError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::NotPositive { name, value } => {
                write!(f, "{name} = {value} must be finite and > 0")
            }
            Self::Negative { name, value, joint } => {
                write!(
                    f,
                    "{} = {value} must be finite and >= 0",
                    Named(name, joint)
                )
            }
            Self::NotFinite { name, value, joint } => {
                write!(f, "{} = {value} must be finite", Named(name, joint))
            }
            Self::JointNotPositive { name, joint, value } => {
                write!(f, "{name}[{joint}] = {value} must be finite and > 0")
            }
            Self::StictionBelowCoulomb { fs, fc, joint } => write!(
                f,
                "{} Fs = {fs} must be >= Coulomb level Fc = {fc}",
                Named("stiction", joint)
            ),
            Self::OutOfRange {
                name,
                value,
                min,
                max,
                joint,
            } => {
                write!(
                    f,
                    "{} = {value} is outside its physical bounds: ",
                    Named(name, joint)
                )?;
                if min > 0.0 {
                    write!(f, "|value| must be in [{min:e}, {max:e}]")
                } else {
                    write!(f, "|value| must be <= {max:e}")
                }
            }
        }
    }
}

impl core::error::Error for PlantError {}

/// The drive's own symmetric torque limit per joint [Nm] by default: the plant emulator
/// applies at most ±this whatever the controller sends (equal to the paper's ±5 Nm output
/// limit, so the paper run never meets it).
pub const DEFAULT_DRIVE_LIMIT: f64 = 5.0;

/// Check a drive limit: every joint's finite and > 0 ([`PlantError::JointNotPositive`]
/// `drive_limit`).
pub fn validate_drive_limit(limit: &[f64]) -> Result<(), PlantError> {
    for (joint, &value) in limit.iter().enumerate() {
        if !(value.is_finite() && value > 0.0) {
            return Err(PlantError::JointNotPositive {
                name: "drive_limit",
                joint,
                value,
            });
        }
    }
    Ok(())
}

/// LuGre friction model, eqs. (5.2)–(5.4). As a table (`[plant.motor.friction]`, a joint of
/// `[[plant.arm.friction]]`): absent keys take the Sec. V motor's values.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct LuGre {
    /// σ0, bristle stiffness of (5.2), (5.4) [Nm/rad]; > 0.
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::SIGMA0.0, max = bounds::SIGMA0.1)))]
    pub sigma0: f64,
    /// σ1, bristle damping of (5.4) [Nm·s/rad]; ≥ 0. Not the controller's σ1
    /// (`controller.robust.sigma1`).
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::DAMPING)))]
    pub sigma1: f64,
    /// σ2, viscous friction of (5.4) [Nm·s/rad]; ≥ 0.
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = bounds::DAMPING)))]
    pub sigma2: f64,
    /// Fc, Coulomb level of g(v) (5.3) [Nm]; > 0.
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::FRICTION_LEVEL.0, max = bounds::FRICTION_LEVEL.1)))]
    pub coulomb: f64,
    /// Fs, stiction level of g(v) (5.3) [Nm]; ≥ Fc.
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::FRICTION_LEVEL.0, max = bounds::FRICTION_LEVEL.1)))]
    pub stiction: f64,
    /// vs, Stribeck velocity of g(v) (5.3) [rad/s]; > 0.
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::STRIBECK_VELOCITY.0, max = bounds::STRIBECK_VELOCITY.1)))]
    pub stribeck_velocity: f64,
}

impl Default for LuGre {
    /// The Sec. V DC servo's friction (paper.md §5 table, after Olsson et al. 1998).
    fn default() -> Self {
        Self {
            sigma0: 260.0,
            sigma1: 0.6,
            sigma2: 0.012,
            coulomb: 0.28,
            stiction: 0.34,
            stribeck_velocity: 0.01,
        }
    }
}

/// |v|/vs beyond which e^{−(v/vs)²} of (5.3) is exactly +0 in f64: [`fuzzyloop_math::exp`]
/// returns 0 below −745.1332… (there it is `libm::exp`), and 27.3² = 745.29 (the margin,
/// 2·10⁻⁴ relative, is far above the few ulps of rounding in v/vs and r²). Above it
/// g(v) = Fc + (Fs − Fc)·0 = Fc exactly.
pub const STRIBECK_ZERO_RATIO: f64 = 27.3;

/// e^{−r²} of (5.3), out of line: inlined, the exp's table path made the RK4 derivative too
/// large for LLVM to inline it into `rk4_step`, and the sliding regime, which never calls it,
/// ran 650 more instructions per period (callgrind, issue 25 item 6).
#[inline(never)]
fn gaussian(r: f64) -> f64 {
    fuzzyloop_math::exp(-r * r)
}

impl LuGre {
    /// g(v) = Fc + (Fs − Fc) e^{−(v/vs)²}, eq. (5.3).
    ///
    /// Sliding faster than [`STRIBECK_ZERO_RATIO`]·vs (0.273 rad/s for the paper's motor, 85 %
    /// of the paper run's periods) the exponential is exactly 0, so g = Fc is returned without
    /// the product and the exp: the same bits, and the plant period's dependency chain (four
    /// g(v) per RK4 substep) loses its two longest links (issue 25 item 6). Infinite v gives
    /// Fc either way; NaN takes the formula.
    ///
    /// Below it (the stuck motor) the chain is v/vs, the exp and the division by g in
    /// [`bristle_rate`](Self::bristle_rate). v/vs is taken as v·(1/vs) (1/vs loop-invariant
    /// in the RK4 substeps; ≤ 1 ulp from the quotient; vs within `bounds::STRIBECK_VELOCITY` by
    /// `validate`, so 1/vs is finite and v = 0 gives 0) and the exp is
    /// [`fuzzyloop_math::exp`], table-driven without a division (≤ 1 ulp from `libm::exp`):
    /// both change the last bits of the state, not the model
    /// (docs/results/criterion-2026-12-18-issue25.md, 2026-12-25).
    #[inline]
    pub fn stribeck(&self, v: f64) -> f64 {
        if libm::fabs(v) > STRIBECK_ZERO_RATIO * self.stribeck_velocity {
            return self.coulomb;
        }
        let r = v * (1.0 / self.stribeck_velocity);
        self.coulomb + (self.stiction - self.coulomb) * gaussian(r)
    }

    /// ż = v − σ0 |v| z / g(v), eq. (5.2).
    ///
    /// Where g(v) = Fc exactly ([`STRIBECK_ZERO_RATIO`]) the division by g is a product with
    /// σ0/Fc (a constant of the parameters, hoisted out of the RK4 loop): the result differs
    /// from the division in the last bits only (≤ 2 ulp), and the substep's dependency chain
    /// loses a division (issue 25 item 6; docs/results/criterion-2026-12-18-issue25.md gives
    /// the effect on a 10 s run). The one home of this arithmetic is
    /// [`LuGreTerms::evaluate`].
    #[inline]
    pub fn bristle_rate(&self, z: f64, v: f64) -> f64 {
        self.terms(1.0).evaluate(z, v).rate
    }

    /// The constants of [`LuGreTerms`] for a force scaled by `scale` (1 for F itself; the
    /// motor takes 1/J, so that its q̈ = u/J − F/J needs no product after F).
    #[inline]
    pub fn terms(&self, scale: f64) -> LuGreTerms {
        LuGreTerms {
            friction: *self,
            sliding_speed: STRIBECK_ZERO_RATIO * self.stribeck_velocity,
            sigma0_over_fc: self.sigma0 / self.coulomb,
            sigma0: scale * self.sigma0,
            sigma1_sigma0: scale * self.sigma1 * self.sigma0,
            sliding_damping: scale * self.sigma1 * self.sigma0 / self.coulomb,
            viscous: scale * (self.sigma1 + self.sigma2),
        }
    }

    /// F = σ0 z + σ1 ż + σ2 v, eq. (5.4).
    #[inline]
    pub fn friction(&self, z: f64, v: f64) -> f64 {
        self.sigma0 * z + self.sigma1 * self.bristle_rate(z, v) + self.sigma2 * v
    }

    /// Check the parameters: σ0, Fc, vs finite and > 0; σ1, σ2, Fs finite and ≥ 0; Fs ≥ Fc.
    /// The one home of these rules ([`MotorParams::validate`] and the arm's per-joint friction
    /// use it; errors name the field, [`PlantError::at_joint`] attributes them to a joint).
    pub fn validate(&self) -> Result<(), PlantError> {
        for (name, value) in [
            ("sigma0", self.sigma0),
            ("coulomb", self.coulomb),
            ("stribeck_velocity", self.stribeck_velocity),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::NotPositive { name, value });
            }
        }
        for (name, value) in [
            ("sigma1", self.sigma1),
            ("sigma2", self.sigma2),
            ("stiction", self.stiction),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PlantError::Negative {
                    name,
                    value,
                    joint: None,
                });
            }
        }
        if self.stiction < self.coulomb {
            return Err(PlantError::StictionBelowCoulomb {
                fs: self.stiction,
                fc: self.coulomb,
                joint: None,
            });
        }
        in_range("sigma0", self.sigma0, bounds::SIGMA0, None)?;
        in_range("sigma1", self.sigma1, (0.0, bounds::DAMPING), None)?;
        in_range("sigma2", self.sigma2, (0.0, bounds::DAMPING), None)?;
        in_range("coulomb", self.coulomb, bounds::FRICTION_LEVEL, None)?;
        in_range("stiction", self.stiction, bounds::FRICTION_LEVEL, None)?;
        in_range(
            "stribeck_velocity",
            self.stribeck_velocity,
            bounds::STRIBECK_VELOCITY,
            None,
        )?;
        Ok(())
    }

    /// Steady sliding friction at constant v (ż = 0): g(v)·sgn(v) + σ2·v.
    pub fn steady_state(&self, v: f64) -> f64 {
        let sgn = if v > 0.0 {
            1.0
        } else if v < 0.0 {
            -1.0
        } else {
            0.0
        };
        self.stribeck(v) * sgn + self.sigma2 * v
    }
}

/// The LuGre model (5.2)–(5.4) as the RK4 substeps evaluate it, for a force scaled by a
/// constant c ([`LuGre::terms`]): ż of (5.2), and F of (5.4) with ż substituted,
///
/// c·F = c·σ0 z + c·σ1 (v − w z) + c·σ2 v = (c·σ0 − c·σ1·w) z + c·(σ1 + σ2) v,
/// w = σ0 |v| / g(v),
///
/// split into its z part and its v part. Written so, F depends on v through |v| → c·σ1·w →
/// c·σ0 − … → ·z, three dependent operations after w instead of the six of
/// σ0 z + σ1 (v − w z) + σ2 v followed by (u − F)·(1/J): the motor's substep chain (40
/// dependent evaluations per period) is latency-bound (issue 25 item 6). The sum rounds
/// differently from (5.4) as written ([`LuGre::friction`], which the logged friction column
/// keeps): a few ulps of F, a test holds them. ż is [`LuGre::bristle_rate`]'s, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LuGreTerms {
    friction: LuGre,
    /// [`STRIBECK_ZERO_RATIO`]·vs: faster than this g(v) = Fc exactly.
    sliding_speed: f64,
    /// σ0/Fc: w/|v| where g = Fc.
    sigma0_over_fc: f64,
    /// c·σ0.
    sigma0: f64,
    /// c·σ1·σ0: c·σ1·w = this·|v|/g(v).
    sigma1_sigma0: f64,
    /// c·σ1·σ0/Fc: c·σ1·w/|v| where g = Fc.
    sliding_damping: f64,
    /// c·(σ1 + σ2).
    viscous: f64,
}

/// ż and c·F at one (z, v), from [`LuGreTerms::evaluate`]: c·F = `elastic` + `viscous`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LuGreRates {
    /// ż, eq. (5.2).
    pub rate: f64,
    /// (c·σ0 − c·σ1·w)·z: the bristles' part of c·F.
    pub elastic: f64,
    /// c·(σ1 + σ2)·v: the velocity's part of c·F.
    pub viscous: f64,
}

impl LuGreRates {
    /// c·F, eq. (5.4) (rearranged, see [`LuGreTerms`]).
    #[inline]
    pub fn force(&self) -> f64 {
        self.elastic + self.viscous
    }
}

impl LuGreTerms {
    /// ż and the two parts of c·F at bristle state `z` and velocity `v`. Where the Stribeck
    /// exponential is exactly 0 (sliding faster than [`STRIBECK_ZERO_RATIO`]·vs) w is the
    /// product (σ0/Fc)·|v| (≤ 2 ulp from the quotient); below, the quotients by g(v)
    /// ([`LuGre::stribeck`]) — two independent divisions, issued together. NaN propagates.
    #[inline]
    pub fn evaluate(&self, z: f64, v: f64) -> LuGreRates {
        let a = libm::fabs(v);
        let (rate, damping) = if a > self.sliding_speed {
            (v - self.sigma0_over_fc * a * z, self.sliding_damping * a)
        } else {
            let g = self.friction.stribeck(v);
            (
                v - self.friction.sigma0 * a * z / g,
                self.sigma1_sigma0 * a / g,
            )
        };
        LuGreRates {
            rate,
            elastic: (self.sigma0 - damping) * z,
            viscous: self.viscous * v,
        }
    }
}

/// Parameters of the Sec. V DC servo (paper.md §5 table); as the table `[plant.motor]`
/// (`inertia`, `[plant.motor.friction]`), absent keys the paper's values.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct MotorParams {
    /// J of (5.1), the motor's and the gearbox's inertia [kg·m²]; > 0.
    #[cfg_attr(feature = "schema", schemars(range(min = bounds::INERTIA.0, max = bounds::INERTIA.1)))]
    pub inertia: f64,
    /// The LuGre friction F of (5.2)–(5.4).
    pub friction: LuGre,
    /// q(0) [rad], q̇(0) [rad/s], z(0) [rad]: not part of the table (the run's x(0) is
    /// `plant.initial_*`, common to every model).
    #[serde(skip)]
    pub initial: [f64; 3],
}

impl Default for MotorParams {
    /// paper.md §5: J = 0.0023 kg·m², the LuGre parameters of [`LuGre::default`], at rest at
    /// the origin.
    fn default() -> Self {
        Self {
            inertia: 0.0023,
            friction: LuGre::default(),
            initial: [0.0; 3],
        }
    }
}

impl MotorParams {
    /// Check every parameter (finite, signs, Fs ≥ Fc): the inertia here, the friction by
    /// [`LuGre::validate`], then the initial state (the config maps the errors to its keys).
    pub fn validate(&self) -> Result<(), PlantError> {
        let value = self.inertia;
        if !(value.is_finite() && value > 0.0) {
            return Err(PlantError::NotPositive {
                name: "inertia",
                value,
            });
        }
        self.friction.validate()?;
        for (name, value) in [
            ("q0", self.initial[0]),
            ("qdot0", self.initial[1]),
            ("z0", self.initial[2]),
        ] {
            if !value.is_finite() {
                return Err(PlantError::NotFinite {
                    name,
                    value,
                    joint: None,
                });
            }
        }
        in_range("inertia", self.inertia, bounds::INERTIA, None)?;
        initial_in_range(&self.initial, 1)
    }
}

/// The initial state x(0) = (q, q̇, z) per joint in its bounds ([`bounds::POSITION`] …),
/// laid out as `[q_0..q_n, qdot_0..qdot_n, z_0..z_n]` for `n` joints.
pub(crate) fn initial_in_range(initial: &[f64], n: usize) -> Result<(), PlantError> {
    for (k, &value) in initial.iter().enumerate() {
        let (name, max) = [
            ("q0", bounds::POSITION),
            ("qdot0", bounds::VELOCITY),
            ("z0", bounds::BRISTLE),
        ][k / n];
        let joint = (n > 1).then_some(k % n);
        in_range(name, value, (0.0, max), joint)?;
    }
    Ok(())
}

/// DC motor with gearbox and LuGre friction: J q̈ + F = u (5.1) with F from (5.2)–(5.4).
/// State x = (q, q̇, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotorLuGre {
    params: MotorParams,
    /// (5.2)–(5.4) scaled by 1/J ([`LuGreTerms`]), taken once.
    terms: LuGreTerms,
    /// 1/J.
    inverse_inertia: f64,
    state: [f64; 3],
}

impl DcMotorLuGre {
    /// A motor at its initial state.
    pub fn new(params: MotorParams) -> Result<Self, PlantError> {
        params.validate()?;
        let inverse_inertia = 1.0 / params.inertia;
        Ok(Self {
            params,
            terms: params.friction.terms(inverse_inertia),
            inverse_inertia,
            state: params.initial,
        })
    }

    /// The full state (q, q̇, z).
    pub fn state(&self) -> [f64; 3] {
        self.state
    }

    /// The parameters.
    pub fn params(&self) -> &MotorParams {
        &self.params
    }

    /// ẋ = (q̇, (u − F)/J, ż) of (5.1)–(5.4), as u/J − F/J with F/J from
    /// [`LuGreTerms`] (scaled by 1/J) and `u_over_j` = u·(1/J) taken once per period: q̈ =
    /// (u/J − c(σ1 + σ2) v) − (cσ0 − cσ1 w) z, whose v → q̈ chain is four dependent
    /// operations after |v| (it was eight; issue 25 item 6). Not (u − F)/J bit for bit:
    /// docs/results/criterion-2026-12-18-issue25.md gives the effect on a run.
    #[inline]
    fn derivative_of(terms: &LuGreTerms, x: &[f64; 3], u_over_j: f64) -> [f64; 3] {
        let (v, z) = (x[1], x[2]);
        let r = terms.evaluate(z, v);
        [v, (u_over_j - r.viscous) - r.elastic, r.rate]
    }
}

/// RK4 substeps for one period: `substeps` (at least 1), raised to ⌈`demand`⌉ (finite), and
/// the whole capped at `max_substeps` (at least 1); true when the cap bound it.
/// One guarded period of fixed-step RK4, shared by every model: `demand` substeps are asked
/// for (stiffness × dt), at least `substeps`, at most `max_substeps` (then `budget_hit`). A
/// non-finite input or demand is a `fault` without integrating; a non-finite result is a
/// `fault` and `state` is restored, so a model never leaves a non-finite state behind.
pub(crate) fn guarded_rk4<const S: usize>(
    state: &mut [f64; S],
    finite_input: bool,
    demand: f64,
    dt: f64,
    substeps: u32,
    max_substeps: u32,
    derivative: impl Fn(&[f64; S]) -> [f64; S],
) -> StepReport {
    // NaN/∞ (a NaN or huge state, a bad dt) never becomes a loop count.
    if !(finite_input && demand.is_finite()) {
        return StepReport {
            substeps: 0,
            budget_hit: false,
            fault: true,
        };
    }
    let (count, budget_hit) = substep_count(demand, substeps, max_substeps);
    let h = dt / count as f64;
    let before = *state;
    for _ in 0..count {
        *state = rk4_step(state, h, &derivative);
    }
    let fault = !state.iter().all(|v| v.is_finite());
    if fault {
        *state = before;
    }
    StepReport {
        substeps: count,
        budget_hit,
        fault,
    }
}

pub(crate) fn substep_count(demand: f64, substeps: u32, max_substeps: u32) -> (u32, bool) {
    let cap = max_substeps.max(1);
    let needed = libm::ceil(demand);
    if needed > cap as f64 {
        return (cap, true);
    }
    // 0 ≤ needed ≤ cap here (a negative demand saturates to 0), so the cast is exact.
    let count = substeps.max(needed as u32).max(1);
    if count > cap {
        (cap, true)
    } else {
        (count, false)
    }
}

impl Plant<1> for DcMotorLuGre {
    fn position(&self) -> SVector<f64, 1> {
        SVector::from([self.state[0]])
    }
    fn velocity(&self) -> SVector<f64, 1> {
        SVector::from([self.state[1]])
    }
    fn friction(&self) -> SVector<f64, 1> {
        SVector::from([self.params.friction.friction(self.state[2], self.state[1])])
    }
    /// At high speed the bristle ODE gets stiff (rate σ0|v|/g(v)); the substep count is raised
    /// for this period so that h·σ0|v|/Fc ≤ 1, well inside RK4's stability region (2.78), but
    /// never above `max_substeps` (then `budget_hit`). At the paper's speeds (≤ 1.3 rad/s) the
    /// configured count is used unchanged. A non-finite u or stiffness estimate, or a
    /// non-finite state after integrating, is a `fault`: the state from before the step is
    /// kept.
    fn step(
        &mut self,
        u: &SVector<f64, 1>,
        dt: f64,
        substeps: u32,
        max_substeps: u32,
    ) -> StepReport {
        let f = &self.params.friction;
        // Substeps for h·σ0|v|/Fc ≤ 1.
        let demand = dt * (f.sigma0 * libm::fabs(self.state[1]) / f.coulomb);
        let u0 = u[0];
        let finite_u = u0.is_finite();
        let terms = self.terms;
        let u_over_j = u0 * self.inverse_inertia;
        let derivative = |x: &[f64; 3]| Self::derivative_of(&terms, x, u_over_j);
        guarded_rk4(
            &mut self.state,
            finite_u,
            demand,
            dt,
            substeps,
            max_substeps,
            derivative,
        )
    }
    fn inertia_lower_bound(&self) -> f64 {
        self.params.inertia
    }
}

impl crate::PlantModel<1> for DcMotorLuGre {
    const NAME: &'static str = "dc_motor_lugre";
    const TABLE: &'static str = "motor";
    const DESCRIPTION: &'static str =
        "DC motor with gearbox and LuGre friction, eqs. (5.1)-(5.4): the paper's Sec. V example";
    const STATE: &'static [&'static str] = &["q", "qdot", "z"];
    type Params = MotorParams;
    type Nominal = fuzzyloop_control::KnownInertia<1>;

    fn validate(params: &MotorParams) -> Result<(), fuzzyloop_params::ParamError> {
        let p = MotorParams {
            initial: [0.0; 3],
            ..*params
        };
        p.validate().map_err(motor_param_error)
    }

    fn from_params(
        params: &MotorParams,
        initial: &crate::InitialState<1>,
    ) -> Result<Self, fuzzyloop_params::ParamError> {
        Self::new(MotorParams {
            initial: crate::model::initial_state_array(initial),
            ..*params
        })
        .map_err(motor_param_error)
    }

    /// M = diag(`controller.known_inertia`), or the plant's J when absent (Sec. V).
    fn nominal(
        params: &MotorParams,
        spec: &crate::NominalSpec<'_>,
    ) -> Result<Self::Nominal, fuzzyloop_params::ParamError> {
        use fuzzyloop_control::KnownModel;
        if let Some(e) = spec.model_error {
            return Err(fuzzyloop_params::ParamError::new(
                "model_error",
                e,
                "only for plant models other than \"dc_motor_lugre\"; the motor's known model is controller.known_inertia",
            ));
        }
        let inertia = match spec.known_inertia {
            Some(v) => fuzzyloop_params::per_joint::<1>("known_inertia", v)?,
            None => [params.inertia],
        };
        let model = fuzzyloop_control::KnownInertia::new(SVector::from(inertia));
        model.validate().map_err(|_| match spec.known_inertia {
            Some(_) => fuzzyloop_params::ParamError::new(
                "known_inertia[0]",
                inertia[0],
                fuzzyloop_params::RULE_POSITIVE,
            ),
            None => fuzzyloop_params::ParamError::absolute(
                "plant.motor.inertia",
                inertia[0],
                fuzzyloop_params::RULE_POSITIVE,
            ),
        })?;
        Ok(model)
    }

    fn inertia_lower_bound_of(params: &MotorParams) -> f64 {
        params.inertia
    }
}

/// A motor parameter under its `[plant]` key: `motor.inertia`, `motor.friction.<name>`.
fn motor_param_error(e: PlantError) -> fuzzyloop_params::ParamError {
    crate::model::plant_param_error(e, |name, _| match name {
        "inertia" => "motor.inertia".into(),
        name => alloc::format!("motor.friction.{name}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_sliding_friction_is_stribeck_plus_viscous() {
        let lg = MotorParams::default().friction;
        for &v in &[-2.0, -0.3, -0.01, 0.005, 0.02, 0.5, 3.0] {
            // Integrate the bristle ODE at fixed v to steady state.
            // 40 time constants of ż = v − σ0|v|z/g(v).
            let horizon = 40.0 * lg.stribeck(v) / (lg.sigma0 * libm::fabs(v));
            let mut z = [0.0];
            for _ in 0..20_000 {
                z = rk4_step(&z, horizon / 20_000.0, |s| [lg.bristle_rate(s[0], v)]);
            }
            let f = lg.friction(z[0], v);
            assert!(
                (f - lg.steady_state(v)).abs() < 1e-9,
                "v={v}: {f} vs {}",
                lg.steady_state(v)
            );
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        let p = MotorParams {
            inertia: 0.0,
            ..Default::default()
        };
        assert_eq!(
            p.validate(),
            Err(PlantError::NotPositive {
                name: "inertia",
                value: 0.0
            })
        );
        let mut p = MotorParams::default();
        p.friction.stiction = 0.1;
        assert!(matches!(
            p.validate(),
            Err(PlantError::StictionBelowCoulomb { .. })
        ));
        let mut p = MotorParams::default();
        p.friction.sigma1 = f64::NAN;
        assert!(matches!(
            p.validate(),
            Err(PlantError::Negative { name: "sigma1", .. })
        ));
    }

    #[test]
    fn stable_at_defaults_under_large_input() {
        let mut m = DcMotorLuGre::new(MotorParams::default()).unwrap();
        for k in 0..5000 {
            let u = if (k / 500) % 2 == 0 { 1.0 } else { -1.0 };
            let r = m.step(&SVector::from([u]), 1e-3, 10, 1000);
            assert!(!r.fault && !r.budget_hit);
            assert!(m.state().iter().all(|v| v.is_finite()));
        }
        // z stays within the bristle bound g_max/σ0 (small overshoot allowed: 1 %).
        let zmax = 0.34 / 260.0;
        assert!(m.state()[2].abs() <= zmax * 1.01);
    }

    #[test]
    fn huge_velocity_is_integrated_within_the_budget() {
        // v = 1e4 rad/s (bounds::VELOCITY): h·σ0|v|/Fc ≤ 1 would need ~9.3e3 substeps in one
        // 1 ms period.
        let mut m = DcMotorLuGre::new(MotorParams {
            initial: [0.0, 1e4, 0.0],
            ..Default::default()
        })
        .unwrap();
        let r = m.step(&SVector::from([0.0]), 1e-3, 10, 1000);
        assert!(r.substeps <= 1000, "{r:?}");
        assert!(r.budget_hit, "{r:?}");
        assert!(m.state().iter().all(|v| v.is_finite()), "{:?}", m.state());
        // Far beyond f64 range for the stiffness estimate: refused without a loop count.
        // (A state beyond the initial-state bounds, as reached at run time.)
        let mut m = DcMotorLuGre::new(MotorParams::default()).unwrap();
        m.state = [0.0, f64::MAX, 0.0];
        let before = m.state();
        let r = m.step(&SVector::from([0.0]), 1e-3, 10, 1000);
        assert_eq!(
            r,
            StepReport {
                substeps: 0,
                budget_hit: false,
                fault: true
            }
        );
        assert_eq!(m.state(), before);
    }

    #[test]
    fn non_finite_input_is_a_fault_and_keeps_the_state() {
        let mut m = DcMotorLuGre::new(MotorParams::default()).unwrap();
        for _ in 0..100 {
            m.step(&SVector::from([0.5]), 1e-3, 10, 1000);
        }
        let before = m.state();
        for u in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let r = m.step(&SVector::from([u]), 1e-3, 10, 1000);
            assert_eq!(
                r,
                StepReport {
                    substeps: 0,
                    budget_hit: false,
                    fault: true
                },
                "u = {u}"
            );
            assert_eq!(m.state(), before, "u = {u}");
            assert!(m.state().iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn a_non_finite_result_is_refused_and_the_state_restored() {
        // A budget of 1 substep at v = 1e3 rad/s: h·σ0|v|/Fc ≈ 930, far outside RK4's
        // stability region; repeated, the state would blow up to ∞/NaN.
        let mut m = DcMotorLuGre::new(MotorParams {
            initial: [0.0, 1e3, 0.0],
            ..Default::default()
        })
        .unwrap();
        let mut faults = 0;
        for _ in 0..200 {
            let before = m.state();
            let r = m.step(&SVector::from([0.0]), 1e-3, 1, 1);
            assert!(r.substeps == 1 && r.budget_hit, "{r:?}");
            if r.fault {
                faults += 1;
                assert_eq!(m.state(), before);
            }
            assert!(m.state().iter().all(|v| v.is_finite()), "{:?}", m.state());
        }
        assert!(
            faults > 0,
            "the unstable step never produced a non-finite state"
        );
    }

    #[test]
    fn default_substeps_are_used_at_paper_speeds() {
        // At the paper's speeds the configured count is used as it is, budget untouched, and
        // the motion equals integrating with a plain loop of 10 RK4 steps (bit for bit).
        let mut m = DcMotorLuGre::new(MotorParams::default()).unwrap();
        let mut x = m.state();
        let mut vmax: f64 = 0.0;
        for k in 0..3000 {
            let u = 0.4 * libm::sin(k as f64 * 2e-3);
            let r = m.step(&SVector::from([u]), 1e-3, 10, 1000);
            assert_eq!(
                r,
                StepReport {
                    substeps: 10,
                    budget_hit: false,
                    fault: false
                }
            );
            for _ in 0..10 {
                x = rk4_step(&x, 1e-3 / 10.0, |s| {
                    DcMotorLuGre::derivative_of(&m.terms, s, u * m.inverse_inertia)
                });
            }
            assert_eq!(m.state(), x, "k = {k}");
            vmax = vmax.max(x[1].abs());
        }
        assert!(vmax > 0.1, "the motor should have slid: max |v| = {vmax}");
    }

    #[test]
    fn stribeck_shortcut_is_bit_identical_to_the_formula() {
        // The formula of (5.3) as written, without the shortcut.
        fn formula(f: &LuGre, v: f64) -> f64 {
            let r = v * (1.0 / f.stribeck_velocity);
            f.coulomb + (f.stiction - f.coulomb) * fuzzyloop_math::exp(-r * r)
        }
        // The exp is exactly 0 where the shortcut starts, and not yet just before -745.13.
        assert_eq!(
            fuzzyloop_math::exp(-STRIBECK_ZERO_RATIO * STRIBECK_ZERO_RATIO),
            0.0
        );
        assert!(fuzzyloop_math::exp(-745.0) > 0.0);
        let mut rng = crate::hil::SplitMix64::new(7);
        let mut unit = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let mut shortcut = 0;
        for case in 0..200 {
            let f = if case == 0 {
                LuGre::default()
            } else {
                // Stribeck velocities over their whole bound, log-uniform.
                let (lo, hi) = bounds::STRIBECK_VELOCITY;
                let vs = lo * libm::pow(hi / lo, unit());
                LuGre {
                    stribeck_velocity: vs,
                    coulomb: 0.01 + unit(),
                    stiction: 1.1 + unit(),
                    ..LuGre::default()
                }
            };
            let edge = STRIBECK_ZERO_RATIO * f.stribeck_velocity;
            let mut check = |v: f64| {
                shortcut += usize::from(libm::fabs(v) > edge);
                for v in [v, -v] {
                    assert_eq!(
                        f.stribeck(v).to_bits(),
                        formula(&f, v).to_bits(),
                        "v = {v:e}, {f:?}"
                    );
                }
            };
            // Around the edge, ulp by ulp, then log-uniform over 12 decades of |v|/vs.
            let mut v = edge;
            for _ in 0..64 {
                v = f64::from_bits(v.to_bits() - 1);
            }
            for _ in 0..128 {
                check(v);
                v = f64::from_bits(v.to_bits() + 1);
            }
            for _ in 0..500 {
                check(f.stribeck_velocity * libm::pow(10.0, 12.0 * unit() - 6.0));
            }
            for v in [0.0, f64::INFINITY, f64::MAX, f64::MIN_POSITIVE] {
                check(v);
            }
        }
        assert!(shortcut > 10_000, "the shortcut was taken {shortcut} times");
        assert!(LuGre::default().stribeck(f64::NAN).is_nan());
    }

    #[test]
    fn bristle_rate_is_the_formula_within_two_ulp() {
        let f = LuGre::default();
        let mut rng = crate::hil::SplitMix64::new(11);
        let mut unit = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        for _ in 0..100_000 {
            let v = (2.0 * unit() - 1.0) * 5.0;
            let z = (2.0 * unit() - 1.0) * 0.34 / 260.0;
            let exact = v - f.sigma0 * libm::fabs(v) * z / f.stribeck(v);
            let got = f.bristle_rate(z, v);
            // Relative to the terms' magnitude (ż is a difference and may cancel).
            let scale = libm::fabs(v) + libm::fabs(f.sigma0 * v * z / f.coulomb);
            assert!(
                libm::fabs(got - exact) <= 4.0 * f64::EPSILON * scale,
                "v {v} z {z}: {got} vs {exact}"
            );
        }
    }

    #[test]
    fn friction_levels_too_small_for_the_terms_are_refused_and_the_extremes_stay_finite() {
        // Fc = 1e-300 was valid (> 0) and made c·σ1·σ0/Fc infinite: every period a fault.
        let tiny = LuGre {
            coulomb: 1e-300,
            stiction: 1e-300,
            ..LuGre::default()
        };
        assert!(matches!(
            tiny.validate(),
            Err(PlantError::OutOfRange {
                name: "coulomb",
                ..
            })
        ));
        // The worst case the bounds allow: the largest σ0 and σ1, the smallest Fc and J.
        let worst = LuGre {
            sigma0: bounds::SIGMA0.1,
            sigma1: bounds::DAMPING,
            sigma2: bounds::DAMPING,
            coulomb: bounds::FRICTION_LEVEL.0,
            stiction: bounds::FRICTION_LEVEL.0,
            stribeck_velocity: bounds::STRIBECK_VELOCITY.0,
        };
        assert_eq!(worst.validate(), Ok(()));
        let t = worst.terms(1.0 / bounds::INERTIA.0);
        for v in [0.0, 1e-12, 1e-6, 1.0, bounds::VELOCITY] {
            for z in [0.0, 1e-12, bounds::BRISTLE] {
                let r = t.evaluate(z, v);
                assert!(
                    r.rate.is_finite() && r.force().is_finite(),
                    "v {v:e} z {z:e}: {r:?}"
                );
            }
        }
    }

    #[test]
    fn rearranged_terms_are_eq_5_4_within_a_few_ulps() {
        let mut rng = crate::hil::SplitMix64::new(13);
        let mut unit = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        for (f, scale) in [
            (LuGre::default(), 1.0),
            (LuGre::default(), 1.0 / 0.0023),
            (
                LuGre {
                    sigma1: 40.0,
                    sigma2: 0.0,
                    ..LuGre::default()
                },
                3.0,
            ),
        ] {
            let terms = f.terms(scale);
            for case in 0..200_000 {
                // Speeds over both regimes (the stuck one log-uniform down to 1e-9 rad/s).
                let v = if case % 2 == 0 {
                    (2.0 * unit() - 1.0) * 5.0
                } else {
                    (2.0 * unit() - 1.0) * libm::pow(10.0, -9.0 + 8.0 * unit())
                };
                let z = (2.0 * unit() - 1.0) * f.stiction / f.sigma0;
                let r = terms.evaluate(z, v);
                // ż as before these terms (issue 25 item 6, products where g = Fc), bit for bit.
                let a = libm::fabs(v);
                let former = if a > STRIBECK_ZERO_RATIO * f.stribeck_velocity {
                    v - f.sigma0 / f.coulomb * a * z
                } else {
                    v - f.sigma0 * a * z / f.stribeck(v)
                };
                assert_eq!(r.rate.to_bits(), former.to_bits(), "v {v:e} z {z:e}");
                let w = f.sigma0 * libm::fabs(v) / f.stribeck(v);
                // The magnitude of the terms summed (F is a difference and may cancel).
                let size = f.sigma0 * libm::fabs(z)
                    + f.sigma1 * (libm::fabs(v) + w * libm::fabs(z))
                    + f.sigma2 * libm::fabs(v);
                let err = libm::fabs(r.force() - scale * f.friction(z, v));
                assert!(
                    err <= 8.0 * f64::EPSILON * scale * size,
                    "v {v:e} z {z:e}: {} vs {}",
                    r.force(),
                    scale * f.friction(z, v)
                );
            }
        }
    }

    #[test]
    fn drive_limit_rule() {
        assert_eq!(validate_drive_limit(&[DEFAULT_DRIVE_LIMIT]), Ok(()));
        assert_eq!(
            validate_drive_limit(&[5.0, 0.0]),
            Err(PlantError::JointNotPositive {
                name: "drive_limit",
                joint: 1,
                value: 0.0
            })
        );
        assert!(validate_drive_limit(&[f64::NAN]).is_err());
        assert!(validate_drive_limit(&[f64::INFINITY]).is_err());
    }

    #[test]
    fn substep_count_rules() {
        assert_eq!(substep_count(0.0, 10, 1000), (10, false));
        assert_eq!(substep_count(10.2, 10, 1000), (11, false));
        assert_eq!(substep_count(1000.0, 10, 1000), (1000, false));
        assert_eq!(substep_count(1000.5, 10, 1000), (1000, true));
        assert_eq!(substep_count(1e300, 10, 1000), (1000, true));
        assert_eq!(substep_count(-5.0, 0, 1000), (1, false));
        assert_eq!(substep_count(0.0, 10, 5), (5, true));
        assert_eq!(substep_count(0.0, 10, 0), (1, true));
    }
}
