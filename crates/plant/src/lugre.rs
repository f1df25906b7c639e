use crate::{rk4_step, Plant};
use nalgebra::SVector;

/// Why plant parameters were rejected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlantError {
    /// A parameter that must be finite and > 0 was not.
    NotPositive { name: &'static str, value: f64 },
    /// A parameter that must be finite and ≥ 0 was not.
    Negative { name: &'static str, value: f64 },
    /// Fs < Fc: the Stribeck curve g(v) (5.3) would rise with speed.
    StictionBelowCoulomb { fs: f64, fc: f64 },
}

impl core::fmt::Display for PlantError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NotPositive { name, value } => {
                write!(f, "{name} = {value} must be finite and > 0")
            }
            Self::Negative { name, value } => write!(f, "{name} = {value} must be finite and >= 0"),
            Self::StictionBelowCoulomb { fs, fc } => {
                write!(f, "stiction Fs = {fs} must be >= Coulomb level Fc = {fc}")
            }
        }
    }
}

impl core::error::Error for PlantError {}

/// LuGre friction model, eqs. (5.2)–(5.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LuGre {
    /// σ0, bristle stiffness [Nm/rad].
    pub sigma0: f64,
    /// σ1, bristle damping [Nm·s/rad].
    pub sigma1: f64,
    /// σ2, viscous friction [Nm·s/rad].
    pub sigma2: f64,
    /// Fc, Coulomb level [Nm].
    pub coulomb: f64,
    /// Fs, stiction level [Nm].
    pub stiction: f64,
    /// vs, Stribeck velocity [rad/s].
    pub stribeck_velocity: f64,
}

impl LuGre {
    /// g(v) = Fc + (Fs − Fc) e^{−(v/vs)²}, eq. (5.3).
    #[inline]
    pub fn stribeck(&self, v: f64) -> f64 {
        let r = v / self.stribeck_velocity;
        self.coulomb + (self.stiction - self.coulomb) * libm::exp(-r * r)
    }

    /// ż = v − σ0 |v| z / g(v), eq. (5.2).
    #[inline]
    pub fn bristle_rate(&self, z: f64, v: f64) -> f64 {
        v - self.sigma0 * libm::fabs(v) * z / self.stribeck(v)
    }

    /// F = σ0 z + σ1 ż + σ2 v, eq. (5.4).
    #[inline]
    pub fn friction(&self, z: f64, v: f64) -> f64 {
        self.sigma0 * z + self.sigma1 * self.bristle_rate(z, v) + self.sigma2 * v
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

/// Parameters of the Sec. V DC servo (paper.md §5 table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorParams {
    /// J, inertia [kg·m²].
    pub inertia: f64,
    /// The LuGre friction.
    pub friction: LuGre,
    /// q(0), q̇(0), z(0).
    pub initial: [f64; 3],
}

impl Default for MotorParams {
    fn default() -> Self {
        Self {
            inertia: 0.0023,
            friction: LuGre {
                sigma0: 260.0,
                sigma1: 0.6,
                sigma2: 0.012,
                coulomb: 0.28,
                stiction: 0.34,
                stribeck_velocity: 0.01,
            },
            initial: [0.0; 3],
        }
    }
}

impl MotorParams {
    /// Check every parameter (finite, signs, Fs ≥ Fc).
    pub fn validate(&self) -> Result<(), PlantError> {
        let f = &self.friction;
        for (name, value) in [
            ("inertia", self.inertia),
            ("sigma0", f.sigma0),
            ("coulomb", f.coulomb),
            ("stribeck_velocity", f.stribeck_velocity),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::NotPositive { name, value });
            }
        }
        for (name, value) in [
            ("sigma1", f.sigma1),
            ("sigma2", f.sigma2),
            ("stiction", f.stiction),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PlantError::Negative { name, value });
            }
        }
        if f.stiction < f.coulomb {
            return Err(PlantError::StictionBelowCoulomb {
                fs: f.stiction,
                fc: f.coulomb,
            });
        }
        for (name, value) in [
            ("q0", self.initial[0]),
            ("qdot0", self.initial[1]),
            ("z0", self.initial[2]),
        ] {
            if !value.is_finite() {
                return Err(PlantError::NotPositive { name, value });
            }
        }
        Ok(())
    }
}

/// DC motor with gearbox and LuGre friction: J q̈ + F = u (5.1) with F from (5.2)–(5.4).
/// State x = (q, q̇, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotorLuGre {
    params: MotorParams,
    state: [f64; 3],
}

impl DcMotorLuGre {
    /// A motor at its initial state.
    pub fn new(params: MotorParams) -> Result<Self, PlantError> {
        params.validate()?;
        Ok(Self {
            params,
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

    /// ẋ = (q̇, (u − F)/J, ż).
    #[inline]
    fn derivative(&self, x: &[f64; 3], u: f64) -> [f64; 3] {
        let f = &self.params.friction;
        let (v, z) = (x[1], x[2]);
        let zdot = f.bristle_rate(z, v);
        let friction = f.sigma0 * z + f.sigma1 * zdot + f.sigma2 * v;
        [v, (u - friction) / self.params.inertia, zdot]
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
    /// for this period so that h·σ0|v|/Fc ≤ 1, well inside RK4's stability region (2.78).
    /// At the paper's speeds (≤ 1.3 rad/s) the configured count is used unchanged.
    fn step(&mut self, u: &SVector<f64, 1>, dt: f64, substeps: u32) {
        let f = &self.params.friction;
        let stiffness = f.sigma0 * libm::fabs(self.state[1]) / f.coulomb;
        let needed = libm::ceil(dt * stiffness).min(1e6) as u32;
        let substeps = substeps.max(needed).max(1);
        let h = dt / substeps as f64;
        let u = u[0];
        for _ in 0..substeps {
            self.state = rk4_step(&self.state, h, |x| self.derivative(x, u));
        }
    }
    fn inertia_lower_bound(&self) -> f64 {
        self.params.inertia
    }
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
            m.step(&SVector::from([u]), 1e-3, 10);
            assert!(m.state().iter().all(|v| v.is_finite()));
        }
        // z stays within the bristle bound g_max/σ0 (small overshoot allowed: 1 %).
        let zmax = 0.34 / 260.0;
        assert!(m.state()[2].abs() <= zmax * 1.01);
    }
}
