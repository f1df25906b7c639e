//! Desired trajectory q_d, q̇_d, q̈_d (paper.md §5): a reference r(t) through the overdamped
//! filter q_d = a·b/((s+a)(s+b)) r, discretised *exactly* with a zero-order hold on r.
//!
//! ```
//! use fuzzyloop_trajectory::{Reference, TrajectoryFilter};
//! let mut f = TrajectoryFilter::new(5.0, 20.0, 1e-3).unwrap();
//! let r = Reference::Constant { value: 1.0 };
//! for k in 0..5000 {
//!     let _sample = f.sample(r.at(k as f64 * 1e-3));
//!     f.advance();
//! }
//! assert!((f.position() - 1.0).abs() < 1e-6); // unit DC gain
//! ```
#![no_std]

/// Why trajectory parameters were rejected; each variant names the parameter (`a`, `b`,
/// `period`, or a field of [`Reference`]: `amplitude`, `frequency`, `offset`, `phase`, `time`, `value`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrajectoryError {
    /// A pole a or b was not finite and > 0 (the filter must be stable and overdamped).
    NonPositivePole { name: &'static str, value: f64 },
    /// The sampling period was not finite and > 0.
    NonPositivePeriod { value: f64 },
    /// A reference parameter that must be finite (and within ±[`MAX_REFERENCE_MAGNITUDE`])
    /// was not.
    NotFinite { name: &'static str, value: f64 },
    /// A reference frequency was not finite and ≥ 0.
    NegativeFrequency { value: f64 },
    /// A chirp's start frequency, end frequency or sweep time was not finite and > 0 (or
    /// the end frequency below the start); `name` is `frequency`, `end_frequency` or
    /// `duration`.
    BadChirp { name: &'static str, value: f64 },
}

impl TrajectoryError {
    /// The parameter it concerns.
    pub fn parameter(&self) -> &'static str {
        match *self {
            Self::NonPositivePole { name, .. }
            | Self::NotFinite { name, .. }
            | Self::BadChirp { name, .. } => name,
            Self::NonPositivePeriod { .. } => "period",
            Self::NegativeFrequency { .. } => "frequency",
        }
    }

    /// The offending value.
    pub fn value(&self) -> f64 {
        match *self {
            Self::NonPositivePole { value, .. }
            | Self::NonPositivePeriod { value }
            | Self::NotFinite { value, .. }
            | Self::NegativeFrequency { value }
            | Self::BadChirp { value, .. } => value,
        }
    }
}

impl core::fmt::Display for TrajectoryError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonPositivePole { name, value } => {
                write!(f, "filter pole {name} = {value} must be finite and > 0")
            }
            Self::NonPositivePeriod { value } => {
                write!(f, "sampling period {value} must be finite and > 0")
            }
            Self::NotFinite { name, value } => {
                write!(
                    f,
                    "reference {name} = {value} must be finite and within ±{MAX_REFERENCE_MAGNITUDE}"
                )
            }
            Self::NegativeFrequency { value } => {
                write!(f, "reference frequency {value} must be finite and >= 0")
            }
            Self::BadChirp { name, value } => match *name {
                "end_frequency" => write!(
                    f,
                    "chirp end frequency {value} must be finite and >= the start frequency"
                ),
                "duration" => write!(
                    f,
                    "chirp sweep time {value} must be finite and > 0 (at most {MAX_REFERENCE_MAGNITUDE} s)"
                ),
                _ => write!(f, "chirp start frequency {value} must be finite and > 0"),
            },
        }
    }
}

impl core::error::Error for TrajectoryError {}

/// The poles −a, −b of the trajectory filter q_d = a·b/((s+a)(s+b)) r [rad/s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterPoles {
    /// a [rad/s].
    pub a: f64,
    /// b [rad/s].
    pub b: f64,
}

impl Default for FilterPoles {
    /// paper.md §5: a = 5, b = 20 rad/s (overdamped, ζ = 1.25).
    fn default() -> Self {
        Self { a: 5.0, b: 20.0 }
    }
}

impl FilterPoles {
    /// Both poles finite and > 0 (stable, real: the filter is overdamped or critically damped).
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        for (name, value) in [("a", self.a), ("b", self.b)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(TrajectoryError::NonPositivePole { name, value });
            }
        }
        Ok(())
    }
}

/// Default phase of [`Reference::Sine`] and [`Reference::Square`] [rad]: 0, the paper's sine
/// (adding +0.0 to f·t leaves every sample bit-identical).
pub const DEFAULT_PHASE: f64 = 0.0;

/// 1/(2π): a phase φ [rad] in turns is φ·this (a product, not a division per sample).
const INVERSE_TAU: f64 = 0.5 * core::f64::consts::FRAC_1_PI;

/// The periodic references' angle in turns at time t: f·t + φ/2π (the one home of it, for the
/// sine and the square wave).
#[inline]
fn turns(frequency: f64, t: f64, phase: f64) -> f64 {
    frequency * t + phase * INVERSE_TAU
}

/// Default switching time of [`Reference::Step`] [s]: from the start of the run.
pub const DEFAULT_STEP_TIME: f64 = 0.0;

/// The reference signal r(t) fed to the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    /// r = amplitude·sin(2π·frequency·t + phase) + offset (the paper's default: 1.0 rad,
    /// 0.2 Hz, phase 0). `phase` in rad. Evaluated as sin(2π·(frequency·t + phase/2π)) by
    /// [`fuzzyloop_math::sin_turns`].
    Sine {
        amplitude: f64,
        frequency: f64,
        offset: f64,
        phase: f64,
    },
    /// r = ±amplitude + offset, positive in the first half of each period; `phase` [rad]
    /// shifts it as it shifts the sine (a phase of π starts on the negative half).
    Square {
        amplitude: f64,
        frequency: f64,
        offset: f64,
        phase: f64,
    },
    /// r = 0 before `time`, `amplitude` from then on.
    Step { amplitude: f64, time: f64 },
    /// r = value.
    Constant { value: f64 },
    /// A logarithmic sweep (the frequency-response excitation): see [`Chirp`].
    Chirp(Chirp),
}

/// r = amplitude·sin(φ(t)) + offset for 0 ≤ t < duration, then offset: a sine whose
/// frequency rises exponentially from `start_frequency` to `end_frequency` [Hz] over
/// `duration` [s], f(t) = f0·k^(t/T) with k = f1/f0, so that every decade gets the same time
/// (as many periods of each frequency as a Bode plot's log axis shows). φ(t) = phase +
/// 2π·f0·T/ln k·(k^(t/T) − 1), the integral of 2π·f(t) (2π·f0·t when k = 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chirp {
    /// Amplitude [rad].
    pub amplitude: f64,
    /// f0 [Hz], > 0.
    pub start_frequency: f64,
    /// f1 [Hz], ≥ f0.
    pub end_frequency: f64,
    /// Sweep time T [s], > 0.
    pub duration: f64,
    /// Offset [rad].
    pub offset: f64,
    /// Phase at t = 0 [rad].
    pub phase: f64,
}

impl Chirp {
    /// Check the parameters (see [`TrajectoryError::BadChirp`]).
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        finite("amplitude", self.amplitude)?;
        finite("offset", self.offset)?;
        finite("phase", self.phase)?;
        let f0 = self.start_frequency;
        if !(f0.is_finite() && f0 > 0.0) {
            return Err(TrajectoryError::BadChirp {
                name: "frequency",
                value: f0,
            });
        }
        let f1 = self.end_frequency;
        if !(f1.is_finite() && f1 >= f0) {
            return Err(TrajectoryError::BadChirp {
                name: "end_frequency",
                value: f1,
            });
        }
        let d = self.duration;
        if !(d.is_finite() && d > 0.0 && d <= MAX_REFERENCE_MAGNITUDE) {
            return Err(TrajectoryError::BadChirp {
                name: "duration",
                value: d,
            });
        }
        Ok(())
    }

    /// ln(f1/f0), or 0 for a constant frequency (below 1e-12 the closed forms lose digits).
    fn log_ratio(&self) -> f64 {
        let l = libm::log(self.end_frequency / self.start_frequency);
        if l.abs() < 1e-12 {
            0.0
        } else {
            l
        }
    }

    /// Instantaneous frequency f(t) [Hz] during the sweep (clamped to [0, T]).
    pub fn frequency_at(&self, t: f64) -> f64 {
        let t = t.clamp(0.0, self.duration);
        self.start_frequency * libm::exp(self.log_ratio() * t / self.duration)
    }

    /// φ(t) [rad] during the sweep (clamped to [0, T]).
    pub fn phase_at(&self, t: f64) -> f64 {
        let t = t.clamp(0.0, self.duration);
        let l = self.log_ratio();
        let two_pi_f0 = 2.0 * core::f64::consts::PI * self.start_frequency;
        if l == 0.0 {
            self.phase + two_pi_f0 * t
        } else {
            self.phase + two_pi_f0 * self.duration / l * libm::expm1(l * t / self.duration)
        }
    }

    /// The time at which the sweep passes `f` [Hz] (clamped to the sweep).
    pub fn time_at(&self, f: f64) -> f64 {
        let l = self.log_ratio();
        if l == 0.0 || f.is_nan() || f <= 0.0 {
            return 0.0;
        }
        (libm::log(f / self.start_frequency) / l * self.duration).clamp(0.0, self.duration)
    }

    /// r(t).
    pub fn at(&self, t: f64) -> f64 {
        if (0.0..self.duration).contains(&t) {
            self.amplitude * libm::sin(self.phase_at(t)) + self.offset
        } else {
            self.offset
        }
    }
}

impl Default for Reference {
    /// paper.md §5: r(t) = 1.0·sin(2π·0.2·t) rad.
    fn default() -> Self {
        Self::Sine {
            amplitude: 1.0,
            frequency: 0.2,
            offset: 0.0,
            phase: DEFAULT_PHASE,
        }
    }
}

/// Largest magnitude of a reference parameter (amplitude, offset, constant [rad]; step time
/// [s]): 10⁴, some 1600 turns. Beyond it the reference is a typo, and q_d − q could drive the
/// law's terms out of any meaningful range.
pub const MAX_REFERENCE_MAGNITUDE: f64 = 1e4;

fn finite(name: &'static str, value: f64) -> Result<(), TrajectoryError> {
    if value.is_finite() && value.abs() <= MAX_REFERENCE_MAGNITUDE {
        Ok(())
    } else {
        Err(TrajectoryError::NotFinite { name, value })
    }
}

impl Reference {
    /// Check the parameters: amplitudes, offsets, phases, the step time and the constant
    /// finite; a frequency finite and ≥ 0.
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        match *self {
            Self::Sine {
                amplitude,
                frequency,
                offset,
                phase,
            }
            | Self::Square {
                amplitude,
                frequency,
                offset,
                phase,
            } => {
                finite("amplitude", amplitude)?;
                if !(frequency.is_finite() && frequency >= 0.0) {
                    return Err(TrajectoryError::NegativeFrequency { value: frequency });
                }
                finite("offset", offset)?;
                finite("phase", phase)
            }
            Self::Step { amplitude, time } => {
                finite("amplitude", amplitude)?;
                finite("time", time)
            }
            Self::Constant { value } => finite("value", value),
            Self::Chirp(c) => c.validate(),
        }
    }

    /// r(t).
    pub fn at(&self, t: f64) -> f64 {
        match *self {
            Self::Sine {
                amplitude,
                frequency,
                offset,
                phase,
            } => {
                // sin(2π f t + φ) = sin(2π·(f t + φ/2π)): the angle in turns, reduced exactly
                // by fuzzyloop_math::sin_turns (no rem_pio2 of a growing radian argument).
                amplitude * fuzzyloop_math::sin_turns(turns(frequency, t, phase)) + offset
            }
            Self::Square {
                amplitude,
                frequency,
                offset,
                phase,
            } => {
                let cycles = turns(frequency, t, phase);
                let phase = cycles - libm::floor(cycles);
                if phase < 0.5 {
                    offset + amplitude
                } else {
                    offset - amplitude
                }
            }
            Self::Step { amplitude, time } => {
                if t >= time {
                    amplitude
                } else {
                    0.0
                }
            }
            Self::Constant { value } => value,
            Self::Chirp(c) => c.at(t),
        }
    }
}

/// q_d, q̇_d, q̈_d at one sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DesiredState {
    /// q_d
    pub position: f64,
    /// q̇_d
    pub velocity: f64,
    /// q̈_d = a·b·(r − q_d) − (a + b)·q̇_d
    pub acceleration: f64,
}

/// The filter ẍ = a·b·(r − x) − (a+b)·ẋ with state (q_d, q̇_d), advanced by the exact ZOH map
/// x_{k+1} = A_d x_k + B_d r_k with A_d = exp(A·Ts), B_d = (I − A_d)·(1, 0)ᵀ (unit DC gain).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryFilter {
    a: f64,
    b: f64,
    ad: [[f64; 2]; 2],
    bd: [f64; 2],
    state: [f64; 2],
    held_reference: f64,
}

impl TrajectoryFilter {
    /// Filter with poles −a, −b, sampled at `period` seconds, starting at rest at 0.
    pub fn new(a: f64, b: f64, period: f64) -> Result<Self, TrajectoryError> {
        FilterPoles { a, b }.validate()?;
        if !(period.is_finite() && period > 0.0) {
            return Err(TrajectoryError::NonPositivePeriod { value: period });
        }
        let ad = transition_matrix(a, b, period);
        let bd = [1.0 - ad[0][0], -ad[1][0]];
        Ok(Self {
            a,
            b,
            ad,
            bd,
            state: [0.0, 0.0],
            held_reference: 0.0,
        })
    }

    /// Start from (q_d, q̇_d).
    pub fn with_initial_state(mut self, position: f64, velocity: f64) -> Self {
        self.state = [position, velocity];
        self
    }

    /// Step 1 of a period (paper.md §5): q_d, q̇_d at t_k and q̈_d from r_k; holds r_k for
    /// [`advance`](Self::advance).
    pub fn sample(&mut self, r: f64) -> DesiredState {
        self.held_reference = r;
        let [position, velocity] = self.state;
        DesiredState {
            position,
            velocity,
            acceleration: self.a * self.b * (r - position) - (self.a + self.b) * velocity,
        }
    }

    /// Step 6 of a period: (q_d, q̇_d) to t_{k+1} with r held at r_k.
    pub fn advance(&mut self) {
        let [x, v] = self.state;
        let r = self.held_reference;
        self.state = [
            self.ad[0][0] * x + self.ad[0][1] * v + self.bd[0] * r,
            self.ad[1][0] * x + self.ad[1][1] * v + self.bd[1] * r,
        ];
    }

    /// Current q_d.
    pub fn position(&self) -> f64 {
        self.state[0]
    }

    /// Current q̇_d.
    pub fn velocity(&self) -> f64 {
        self.state[1]
    }
}

/// exp(A·t) for A = [[0, 1], [−ab, −(a+b)]], eigenvalues −a, −b (Sylvester's formula;
/// the confluent form when a = b).
fn transition_matrix(a: f64, b: f64, t: f64) -> [[f64; 2]; 2] {
    let ab = a * b;
    let apb = a + b;
    if (a - b).abs() <= 1e-9 * a.max(b) {
        // exp(At) = e^{λt} (I + (A − λI) t), λ = −a.
        let l = -a;
        let e = libm::exp(l * t);
        return [
            [e * (1.0 - l * t), e * t],
            [e * (-ab * t), e * (1.0 + (-apb - l) * t)],
        ];
    }
    let (l1, l2) = (-a, -b);
    let (e1, e2) = (libm::exp(l1 * t), libm::exp(l2 * t));
    // (A − λ2 I)/(λ1 − λ2) e1 + (A − λ1 I)/(λ2 − λ1) e2
    let d = l1 - l2;
    let m = |l_other: f64, i: usize, j: usize| -> f64 {
        let aij = [[0.0, 1.0], [-ab, -apb]][i][j];
        aij - if i == j { l_other } else { 0.0 }
    };
    let mut out = [[0.0; 2]; 2];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = m(l2, i, j) / d * e1 - m(l1, i, j) / d * e2;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Analytic unit-step response of ab/((s+a)(s+b)): 1 − (b e^{−at} − a e^{−bt})/(b − a).
    fn step_response(a: f64, b: f64, t: f64) -> (f64, f64) {
        let y = 1.0 - (b * libm::exp(-a * t) - a * libm::exp(-b * t)) / (b - a);
        let v = a * b * (libm::exp(-a * t) - libm::exp(-b * t)) / (b - a);
        (y, v)
    }

    #[test]
    fn matches_analytic_step_response_to_1e12() {
        let ts = 1e-3;
        let mut f = TrajectoryFilter::new(5.0, 20.0, ts).unwrap();
        for k in 0..3000 {
            let t = k as f64 * ts;
            let s = f.sample(1.0);
            let (y, v) = step_response(5.0, 20.0, t);
            assert!(
                (s.position - y).abs() < 1e-12,
                "k={k}: {} vs {y}",
                s.position
            );
            assert!(
                (s.velocity - v).abs() < 1e-10,
                "k={k}: {} vs {v}",
                s.velocity
            );
            f.advance();
        }
    }

    #[test]
    fn unit_dc_gain() {
        let mut f = TrajectoryFilter::new(5.0, 20.0, 1e-3).unwrap();
        for _ in 0..20_000 {
            f.sample(2.5);
            f.advance();
        }
        assert!((f.position() - 2.5).abs() < 1e-12);
        assert!(f.velocity().abs() < 1e-12);
    }

    #[test]
    fn repeated_pole_is_exact_too() {
        let mut f = TrajectoryFilter::new(10.0, 10.0, 1e-3).unwrap();
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            let s = f.sample(1.0);
            let y = 1.0 - libm::exp(-10.0 * t) * (1.0 + 10.0 * t);
            assert!((s.position - y).abs() < 1e-9, "k={k}");
            f.advance();
        }
    }

    #[test]
    fn references() {
        let sine = Reference::Sine {
            amplitude: 1.0,
            frequency: 0.2,
            offset: 0.0,
            phase: 0.0,
        };
        assert!((sine.at(1.25) - 1.0).abs() < 1e-12);
        let sq = Reference::Square {
            amplitude: 1.0,
            frequency: 1.0,
            offset: 0.5,
            phase: 0.0,
        };
        assert_eq!((sq.at(0.25), sq.at(0.75)), (1.5, -0.5));
        // A phase shifts the signal: sin(2π·0.2·t + π/2) = cos(2π·0.2·t), and a square with
        // phase π starts on its negative half.
        let cosine = Reference::Sine {
            amplitude: 1.0,
            frequency: 0.2,
            offset: 0.0,
            phase: core::f64::consts::FRAC_PI_2,
        };
        assert!((cosine.at(0.0) - 1.0).abs() < 1e-15 && cosine.at(1.25).abs() < 1e-12);
        let late = Reference::Square {
            amplitude: 1.0,
            frequency: 1.0,
            offset: 0.5,
            phase: core::f64::consts::PI,
        };
        assert_eq!((late.at(0.25), late.at(0.75)), (-0.5, 1.5));
        // Phase 0 is bit-identical to the sine without one.
        let plain = Reference::default();
        for k in 0..1000 {
            let t = k as f64 * 1e-3;
            assert_eq!(
                plain.at(t).to_bits(),
                fuzzyloop_math::sin_turns(0.2 * t).to_bits()
            );
            // The sine itself: within a few ulps of libm's of the radian argument (whose
            // own rounding of 2π·0.2·t is up to ~1e-15 rad).
            let radians = libm::sin(2.0 * core::f64::consts::PI * 0.2 * t);
            assert!((plain.at(t) - radians).abs() <= 4e-15, "t = {t}");
        }
        let st = Reference::Step {
            amplitude: 2.0,
            time: 1.0,
        };
        assert_eq!((st.at(0.5), st.at(1.0)), (0.0, 2.0));
    }

    #[test]
    fn rejects_bad_parameters() {
        assert_eq!(
            TrajectoryFilter::new(-1.0, 2.0, 1e-3)
                .unwrap_err()
                .parameter(),
            "a"
        );
        assert_eq!(
            TrajectoryFilter::new(1.0, f64::NAN, 1e-3)
                .unwrap_err()
                .parameter(),
            "b"
        );
        assert!(TrajectoryFilter::new(1.0, 2.0, 0.0).is_err());
        let bad = [
            (
                Reference::Sine {
                    amplitude: f64::INFINITY,
                    frequency: 0.2,
                    offset: 0.0,
                    phase: 0.0,
                },
                "amplitude",
            ),
            (
                Reference::Square {
                    amplitude: 1.0,
                    frequency: -0.2,
                    offset: 0.0,
                    phase: 0.0,
                },
                "frequency",
            ),
            (
                Reference::Sine {
                    amplitude: 1.0,
                    frequency: 0.2,
                    offset: f64::NAN,
                    phase: 0.0,
                },
                "offset",
            ),
            (
                Reference::Step {
                    amplitude: 1.0,
                    time: f64::NAN,
                },
                "time",
            ),
            (
                Reference::Constant {
                    value: f64::NEG_INFINITY,
                },
                "value",
            ),
        ];
        for (r, name) in bad {
            assert_eq!(r.validate().unwrap_err().parameter(), name, "{r:?}");
        }
    }

    #[test]
    fn defaults_are_paper_md() {
        assert_eq!(FilterPoles::default(), FilterPoles { a: 5.0, b: 20.0 });
        assert_eq!(FilterPoles::default().validate(), Ok(()));
        assert_eq!(
            Reference::default(),
            Reference::Sine {
                amplitude: 1.0,
                frequency: 0.2,
                offset: 0.0,
                phase: 0.0,
            }
        );
        assert_eq!(Reference::default().validate(), Ok(()));
    }

    #[test]
    fn chirp_sweeps_logarithmically_and_its_phase_is_the_integral_of_its_frequency() {
        let c = Chirp {
            amplitude: 0.5,
            start_frequency: 0.1,
            end_frequency: 10.0,
            duration: 20.0,
            offset: 0.2,
            phase: 0.0,
        };
        c.validate().unwrap();
        // A decade per 10 s.
        assert!((c.frequency_at(10.0) - 1.0).abs() < 1e-12);
        assert!((c.frequency_at(20.0) - 10.0).abs() < 1e-12);
        assert!((c.time_at(1.0) - 10.0).abs() < 1e-9);
        // dφ/dt = 2π f(t), by central differences.
        for t in [0.5, 5.0, 12.3, 19.0] {
            let h = 1e-6;
            let d = (c.phase_at(t + h) - c.phase_at(t - h)) / (2.0 * h);
            let w = 2.0 * core::f64::consts::PI * c.frequency_at(t);
            assert!((d - w).abs() < 1e-5 * w, "t {t}: {d} vs {w}");
        }
        assert_eq!(Reference::Chirp(c).at(0.0), 0.2);
        assert_eq!(Reference::Chirp(c).at(25.0), 0.2);
        let r = Reference::Chirp(c).at(3.0);
        assert!((r - 0.2).abs() <= 0.5 && r != 0.2);
        // A constant-frequency "chirp" is a sine.
        let s = Chirp {
            end_frequency: 0.1,
            ..c
        };
        assert!((s.phase_at(2.5) - 2.0 * core::f64::consts::PI * 0.25).abs() < 1e-12);
        for (bad, name) in [
            (
                Chirp {
                    start_frequency: 0.0,
                    ..c
                },
                "frequency",
            ),
            (
                Chirp {
                    end_frequency: 0.05,
                    ..c
                },
                "end_frequency",
            ),
            (Chirp { duration: 0.0, ..c }, "duration"),
            (
                Chirp {
                    amplitude: f64::NAN,
                    ..c
                },
                "amplitude",
            ),
        ] {
            assert_eq!(bad.validate().unwrap_err().parameter(), name);
        }
    }
}
