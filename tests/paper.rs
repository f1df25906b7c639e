//! Every numeric claim of paper.md §6 (and the §4 stability note), at the defaults, each with
//! its tolerance written next to it.

use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{log::RunSummary, simulate_loop, MissSchedule};

/// One period of the 1-DOF paper run, flattened for the checks below.
struct Row {
    t: f64,
    q: f64,
    q_d: f64,
    friction: f64,
    compensation: f64,
    rho_hat: f64,
    eps_hat: f64,
    effective_gain: f64,
}

struct Run {
    rows: Vec<Row>,
    summary: Summary,
}

/// The figures of merit with the RMS unwrapped (every run here lasts 10 s).
struct Summary {
    rms_error_after_2s: f64,
    max_abs_command_after_1s: f64,
    final_rho_hat: f64,
}

/// The paper run of `cfg` through the engine's loop (plant node, arbiter, controller node),
/// as `fuzzyloop sim` runs it.
fn simulate(cfg: &Config, law: LawKind) -> Result<Run, fuzzyloop_engine::BuildError> {
    let r = simulate_loop::<1>(
        &cfg.clone().validated().expect("valid config"),
        law,
        &MissSchedule::none(),
    )?;
    let s: RunSummary = r.summary;
    let rows = r
        .rows
        .iter()
        .map(|x| {
            let c = x.command.expect("a lossless run answers every state");
            Row {
                t: x.t,
                q: x.state.q[0],
                q_d: c.q_d[0],
                friction: x.state.friction[0],
                compensation: c.compensation[0],
                rho_hat: c.rho_hat,
                eps_hat: c.eps_hat,
                effective_gain: c.effective_gain,
            }
        })
        .collect();
    Ok(Run {
        rows,
        summary: Summary {
            rms_error_after_2s: s.rms_error_after_2s.expect("10 s run"),
            max_abs_command_after_1s: s.max_abs_command_after_1s,
            final_rho_hat: s.final_rho_hat,
        },
    })
}

fn run(law: LawKind) -> Run {
    simulate(&Config::default(), law).expect("default config is valid")
}

fn at(rows: &[Row], t: f64) -> &Row {
    &rows[(t / 1e-3).round() as usize]
}

#[test]
fn baseline_rms_error_is_0_134_within_10_percent() {
    let s = run(LawKind::Baseline).summary;
    assert!(
        (s.rms_error_after_2s - 0.134).abs() <= 0.1 * 0.134,
        "baseline RMS {}",
        s.rms_error_after_2s
    );
    // Fig. 1: |u| ≤ ≈ 0.3 Nm (tolerance 0.05 Nm).
    assert!(
        s.max_abs_command_after_1s <= 0.35,
        "baseline max |u| {}",
        s.max_abs_command_after_1s
    );
}

#[test]
fn robust_rms_error_is_small_and_30x_below_baseline() {
    let b = run(LawKind::Baseline).summary;
    let r = run(LawKind::Robust).summary;
    // paper.md §6: 2–3e-3 rad; accepted ≤ 3.5e-3 rad and ≥ 30× better than baseline.
    assert!(
        r.rms_error_after_2s <= 3.5e-3,
        "robust RMS {}",
        r.rms_error_after_2s
    );
    assert!(
        b.rms_error_after_2s / r.rms_error_after_2s >= 30.0,
        "ratio {}",
        b.rms_error_after_2s / r.rms_error_after_2s
    );
}

#[test]
fn robust_command_stays_within_1_nm_after_first_second() {
    let s = run(LawKind::Robust).summary;
    assert!(
        s.max_abs_command_after_1s <= 1.0,
        "max |u| after 1 s {}",
        s.max_abs_command_after_1s
    );
}

#[test]
fn bound_estimates_rise_settle_near_one_half_and_stay_bounded() {
    let r = run(LawKind::Robust);
    let (a, b) = (at(&r.rows, 8.0), r.rows.last().unwrap());
    for (name, early, late) in [
        ("rho_hat", a.rho_hat, b.rho_hat),
        ("eps_hat", a.eps_hat, b.eps_hat),
    ] {
        // Settled: change over the last 2 s below 5 %.
        assert!(
            (late - early).abs() <= 0.05 * late,
            "{name} moved {early} -> {late}"
        );
        // ≈ 0.5 (tolerance ±30 %).
        assert!((0.35..=0.65).contains(&late), "{name} = {late}");
    }
    // Bounded over the whole run and never negative.
    assert!(r
        .rows
        .iter()
        .all(|x| (0.0..1.0).contains(&x.rho_hat) && (0.0..1.0).contains(&x.eps_hat)));
    // "rise fast": above half their final value within 1 s.
    assert!(at(&r.rows, 1.0).rho_hat > 0.5 * b.rho_hat);
}

#[test]
fn compensation_tracks_lugre_friction() {
    // Fig. 3: after 2 s the compensation follows F; RMS gap below 15 % of RMS F.
    let r = run(LawKind::Robust);
    let late: Vec<_> = r.rows.iter().filter(|x| x.t >= 2.0).collect();
    let rms = |f: &dyn Fn(&Row) -> f64| {
        (late.iter().map(|x| f(x).powi(2)).sum::<f64>() / late.len() as f64).sqrt()
    };
    let gap = rms(&|x| x.compensation - x.friction);
    let level = rms(&|x| x.friction);
    assert!(gap <= 0.15 * level, "gap {gap} vs friction level {level}");
    // friction level ≈ 0.3 Nm as the paper states (±0.05).
    assert!((level - 0.3).abs() < 0.05, "friction level {level}");
}

#[test]
fn ten_substeps_match_one_hundred_to_1e_5_rad() {
    let cfg = Config::default();
    let mut fine = cfg.clone();
    fine.timing.substeps = 100;
    for law in [LawKind::Baseline, LawKind::Robust] {
        let a = simulate(&cfg, law).unwrap();
        let b = simulate(&fine, law).unwrap();
        let d = a
            .rows
            .iter()
            .zip(&b.rows)
            .map(|(x, y)| (x.q - y.q).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-5, "{law:?}: max |q10 - q100| = {d}");
    }
}

#[test]
fn small_delta_crosses_the_gain_limit_and_diverges() {
    // paper.md §4: with δ1 = δ2 = 0.01 the loop gain near s = 0 exceeds 2J/Ts = 4.6 and the
    // run degrades after several seconds; δ = 0.1 stays bounded.
    let mut cfg = Config::default();
    cfg.controller
        .robust
        .get_or_insert_with(Default::default)
        .delta1 = 0.01;
    cfg.controller
        .robust
        .get_or_insert_with(Default::default)
        .delta2 = 0.01;
    let r = simulate(&cfg, LawKind::Robust).unwrap();
    let limit = fuzzyloop_control::discrete_gain_limit(0.0023, 1e-3);
    let first = r
        .rows
        .iter()
        .find(|x| x.effective_gain > limit)
        .expect("gain never crossed the limit");
    assert!(first.t < 2.0, "crossed at {}", first.t);
    // ρ̂ keeps growing: more than doubles between 5 s and 10 s (vs < 5 % for δ = 0.1).
    let (mid, end) = (at(&r.rows, 5.0).rho_hat, r.rows.last().unwrap().rho_hat);
    assert!(end > 2.0 * mid, "rho_hat {mid} -> {end}");
    // The error grows: worst error in the last second > 3× the worst between 2 and 5 s.
    let worst = |t0: f64, t1: f64| {
        r.rows
            .iter()
            .filter(|x| x.t >= t0 && x.t < t1)
            .map(|x| (x.q - x.q_d).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        worst(9.0, 10.0) > 3.0 * worst(2.0, 5.0),
        "{} vs {}",
        worst(9.0, 10.0),
        worst(2.0, 5.0)
    );
    // The default δ = 0.1 does not diverge.
    let ok = run(LawKind::Robust);
    assert!(ok.summary.final_rho_hat < 1.0);
    // And validation warns for a config that starts over the limit.
    cfg.controller
        .robust
        .get_or_insert_with(Default::default)
        .rho0 = 0.5;
    cfg.controller
        .robust
        .get_or_insert_with(Default::default)
        .eps0 = 0.5;
    assert!(!cfg.validate().unwrap().is_empty());
}

#[test]
fn velocity_reversals_show_stick_for_baseline_only() {
    // Fig. 1: the baseline lags at every velocity reversal; its error near a reversal is
    // > 20× the robust law's there (reversals of q_d at t = 1.25 + 2.5 m s, seen at ~ +0.1 s).
    let b = run(LawKind::Baseline);
    let r = run(LawKind::Robust);
    for t in [3.9, 6.4, 8.9] {
        let eb = (at(&b.rows, t).q - at(&b.rows, t).q_d).abs();
        let er = (at(&r.rows, t).q - at(&r.rows, t).q_d).abs();
        assert!(eb > 20.0 * er, "t={t}: baseline {eb} robust {er}");
    }
}
