//! HIL realism through the engine's own nodes (docs/architecture.md "HIL realism"): each
//! sensor and drive effect changes what it should and nothing else, the seeded noise is
//! reproducible, the controller sees only the measurement, and every effect off is the paper
//! run. tests/hil.rs runs the same effects over real processes.

use fuzzyloop_config::{Config, LawKind, VelocityEstimatorKind, VelocitySensorKind};
use fuzzyloop_engine::{
    log_header_with, read_log, simulate_loop, write_log_row, Answer, CommandRefusal,
    ControllerNode, LoopRun, MissSchedule, Offer, PlantNode,
};
use fuzzyloop_samples::{
    CommandSample, StateSample, COMMAND_FLAG_SAFE_ANSWER, STATE_FLAG_COMMAND_MISSED,
    STATE_FLAG_COMMAND_REFUSED, STATE_FLAG_DRIVE_LIMITED, STATE_FLAG_SENSOR_MODEL,
    STATE_FLAG_VELOCITY_NOT_SENT,
};
use std::time::Duration;

fn short() -> Config {
    let mut c = Config::default();
    c.timing.duration = Duration::from_secs(3);
    c
}

fn sim(cfg: &Config) -> LoopRun<1> {
    simulate_loop::<1>(
        &cfg.clone().validated().expect("valid config"),
        cfg.controller.law,
        &MissSchedule::none(),
    )
    .unwrap()
}

fn rms(run: &LoopRun<1>) -> f64 {
    run.summary.rms_error_after_2s.unwrap()
}

/// Commands u_k = f(k) offered to a plant node for periods 0..n; the torques it applied.
fn applied(cfg: &Config, n: u64, f: impl Fn(u64) -> f64) -> Vec<(f64, u32)> {
    let mut p =
        PlantNode::<1>::from_config(&cfg.clone().validated().expect("valid config")).unwrap();
    (0..n)
        .map(|k| {
            let mut c = CommandSample::<1>::zeroed(k);
            c.command = [f(k)];
            assert_eq!(p.arbiter().offer(&c, k, u64::MAX), Offer::Accepted);
            let a = p.advance();
            (a.u[0], a.flags)
        })
        .collect()
}

#[test]
fn all_effects_off_measure_the_truth_and_log_the_paper_columns() {
    let run = sim(&short());
    assert!(run.rows.iter().all(|r| r.measured.is_none()));
    let mut p = PlantNode::<1>::from_config(&short().validated().unwrap()).unwrap();
    let s = p.measure(0, &fuzzyloop_engine::Applied { u: [0.0], flags: 0 });
    assert_eq!((s.position, s.velocity), (s.true_position, s.true_velocity));
    assert_eq!(s.flags, 0);
}

#[test]
fn encoder_quantises_the_measured_position_only() {
    let mut cfg = short();
    cfg.plant.sensor.counts_per_rev = 4096;
    let step = std::f64::consts::TAU / 4096.0;
    let run = sim(&cfg);
    for r in &run.rows {
        let m = r.measured.expect("sensor model on: measured columns");
        let counts = m.q[0] / step;
        assert!((counts - counts.round()).abs() < 1e-9, "k {}", r.k);
        assert!((m.q[0] - r.state.q[0]).abs() <= step / 2.0 + 1e-12);
        // The tachometer is untouched by the encoder.
        assert_eq!(m.qdot, Some(r.state.qdot));
    }
    // The controller saw a quantised position, so the closed loop moved differently.
    assert_ne!(rms(&run), rms(&sim(&short())));
}

#[test]
fn noise_is_seeded_same_seed_same_run_other_seed_other_run() {
    let mut cfg = short();
    cfg.plant.sensor.position_noise = 1e-4;
    cfg.plant.sensor.velocity_noise = 1e-2;
    cfg.plant.sensor.seed = 11;
    let a = sim(&cfg);
    let b = sim(&cfg);
    assert_eq!(a.rows, b.rows, "same seed: bit-identical");
    cfg.plant.sensor.seed = 12;
    let c = sim(&cfg);
    assert_ne!(a.rows, c.rows, "another seed: another run");
    // The noise is on the measurement: residuals of about σ.
    let n = a.rows.len() as f64;
    let sq = a
        .rows
        .iter()
        .map(|r| (r.measured.unwrap().q[0] - r.state.q[0]).powi(2))
        .sum::<f64>();
    let sigma = (sq / n).sqrt();
    assert!((sigma / 1e-4 - 1.0).abs() < 0.05, "σ_q {sigma}");
}

#[test]
fn without_a_velocity_sensor_the_controller_estimates_it() {
    let mut cfg = short();
    cfg.plant.sensor.velocity = VelocitySensorKind::None;
    cfg.plant.sensor.counts_per_rev = 4096;
    for est in [
        VelocityEstimatorKind::FiniteDifference,
        VelocityEstimatorKind::AlphaBeta,
    ] {
        cfg.controller.velocity.estimator = est;
        cfg.validate().unwrap();
        let run = sim(&cfg);
        assert_eq!(run.controller.answered, run.rows.len() as u64, "{est:?}");
        assert_eq!(run.controller.no_velocity_states, 0);
        assert!(run.rows.iter().all(|r| r.measured.unwrap().qdot.is_none()));
        let e = rms(&run);
        assert!(e.is_finite() && e < 0.05, "{est:?}: RMS {e}");
    }
    // A velocity-less state for a controller set to the measured q̇ (a plant of another
    // config): u = 0, flagged and counted, never the law on a made-up q̇.
    let mut ctrl = ControllerNode::<1>::from_config(&short().validated().unwrap()).unwrap();
    let mut s = StateSample::<1>::zeroed(0);
    s.t_tick_ns = 1_000_000_000;
    s.flags = STATE_FLAG_VELOCITY_NOT_SENT;
    match ctrl.on_state(&s, s.t_tick_ns, 0) {
        Answer::Safe(c) => assert_eq!((c.command, c.flags), ([0.0], COMMAND_FLAG_SAFE_ANSWER)),
        other => panic!("{other:?}"),
    }
    assert_eq!(ctrl.counters().no_velocity_states, 1);
}

#[test]
fn controller_output_does_not_depend_on_the_truth_fields() {
    let mut cfg = short();
    cfg.plant.sensor.counts_per_rev = 1024;
    cfg.plant.sensor.velocity = VelocitySensorKind::None;
    cfg.controller.velocity.estimator = VelocityEstimatorKind::AlphaBeta;
    let mut a = ControllerNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
    let mut b = a.clone();
    for k in 0..500u64 {
        let mut s = StateSample::<1>::zeroed(k);
        s.t_tick_ns = 1_000_000_000 + k * 1_000_000;
        s.position = [0.006 * (k / 10) as f64];
        s.flags = STATE_FLAG_SENSOR_MODEL | STATE_FLAG_VELOCITY_NOT_SENT;
        let mut garbage = s;
        garbage.true_position = [1e6 * k as f64];
        garbage.true_velocity = [f64::NAN];
        let (ra, rb) = (
            a.on_state(&s, s.t_tick_ns, 0),
            b.on_state(&garbage, s.t_tick_ns, 0),
        );
        match (ra, rb) {
            (Answer::Command(ca), Answer::Command(cb)) => {
                assert_eq!(ca.command, cb.command, "k {k}");
                assert!(ca.command[0].is_finite());
            }
            other => panic!("k {k}: {other:?}"),
        }
    }
}

#[test]
fn delay_shifts_the_applied_command_by_exactly_d_periods() {
    let f = |k: u64| 0.3 * (k as f64 * 0.05).sin();
    let base = applied(&short(), 300, f);
    for d in [1u32, 2, 5, 64] {
        let mut cfg = short();
        cfg.plant.drive.delay_periods = d;
        let delayed = applied(&cfg, 300, f);
        let d = d as usize;
        assert!(delayed[..d].iter().all(|&(u, _)| u == 0.0), "d {d}");
        assert_eq!(
            &delayed[d..],
            &base[..300 - d],
            "d {d}: shifted, bit for bit"
        );
    }
}

#[test]
fn slew_and_current_lag_follow_their_closed_forms() {
    let mut cfg = short();
    cfg.plant.drive.slew_rate = 200.0; // 0.2 Nm per 1 ms period
    let u = applied(&cfg, 10, |_| 1.0);
    for (m, (got, _)) in u.iter().enumerate() {
        let want = (0.2 * (m + 1) as f64).min(1.0);
        assert!((got - want).abs() < 1e-12, "slew period {m}: {got}");
    }
    let mut cfg = short();
    let tau = 0.5e-3;
    cfg.plant.drive.current_lag = tau;
    let u = applied(&cfg, 10, |_| 1.0);
    for (m, (got, _)) in u.iter().enumerate() {
        // Mean of 1 − e^{−t/τ} over period m+1.
        let (t0, t1) = (m as f64 * 1e-3, (m + 1) as f64 * 1e-3);
        let want = 1.0 - tau / 1e-3 * ((-t0 / tau).exp() - (-t1 / tau).exp());
        assert!(
            (got - want).abs() < 1e-12,
            "lag period {m}: {got} vs {want}"
        );
    }
}

#[test]
fn the_drive_clamps_and_flags_after_its_delay() {
    let mut cfg = short();
    cfg.plant.drive_limit = vec![0.2];
    cfg.plant.drive.delay_periods = 2;
    cfg.plant.drive.current_lag = 0.5e-3;
    let u = applied(&cfg, 50, |k| if k < 20 { 1.0 } else { 0.1 });
    // Periods 0, 1: the line's zeros (not limited); 2..21: the 1 Nm commands, clamped and
    // flagged; then 0.1 Nm, inside the limit.
    for (k, &(v, flags)) in u.iter().enumerate() {
        let limited = (2..22).contains(&k);
        assert_eq!(flags & STATE_FLAG_DRIVE_LIMITED != 0, limited, "k {k}");
        assert!(v.abs() <= 0.2, "k {k}: {v}");
    }
    let mut p = PlantNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
    let mut c = CommandSample::<1>::zeroed(0);
    c.command = [3.0];
    p.arbiter().offer(&c, 0, u64::MAX);
    for _ in 0..3 {
        p.advance();
    }
    assert_eq!(p.arbiter_counters().drive_limited, 1);
}

#[test]
fn a_nan_command_is_refused_and_counted_before_the_drive() {
    let mut cfg = short();
    cfg.plant.drive.delay_periods = 3;
    cfg.plant.drive.slew_rate = 100.0;
    cfg.plant.drive.current_lag = 1e-3;
    let mut p = PlantNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
    for k in 0..40u64 {
        let mut c = CommandSample::<1>::zeroed(k);
        c.command = [if k % 4 == 1 { f64::NAN } else { 0.5 }];
        let offer = p.arbiter().offer(&c, k, u64::MAX);
        assert_eq!(
            offer == Offer::Refused(CommandRefusal::NonFinite),
            k % 4 == 1,
            "k {k}"
        );
        let a = p.advance();
        assert!(a.u[0].is_finite(), "k {k}");
        if k % 4 == 1 {
            assert_eq!(
                a.flags & (STATE_FLAG_COMMAND_MISSED | STATE_FLAG_COMMAND_REFUSED),
                STATE_FLAG_COMMAND_MISSED | STATE_FLAG_COMMAND_REFUSED
            );
        }
        let s = p.measure(k + 1, &a);
        assert!(s.position[0].is_finite() && s.true_velocity[0].is_finite());
    }
    assert_eq!(p.arbiter_counters().refused_non_finite, 10);
}

#[test]
fn a_log_with_measured_columns_reads_back_exactly() {
    let mut cfg = short();
    cfg.timing.duration = Duration::from_millis(500);
    cfg.plant.sensor.counts_per_rev = 2000;
    cfg.plant.sensor.velocity = VelocitySensorKind::None;
    cfg.controller.velocity.estimator = VelocityEstimatorKind::FiniteDifference;
    cfg.controller.law = LawKind::Baseline;
    let run = sim(&cfg);
    let dir = std::env::temp_dir().join(format!("fuzzyloop-hil-effects-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("log.csv");
    let mut text = Vec::new();
    use std::io::Write;
    writeln!(text, "{}", log_header_with::<1>(false, true)).unwrap();
    for r in &run.rows {
        write_log_row(&mut text, r).unwrap();
    }
    std::fs::write(&path, &text).unwrap();
    assert!(String::from_utf8_lossy(&text)
        .lines()
        .next()
        .unwrap()
        .ends_with(",effective_gain,q_meas,qdot_meas"));
    assert_eq!(read_log::<1>(&path).unwrap(), run.rows);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_arm_runs_with_per_joint_sensor_and_drive_effects() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/arm.toml");
    let (mut cfg, _) = Config::load(std::path::Path::new(path)).unwrap();
    cfg.timing.duration = Duration::from_secs(3);
    cfg.plant.sensor.counts_per_rev = 4096;
    cfg.plant.sensor.position_noise = 1e-4;
    cfg.plant.sensor.velocity = VelocitySensorKind::None;
    cfg.controller.velocity.estimator = VelocityEstimatorKind::AlphaBeta;
    cfg.plant.drive.delay_periods = 1;
    cfg.plant.drive.current_lag = 5e-4;
    cfg.validate().unwrap();
    let run = simulate_loop::<2>(
        &cfg.clone().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    assert_eq!(run.controller.answered, 3000);
    let step = std::f64::consts::TAU / 4096.0;
    for r in &run.rows {
        let m = r.measured.unwrap();
        assert_eq!(m.qdot, None);
        for j in 0..2 {
            let counts = m.q[j] / step;
            assert!((counts - counts.round()).abs() < 1e-9);
            assert!(r.state.q[j].is_finite() && r.command.unwrap().u[j].is_finite());
        }
    }
    // Each joint draws its own noise: the two joints' measurement errors are not the same.
    let same = run
        .rows
        .iter()
        .filter(|r| {
            let m = r.measured.unwrap();
            m.q[0] - r.state.q[0] == m.q[1] - r.state.q[1]
        })
        .count();
    assert!(same < 300, "{same}");
    let rms = run.summary.rms_error_after_2s.unwrap();
    assert!(rms < 0.05, "RMS {rms}");
}
