//! q̇ from measured positions, for a plant without a velocity sensor (not in the paper: the
//! law (4.1) needs q̇ in s = q̃̇ + Λq̃; docs/architecture.md "HIL realism"). Two estimators:
//!
//! - **finite difference** v_k = (q_k − q_{k−m}) / (m·Ts), m the periods since the last
//!   measurement: no lag beyond half a period, but it amplifies noise and encoder steps by
//!   1/Ts (one 4096-count step at 1 ms is 1.5 rad/s);
//! - **alpha-beta** (a steady-state Kalman filter of a constant-velocity model): predict
//!   x⁻ = x + m·Ts·v, correct with the residual r = q − x⁻: x = x⁻ + α r, v = v + β r/(m·Ts).
//!   Stable for 0 < α < 2, 0 < β < 4 − 2α (Kalata 1984). The defaults α = 0.84, β = 0.36 are
//!   the critically damped pair of discount factor θ = 0.4 (α = 1 − θ², β = (1 − θ)²): a
//!   double pole at 0.4, about a 1.1 ms time constant at Ts = 1 ms, and a velocity noise of
//!   ~0.4·σ_q/Ts instead of the difference's √2·σ_q/Ts. Slower filters (θ = 0.8: 0.05·σ_q/Ts)
//!   smooth more but their lag acts like a transport delay on s, which the robust law
//!   tolerates badly (docs/results/hil-realism.md, "Alpha-beta gains").
//!
//! Both start at rest at the first measurement (v = 0), as the loop does.

/// α of the alpha-beta estimator by default (θ = 0.4, critically damped; *chosen* by the
/// sweep of docs/results/hil-realism.md).
pub const DEFAULT_ALPHA: f64 = 0.84;
/// β of the alpha-beta estimator by default (θ = 0.4, critically damped; *chosen*).
pub const DEFAULT_BETA: f64 = 0.36;

/// A rejected estimator parameter: the field, its value, the rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorError {
    /// `alpha`, `beta` or `period`.
    pub name: &'static str,
    /// Its value.
    pub value: f64,
    /// The rule it breaks.
    pub rule: &'static str,
}

impl core::fmt::Display for EstimatorError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} = {}: {}", self.name, self.value, self.rule)
    }
}

impl core::error::Error for EstimatorError {}

/// Which estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VelocityEstimation {
    /// (q_k − q_{k−m}) / (m·Ts).
    FiniteDifference,
    /// The alpha-beta filter with these gains.
    AlphaBeta {
        /// Position gain α ∈ (0, 2).
        alpha: f64,
        /// Velocity gain β ∈ (0, 4 − 2α).
        beta: f64,
    },
}

impl VelocityEstimation {
    /// The gains inside the filter's stability region.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        if let Self::AlphaBeta { alpha, beta } = *self {
            if !(alpha.is_finite() && alpha > 0.0 && alpha < 2.0) {
                return Err(EstimatorError {
                    name: "alpha",
                    value: alpha,
                    rule: "must be in (0, 2) (alpha-beta stability)",
                });
            }
            if !(beta.is_finite() && beta > 0.0 && beta < 4.0 - 2.0 * alpha) {
                return Err(EstimatorError {
                    name: "beta",
                    value: beta,
                    rule: "must be in (0, 4 - 2*alpha) (alpha-beta stability)",
                });
            }
        }
        Ok(())
    }
}

/// The estimator's state for n joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityEstimator<const N: usize> {
    kind: VelocityEstimation,
    period: f64,
    /// Period index of the last measurement.
    last_k: Option<u64>,
    /// The last measurement (finite difference) or the filtered position (alpha-beta).
    x: [f64; N],
    v: [f64; N],
}

impl<const N: usize> VelocityEstimator<N> {
    /// An estimator for measurements every `period` seconds.
    pub fn new(kind: VelocityEstimation, period: f64) -> Result<Self, EstimatorError> {
        kind.validate()?;
        if !(period.is_finite() && period > 0.0) {
            return Err(EstimatorError {
                name: "period",
                value: period,
                rule: "must be finite and > 0",
            });
        }
        Ok(Self {
            kind,
            period,
            last_k: None,
            x: [0.0; N],
            v: [0.0; N],
        })
    }

    /// The estimate of q̇_k from the measurement q_k of period k (k increasing; a gap of m
    /// periods is a step of m·Ts). Finite for finite input.
    pub fn update(&mut self, k: u64, q: &[f64; N]) -> [f64; N] {
        let Some(last) = self.last_k.replace(k) else {
            self.x = *q;
            self.v = [0.0; N];
            return self.v;
        };
        let dt = k.saturating_sub(last).max(1) as f64 * self.period;
        match self.kind {
            VelocityEstimation::FiniteDifference => {
                for ((v, x), q) in self.v.iter_mut().zip(&mut self.x).zip(q) {
                    *v = (q - *x) / dt;
                    *x = *q;
                }
            }
            VelocityEstimation::AlphaBeta { alpha, beta } => {
                for ((v, x), q) in self.v.iter_mut().zip(&mut self.x).zip(q) {
                    let predicted = *x + dt * *v;
                    let r = q - predicted;
                    *x = predicted + alpha * r;
                    *v += beta * r / dt;
                }
            }
        }
        self.v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 1e-3;

    #[test]
    fn finite_difference_is_exact_on_a_ramp_and_handles_gaps() {
        let mut e = VelocityEstimator::<1>::new(VelocityEstimation::FiniteDifference, TS).unwrap();
        assert_eq!(e.update(0, &[0.0]), [0.0]);
        for k in 1..50u64 {
            let v = e.update(k, &[0.3 * k as f64 * TS])[0];
            assert!((v - 0.3).abs() < 1e-9, "{v}");
        }
        // States 50..52 lost: the step is 3 periods.
        let v = e.update(52, &[0.3 * 52.0 * TS])[0];
        assert!((v - 0.3).abs() < 1e-9, "{v}");
    }

    #[test]
    fn alpha_beta_converges_on_a_ramp_and_filters_steps() {
        let ab = VelocityEstimation::AlphaBeta {
            alpha: DEFAULT_ALPHA,
            beta: DEFAULT_BETA,
        };
        let mut e = VelocityEstimator::<1>::new(ab, TS).unwrap();
        let mut fd = VelocityEstimator::<1>::new(VelocityEstimation::FiniteDifference, TS).unwrap();
        let step = core::f64::consts::TAU / 4096.0;
        let (mut sq_ab, mut sq_fd, mut mean_ab) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..2200u64 {
            let q = 0.5 * k as f64 * TS;
            let quantised = libm::round(q / step) * step;
            let v_ab = e.update(k, &[quantised])[0];
            let v_fd = fd.update(k, &[quantised])[0];
            if k >= 200 {
                sq_ab += (v_ab - 0.5) * (v_ab - 0.5);
                sq_fd += (v_fd - 0.5) * (v_fd - 0.5);
                mean_ab += v_ab;
            }
        }
        let (rms_ab, rms_fd) = (libm::sqrt(sq_ab / 2000.0), libm::sqrt(sq_fd / 2000.0));
        // On 4096-count steps the difference jumps between 0 and one step per period
        // (1.5 rad/s); the filter's error is several times smaller and it is unbiased.
        assert!(rms_fd > 0.5, "finite difference {rms_fd}");
        assert!(rms_ab < rms_fd / 2.5, "alpha-beta {rms_ab} vs {rms_fd}");
        assert!(
            (mean_ab / 2000.0 - 0.5).abs() < 0.01,
            "{}",
            mean_ab / 2000.0
        );
        // Without quantisation the filter has no steady-state error on a ramp.
        let mut e = VelocityEstimator::<1>::new(ab, TS).unwrap();
        let mut v = 0.0;
        for k in 0..3000u64 {
            v = e.update(k, &[0.5 * k as f64 * TS])[0];
        }
        assert!((v - 0.5).abs() < 1e-9, "{v}");
    }

    #[test]
    fn gains_outside_the_stability_region_are_refused() {
        for (alpha, beta, name) in [
            (0.0, 0.1, "alpha"),
            (2.0, 0.1, "alpha"),
            (f64::NAN, 0.1, "alpha"),
            (0.5, 0.0, "beta"),
            (0.5, 3.0, "beta"),
        ] {
            let e = VelocityEstimation::AlphaBeta { alpha, beta }
                .validate()
                .unwrap_err();
            assert_eq!(e.name, name, "{alpha} {beta}");
        }
        assert!(VelocityEstimator::<1>::new(VelocityEstimation::FiniteDifference, 0.0).is_err());
    }
}
