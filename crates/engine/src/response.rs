//! What a controls engineer reads off a run's log: the step-response figures (rise time,
//! overshoot, 2 % settling time, steady-state error) when the reference is a step, and the
//! closed-loop frequency response q/q_d estimated from a chirp (a Bode plot). Functions of
//! the log rows and the configured reference only, so `sim`, `run` and a replay of a log
//! compute them alike. Not real-time code: they run on a finished log.

use crate::log::LogRow;
use fuzzyloop_trajectory::Chirp;
use nalgebra::Complex;

/// Step-response figures of one joint: q against a step of r from `initial` to `target` at
/// `step_time` (`trajectory.reference = "step"`; q_d is that step through the trajectory
/// filter, so these include the filter's own rise).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepMetrics {
    /// Joint index.
    pub joint: usize,
    /// When r steps [s].
    pub step_time: f64,
    /// r before the step [rad].
    pub initial: f64,
    /// r after the step [rad].
    pub target: f64,
    /// 10 % → 90 % of the step, first crossings [s]; None if q never reaches 90 %.
    pub rise_time_s: Option<f64>,
    /// Largest excursion beyond the target, in % of the step (0 when none).
    pub overshoot_pct: f64,
    /// From the step to the last time |q − target| exceeded 2 % of the step [s]; None if q
    /// is still outside the band at the end of the log (not settled).
    pub settling_time_2pct_s: Option<f64>,
    /// target − mean q over the last [`STEADY_STATE_WINDOW_S`] of the log [rad].
    pub steady_state_error_rad: f64,
}

/// The window at the end of the log over which the steady state is averaged [s].
pub const STEADY_STATE_WINDOW_S: f64 = 0.5;

/// The step figures of joint `joint` for a step of r from `initial` to `target` at
/// `step_time`; None when the step is zero or the log has no row after it.
pub fn step_metrics<const N: usize>(
    rows: &[LogRow<N>],
    joint: usize,
    initial: f64,
    target: f64,
    step_time: f64,
) -> Option<StepMetrics> {
    let step = target - initial;
    if joint >= N || step == 0.0 || !step.is_finite() {
        return None;
    }
    let after: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.t >= step_time - 1e-12)
        .map(|r| (r.t, r.state.q[joint]))
        .collect();
    let (&(t_end, _), &(t_first, _)) = (after.last()?, after.first()?);
    // Progress along the step: 0 at `initial`, 1 at `target`, whatever the sign of the step.
    let progress = |q: f64| (q - initial) / step;
    let first = |level: f64| {
        after
            .iter()
            .find(|(_, q)| progress(*q) >= level)
            .map(|p| p.0)
    };
    let rise_time_s = match (first(0.1), first(0.9)) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let peak = after
        .iter()
        .map(|(_, q)| progress(*q))
        .fold(f64::NEG_INFINITY, f64::max);
    let overshoot_pct = ((peak - 1.0) * 100.0).max(0.0);
    let outside = after
        .iter()
        .rev()
        .find(|(_, q)| (progress(*q) - 1.0).abs() > 0.02)
        .map(|p| p.0);
    let settling_time_2pct_s = match outside {
        None => Some(t_first - step_time),
        Some(t) if t < t_end => Some(t - step_time),
        Some(_) => None,
    };
    let tail: Vec<f64> = after
        .iter()
        .filter(|(t, _)| *t >= t_end - STEADY_STATE_WINDOW_S)
        .map(|p| p.1)
        .collect();
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    Some(StepMetrics {
        joint,
        step_time,
        initial,
        target,
        rise_time_s,
        overshoot_pct,
        settling_time_2pct_s,
        steady_state_error_rad: target - mean,
    })
}

/// One point of the closed-loop frequency response q/q_d.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FrequencyPoint {
    /// f [Hz].
    pub frequency_hz: f64,
    /// |q/q_d| in dB.
    pub magnitude_db: f64,
    /// ∠(q/q_d) [°], unwrapped along the frequency axis.
    pub phase_deg: f64,
    /// Periods of the excitation inside the estimation window (at least
    /// [`MIN_WINDOW_CYCLES`]).
    pub cycles: f64,
}

/// Points per decade of [`frequency_response`].
pub const POINTS_PER_DECADE: usize = 10;
/// Fewest excitation periods in an estimation window.
pub const MIN_WINDOW_CYCLES: f64 = 4.0;

/// The closed-loop frequency response from q_d to q of joint `joint`, estimated from a log
/// whose reference was `chirp`: at [`POINTS_PER_DECADE`] frequencies per decade inside the
/// sweep, both signals are demodulated with the chirp's own phase φ(t) over a Hann window
/// around the time the sweep passes that frequency (a third of a decade wide, widened to
/// [`MIN_WINDOW_CYCLES`] periods), their window means removed; the ratio of the two complex
/// amplitudes is H(f). The 2f image of the demodulation and the sweep's drift inside the
/// window are what the window averages away; H must vary slowly over a third of a decade
/// (the check against the analytic baseline loop in this module's tests states the error).
/// Rows without a command are skipped. Empty when the log does not cover a window.
pub fn frequency_response<const N: usize>(
    rows: &[LogRow<N>],
    joint: usize,
    chirp: &Chirp,
) -> Vec<FrequencyPoint> {
    let mut out = Vec::new();
    if joint >= N || chirp.validate().is_err() || chirp.end_frequency <= chirp.start_frequency {
        return out;
    }
    let samples: Vec<(f64, f64, f64)> = rows
        .iter()
        .filter_map(|r| r.command.map(|c| (r.t, c.q_d[joint], r.state.q[joint])))
        .collect();
    let Some(&(t_last, _, _)) = samples.last() else {
        return out;
    };
    let (f0, f1) = (chirp.start_frequency, chirp.end_frequency);
    let decades = (f1 / f0).log10();
    let n = (decades * POINTS_PER_DECADE as f64).floor() as usize;
    let half_width = 10f64.powf(1.0 / 12.0); // ± a twelfth of a decade
    let mut last_phase: Option<f64> = None;
    for i in 0..=n {
        let f = f0 * 10f64.powf(i as f64 / POINTS_PER_DECADE as f64);
        let (mut lo, mut hi) = (f / half_width, f * half_width);
        // Widen to enough periods: cycles in [t(lo), t(hi)] = ∫ f dt = (φ(hi) − φ(lo)) / 2π.
        let cycles = |lo: f64, hi: f64| {
            (chirp.phase_at(chirp.time_at(hi)) - chirp.phase_at(chirp.time_at(lo)))
                / (2.0 * core::f64::consts::PI)
        };
        while cycles(lo, hi) < MIN_WINDOW_CYCLES && (lo > f0 || hi < f1) {
            lo /= 1.05;
            hi *= 1.05;
        }
        // Only windows wholly inside the sweep and the log.
        if lo < f0 || hi > f1 {
            continue;
        }
        let (ta, tb) = (chirp.time_at(lo), chirp.time_at(hi));
        if tb > t_last {
            break;
        }
        let window: Vec<&(f64, f64, f64)> = samples
            .iter()
            .filter(|(t, _, _)| *t >= ta && *t <= tb)
            .collect();
        if window.len() < 16 {
            continue;
        }
        let hann = |t: f64| {
            let x = (t - ta) / (tb - ta);
            0.5 - 0.5 * (2.0 * core::f64::consts::PI * x).cos()
        };
        let wsum: f64 = window.iter().map(|(t, _, _)| hann(*t)).sum();
        let mean_in = window.iter().map(|(t, x, _)| hann(*t) * x).sum::<f64>() / wsum;
        let mean_out = window.iter().map(|(t, _, y)| hann(*t) * y).sum::<f64>() / wsum;
        let (mut x_in, mut x_out) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
        for (t, x, y) in &window {
            let w = hann(*t);
            let phi = chirp.phase_at(*t);
            let e = Complex::new(phi.cos(), -phi.sin());
            x_in += e * (w * (x - mean_in));
            x_out += e * (w * (y - mean_out));
        }
        if norm(x_in) == 0.0 || !norm(x_in).is_finite() || !norm(x_out).is_finite() {
            continue;
        }
        let h = x_out / x_in;
        let mut phase = arg(h).to_degrees();
        if let Some(prev) = last_phase {
            phase -= 360.0 * ((phase - prev) / 360.0).round();
        }
        last_phase = Some(phase);
        out.push(FrequencyPoint {
            frequency_hz: f,
            magnitude_db: 20.0 * norm(h).log10(),
            phase_deg: phase,
            cycles: cycles(lo, hi),
        });
    }
    out
}

/// |z| (nalgebra's complex type is built without num-complex's std methods here).
pub fn norm(z: Complex<f64>) -> f64 {
    z.re.hypot(z.im)
}

/// ∠z [rad].
pub fn arg(z: Complex<f64>) -> f64 {
    z.im.atan2(z.re)
}

/// The analytic closed-loop response q/q_d of the baseline law (5.5) on a frictionless motor
/// J q̈ = u, continuous time: with u = Ĵ q̈_r − K s, q̈_r = q̈_d − Λ(q̇ − q̇_d), s = (q̇ − q̇_d)
/// + Λ(q − q_d) (4.1),
///
/// q/q_d = (Ĵ s² + (ĴΛ + K) s + KΛ) / (J s² + (ĴΛ + K) s + KΛ),
///
/// 1 at every frequency when the known inertia Ĵ is the true J, Ĵ/J at high frequency.
pub fn baseline_motor_response(
    inertia: f64,
    known_inertia: f64,
    lambda: f64,
    k: f64,
    frequency_hz: f64,
) -> Complex<f64> {
    let s = Complex::new(0.0, 2.0 * core::f64::consts::PI * frequency_hz);
    let common = s * (known_inertia * lambda + k) + k * lambda;
    (s * s * known_inertia + common) / (s * s * inertia + common)
}
