//! The step figures and the chirp's frequency-response estimate (crates/engine/src/response.rs)
//! against what is known analytically: the baseline law (5.5) on a frictionless motor, whose
//! closed loop q/q_d is a ratio of two quadratics (`baseline_motor_response`), simulated by
//! the engine's own period code.

use fuzzyloop_config::{Config, LawKind, ReferenceKind, ValidConfig};
use fuzzyloop_engine::response::{
    arg, baseline_motor_response, frequency_response, norm, step_metrics, FrequencyPoint,
};
use fuzzyloop_engine::{simulate_loop, MissSchedule};
use fuzzyloop_trajectory::Reference;
use std::time::Duration;

/// Tolerance of the estimate against the continuous-time analytic response, at every point
/// of the estimated band (0.4–40 Hz for this sweep; measured worst 0.11 dB and 0.84°: the
/// input's −40 dB/decade roll-off weights each window towards its low end, and the 1 ms
/// sampling the analytic form leaves out).
const TOL_DB: f64 = 0.2;
const TOL_DEG: f64 = 1.5;

/// A motor without friction: LuGre with Fc = Fs = σ0 = 1e-9 (|F| ≤ 1e-9 Nm; the validation
/// wants them > 0) and no viscous or bristle damping.
fn frictionless(mut c: Config) -> Config {
    // The smallest σ0 the plant's physical bounds allow; F = σ0 z stays below g(v) = 1e-9 Nm.
    let f = &mut c.plant.motor.get_or_insert_with(Default::default).friction;
    f.sigma0 = fuzzyloop_plant::bounds::SIGMA0.0;
    f.coulomb = 1e-9;
    f.stiction = 1e-9;
    f.sigma1 = 0.0;
    f.sigma2 = 0.0;
    c
}

fn chirp_config(known_inertia: f64) -> Config {
    let mut c = frictionless(Config::default());
    c.controller.law = LawKind::Baseline;
    c.controller.known_inertia = vec![known_inertia];
    c.trajectory.reference = ReferenceKind::Chirp;
    c.trajectory.amplitude = vec![0.5];
    c.trajectory.frequency = fuzzyloop_config::JointValues::All(0.2);
    c.trajectory.chirp_end_frequency = 50.0;
    c.trajectory.chirp_duration = 40.0;
    c.timing.duration = Duration::from_secs(40);
    c
}

/// The paper motor's J (`plant.motor.inertia` by default).
fn motor_inertia() -> f64 {
    fuzzyloop_plant::MotorParams::default().inertia
}

fn estimate(c: &Config) -> Vec<FrequencyPoint> {
    let c = c.clone().validated().expect("valid config");
    let run = simulate_loop::<1>(&c, LawKind::Baseline, &MissSchedule::none()).unwrap();
    let [Reference::Chirp(chirp)] = c.trajectory.references::<1>().unwrap() else {
        panic!("not a chirp")
    };
    frequency_response(&run.rows, 0, &chirp)
}

#[test]
fn chirp_estimate_matches_the_analytic_baseline_loop_on_a_frictionless_motor() {
    // Half the true inertia in the known part: the loop passes q_d at low frequency and
    // Ĵ/J = −6 dB above ~10 Hz, with a phase dip between.
    let j = motor_inertia();
    let c = chirp_config(0.5 * j);
    let points = estimate(&c);
    assert!(points.len() >= 15, "{} points", points.len());
    let (lo, hi) = (points[0].frequency_hz, points.last().unwrap().frequency_hz);
    assert!(lo < 0.5 && hi > 30.0, "band {lo}..{hi} Hz");
    let baseline = ValidConfig::new(c.clone()).unwrap().0;
    let baseline = baseline.controller.baseline.as_ref().unwrap();
    let (lambda, k) = (baseline.lambda[0], baseline.k[0]);
    let mut worst = (0.0f64, 0.0f64);
    for p in &points {
        let h = baseline_motor_response(j, 0.5 * j, lambda, k, p.frequency_hz);
        let db = 20.0 * norm(h).log10();
        let deg = arg(h).to_degrees();
        let (e_db, e_deg) = ((p.magnitude_db - db).abs(), (p.phase_deg - deg).abs());
        worst = (worst.0.max(e_db), worst.1.max(e_deg));
        assert!(
            e_db <= TOL_DB && e_deg <= TOL_DEG,
            "{:.3} Hz: estimate {:.3} dB {:.2}°, analytic {db:.3} dB {deg:.2}°",
            p.frequency_hz,
            p.magnitude_db,
            p.phase_deg
        );
    }
    eprintln!(
        "{} points {lo:.2}..{hi:.2} Hz, worst error {:.3} dB, {:.2}°",
        points.len(),
        worst.0,
        worst.1
    );
    // The response is not flat: the check sees the −6 dB and the dip.
    let last = points.last().unwrap();
    assert!(last.magnitude_db < -4.0, "{last:?}");
    assert!(points.iter().any(|p| p.phase_deg < -10.0), "{points:?}");
}

#[test]
fn exact_known_inertia_gives_a_flat_response() {
    let j = motor_inertia();
    let points = estimate(&chirp_config(j));
    assert!(!points.is_empty());
    for p in &points {
        assert!(
            p.magnitude_db.abs() <= TOL_DB && p.phase_deg.abs() <= TOL_DEG,
            "{p:?}"
        );
    }
}

#[test]
fn step_metrics_of_the_baseline_loop_follow_the_trajectory_filter() {
    // Exact known inertia, no friction: q = q_d, i.e. the step through the filter
    // ab/((s+a)(s+b)) with a = 5, b = 20 rad/s: no overshoot, rise time and settling time of
    // that overdamped second-order system.
    let mut c = frictionless(Config::default());
    c.trajectory.reference = ReferenceKind::Step;
    c.trajectory.amplitude = vec![0.5];
    c.trajectory.step_time = 1.0;
    c.timing.duration = Duration::from_secs(4);
    let c = c.validated().expect("valid config");
    let run = simulate_loop::<1>(&c, LawKind::Baseline, &MissSchedule::none()).unwrap();
    let m = step_metrics(&run.rows, 0, 0.0, 0.5, 1.0).unwrap();
    // The filter's step response y(t) = 1 − (b e^{−at} − a e^{−bt})/(b − a), numerically.
    let y = |t: f64| 1.0 - (20.0 * (-5.0 * t).exp() - 5.0 * (-20.0 * t).exp()) / 15.0;
    let cross = |level: f64| {
        let mut t = 0.0;
        while y(t) < level {
            t += 1e-5;
        }
        t
    };
    let rise = cross(0.9) - cross(0.1);
    let settle = cross(0.98);
    assert!(
        (m.rise_time_s.unwrap() - rise).abs() < 2e-3,
        "{m:?} vs {rise}"
    );
    assert!(
        (m.settling_time_2pct_s.unwrap() - settle).abs() < 2e-3,
        "{m:?} vs {settle}"
    );
    assert!(m.overshoot_pct < 0.01, "{m:?}");
    assert!(m.steady_state_error_rad.abs() < 1e-3, "{m:?}");
    // Not settled: a log that ends before the band is reached says so.
    let short = &run.rows[..1200];
    let m = step_metrics(short, 0, 0.0, 0.5, 1.0).unwrap();
    assert_eq!(m.settling_time_2pct_s, None, "{m:?}");
    assert!(step_metrics(&run.rows, 0, 0.5, 0.5, 1.0).is_none());
}
