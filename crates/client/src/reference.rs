//! The run's desired trajectory q_d(t_k) (paper.md §5: r filtered by a·b/((s+a)(s+b)), exact
//! zero-order-hold discretisation), computed from the run's config exactly as fuzzyloop's own
//! controller does, so that an external law tracks the same reference and its RMS error is
//! comparable with the paper's.

use fuzzyloop_config::ValidConfig;
use fuzzyloop_trajectory::{Reference as Signal, TrajectoryFilter};

/// q_d, q̇_d, q̈_d at t_k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Desired<const N: usize> {
    /// q_d(t_k) [rad].
    pub position: [f64; N],
    /// q̇_d(t_k) [rad/s].
    pub velocity: [f64; N],
    /// q̈_d(t_k) [rad/s²].
    pub acceleration: [f64; N],
}

/// The config's trajectory cannot be built for n = N.
#[derive(Debug, thiserror::Error)]
#[error("the config's trajectory: {0}")]
pub struct ReferenceError(String);

/// Periods the reference advances in one call at most; a plant further ahead (a controller
/// joining late) restarts the filter from the reference's value there.
const MAX_CATCH_UP: u64 = 100_000;

/// The reference of a run, advanced period by period.
#[derive(Debug, Clone)]
pub struct Reference<const N: usize> {
    signals: [Signal; N],
    filters: [TrajectoryFilter; N],
    fresh: [TrajectoryFilter; N],
    period: f64,
    next_k: u64,
}

impl<const N: usize> Reference<N> {
    /// The trajectory of `cfg` (`[trajectory]`, `timing.period`, `plant.initial_position`).
    pub fn from_config(cfg: &ValidConfig) -> Result<Self, ReferenceError> {
        let e = |e: &dyn core::fmt::Display| ReferenceError(e.to_string());
        let poles = cfg.trajectory.poles().map_err(|x| e(&x))?;
        let signals = cfg.trajectory.references::<N>().map_err(|x| e(&x))?;
        // The trajectory's filter and t = k·Ts take Ts in f64 seconds, derived once here.
        let ts = cfg.timing.period.as_secs_f64();
        let f = TrajectoryFilter::new(poles.a, poles.b, ts).map_err(|x| e(&x))?;
        let mut filters = [f; N];
        for (j, f) in filters.iter_mut().enumerate() {
            let q0 = cfg.plant.initial_position.get(j).copied().unwrap_or(0.0);
            *f = f.with_initial_state(q0, 0.0);
        }
        Ok(Self {
            signals,
            fresh: filters,
            filters,
            period: ts,
            next_k: 0,
        })
    }

    /// q_d, q̇_d, q̈_d at period k (k ≥ the previous call's; a smaller k restarts from 0).
    pub fn at(&mut self, k: u64) -> Desired<N> {
        if k < self.next_k {
            self.filters = self.fresh;
            self.next_k = 0;
        }
        if k - self.next_k > MAX_CATCH_UP {
            let t = k as f64 * self.period;
            for (f, r) in self.filters.iter_mut().zip(&self.signals) {
                *f = f.with_initial_state(r.at(t), 0.0);
            }
            self.next_k = k;
        }
        while self.next_k < k {
            let t = self.next_k as f64 * self.period;
            for (f, r) in self.filters.iter_mut().zip(&self.signals) {
                f.sample(r.at(t));
                f.advance();
            }
            self.next_k += 1;
        }
        let t = k as f64 * self.period;
        let mut d = Desired {
            position: [0.0; N],
            velocity: [0.0; N],
            acceleration: [0.0; N],
        };
        for j in 0..N {
            let s = self.filters[j].sample(self.signals[j].at(t));
            d.position[j] = s.position;
            d.velocity[j] = s.velocity;
            d.acceleration[j] = s.acceleration;
            self.filters[j].advance();
        }
        self.next_k = k + 1;
        d
    }
}
