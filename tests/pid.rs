//! The PID law (`controller.law = "pid"`, crates/control/src/pid.rs), added as one file and
//! one registry line (docs/extending.md): its anti-windup, its derivative on the measurement,
//! no NaN whatever the input, `sim` of configs/pid.toml, the three-process run of it
//! bit-identical to sim and replayed exactly, and `bench controllers` on it.

mod common;

use common::*;
use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_control::pid::{Pid, PidLaw, PidParams};
use fuzzyloop_control::{
    ControlInput, ControlLaw, DesiredJoints, KnownInertia, LawContext, LawFamily,
};
use fuzzyloop_engine::{read_log, simulate_loop, LogRow, MissSchedule};
use fuzzyloop_services::summary::{self, ControllerSummary, PlantSummary};
use nalgebra::SVector;
use std::path::{Path, PathBuf};
use std::time::Duration;

const T: Duration = Duration::from_secs(120);

fn pid_toml() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/pid.toml")
}

fn pid_config() -> Config {
    let (cfg, warnings) = Config::load(&pid_toml()).expect("configs/pid.toml");
    assert!(warnings.is_empty(), "{warnings:?}");
    cfg
}

fn law(p: &PidParams, u_limit: f64) -> PidLaw<1> {
    Pid::build::<1, _>(
        p,
        LawContext {
            known: KnownInertia::new(SVector::from([0.0023])),
            u_limit: SVector::from([u_limit]),
            period: 1e-3,
        },
    )
    .expect("valid PID")
}

fn gains(kp: f64, ki: f64, kd: f64, tf: f64) -> PidParams {
    PidParams {
        kp: vec![kp],
        ki: vec![ki],
        kd: vec![kd],
        derivative_filter: tf,
        freeze_integrator_on_miss: true,
    }
}

fn input(q: f64, qdot: f64, q_d: f64) -> ControlInput<1> {
    ControlInput {
        position: SVector::from([q]),
        velocity: SVector::from([qdot]),
        desired: DesiredJoints {
            position: SVector::from([q_d]),
            ..DesiredJoints::zeros()
        },
    }
}

/// RMS of q − q_d over the rows with t ≥ 2 s and a command.
fn rms(rows: &[LogRow<1>]) -> f64 {
    let e: Vec<f64> = rows
        .iter()
        .filter(|r| r.t >= 2.0)
        .filter_map(|r| r.command.as_ref().map(|c| r.state.q[0] - c.q_d[0]))
        .collect();
    assert!(!e.is_empty());
    (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
}

#[test]
fn the_law_is_copy() {
    fn copy<T: Copy>() {}
    copy::<PidLaw<1>>();
    copy::<PidLaw<6>>();
    copy::<<Pid as LawFamily>::Law<2, KnownInertia<2>>>();
}

#[test]
fn integrator_stops_growing_while_the_drive_saturates_and_unwinds_after() {
    // A constant error of −1 rad (behind the target): Kp alone asks 20 Nm, the limit is
    // 0.5 Nm. The integrator must not move for 1000 periods; without saturation (a 1e6 Nm
    // limit) it grows by Ts·q̃ each period.
    let p = gains(20.0, 200.0, 0.5, 0.0);
    let mut sat = law(&p, 0.5);
    let mut free = law(&p, 1e6);
    for _ in 0..1000 {
        let o = sat.update(&input(0.0, 0.0, 1.0), true);
        assert_eq!(o.command[0], 0.5);
        assert!(o.diagnostics.saturated);
        free.update(&input(0.0, 0.0, 1.0), true);
    }
    assert_eq!(
        sat.integral()[0],
        0.0,
        "integrator wound up under saturation"
    );
    assert!(
        (free.integral()[0] + 1.0).abs() < 1e-9,
        "{}",
        free.integral()[0]
    );
    // Past the target (q̃ > 0) while still saturated high: integrating now pulls the command
    // back inside, so it is allowed (the integrator unwinds).
    let mut s = law(&gains(20.0, 200.0, 0.5, 0.0), 0.5);
    // Wind it negative first without saturation, then saturate the other way.
    for _ in 0..100 {
        s.update(&input(-0.001, 0.0, 0.0), true);
    }
    let before = s.integral()[0];
    assert!(before < 0.0);
    // q̃ = +0.01 and q̇ = −10: P asks −0.2, D +5, so the command saturates high; the
    // integrator's push −Ki·Ts·q̃ < 0 points back inside: integration continues.
    let o = s.update(&input(1e-2, -10.0, 0.0), true);
    assert!(o.diagnostics.saturated, "{o:?}");
    assert!(
        s.integral()[0] > before,
        "saturated but unwinding: must integrate"
    );
    // adapt = false (a missed command) holds the integrator, as configured.
    let held = s.integral()[0];
    s.update(&input(1e-2, 0.0, 0.0), false);
    assert_eq!(s.integral()[0], held);
    assert!(s.freezes_adaptation_on_miss());
}

#[test]
fn a_setpoint_step_kicks_no_derivative() {
    // At rest on the target, the reference steps by 0.1 rad: the command moves by exactly
    // Kp·0.1 (P only; the I term of this period is the integral before it, 0). A derivative
    // on the error would add Kd·0.1/Ts = 50 Nm here. With the filter on, the same.
    for tf in [0.0, 0.01] {
        let mut l = law(&gains(20.0, 200.0, 0.5, tf), 1e6);
        for _ in 0..10 {
            let o = l.update(&input(0.0, 0.0, 0.0), true);
            assert_eq!(o.command[0], 0.0);
        }
        let o = l.update(&input(0.0, 0.0, 0.1), true);
        assert!(
            (o.command[0] - 20.0 * 0.1).abs() < 1e-12,
            "tf {tf}: {}",
            o.command[0]
        );
        // The measured velocity does move it: −Kd·v_f, v_f = α·q̇ after one period of the
        // low-pass from 0 (α = Ts/(Tf + Ts); 1 without the filter). The I term is −Ki·I with
        // I = −1e-4 rad·s (one period at q̃ = −0.1).
        let o = l.update(&input(0.0, 1.0, 0.1), true);
        let alpha = 1e-3 / (tf + 1e-3);
        let expect = 20.0 * 0.1 + 200.0 * 1e-4 - 0.5 * alpha;
        assert!(
            (o.command[0] - expect).abs() < 1e-12,
            "tf {tf}: {} vs {expect}",
            o.command[0]
        );
    }
}

#[test]
fn never_a_nan_command_whatever_the_input() {
    let specials = [
        0.0,
        1.0,
        -3.0,
        1e300,
        -1e300,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
    ];
    let mut l = law(&gains(20.0, 200.0, 0.5, 0.005), 2.0);
    let mut n = 0;
    for &q in &specials {
        for &v in &specials {
            for &qd in &specials {
                for adapt in [true, false] {
                    let o = l.update(&input(q, v, qd), adapt);
                    let u = o.command[0];
                    assert!(u.is_finite() && u.abs() <= 2.0, "q {q} v {v} qd {qd}: {u}");
                    assert!(l.integral()[0].is_finite());
                    n += 1;
                }
            }
        }
    }
    assert_eq!(n, 1024);
    // And it still controls afterwards: a finite input gives a finite, sensible command.
    let mut l = law(&gains(20.0, 0.0, 0.5, 0.005), 2.0);
    l.update(&input(f64::NAN, f64::NAN, 0.0), true);
    let o = l.update(&input(0.01, 0.0, 0.0), true);
    assert!((o.command[0] + 0.2).abs() < 1e-12, "{o:?}");
}

#[test]
fn sim_of_the_shipped_pid_config_tracks_between_baseline_and_robust() {
    let cfg = pid_config();
    assert_eq!(cfg.controller.law, LawKind::Pid);
    let v = cfg.clone().validated().unwrap();
    let pid = simulate_loop::<1>(&v, LawKind::Pid, &MissSchedule::none()).unwrap();
    let base = simulate_loop::<1>(&v, LawKind::Baseline, &MissSchedule::none()).unwrap();
    let rob = simulate_loop::<1>(&v, LawKind::Robust, &MissSchedule::none()).unwrap();
    let (p, b, r) = (rms(&pid.rows), rms(&base.rows), rms(&rob.rows));
    println!("RMS after 2 s: pid {p:e}, baseline {b:e}, robust {r:e} rad");
    // Measured (x86-64, release): pid 5.21e-3, baseline 1.34e-1, robust 2.54e-3 rad. The
    // integrator beats the baseline's friction offset; stick-slip at the reversals keeps it
    // behind the robust law's friction compensation.
    assert!(p < 1e-2, "pid RMS {p}");
    assert!(p < b / 10.0 && p > r, "pid {p}, baseline {b}, robust {r}");
    assert!(pid.rows.iter().all(|r| r
        .command
        .as_ref()
        .is_none_or(|c| c.u.iter().all(|u| u.is_finite()))));
    assert_eq!(Config::from_toml_str(&cfg.to_toml_string()).unwrap(), cfg);
}

#[test]
fn three_process_pid_run_is_bit_identical_to_sim_and_replays_exactly_and_sim_cli_writes_it() {
    let scratch = Scratch::new("pid");
    let inst = instance("pid");
    run_ok(
        loop_run(&bin("fuzzyloop"), &inst, "2s", scratch.path())
            .arg("--config")
            .arg(pid_toml()),
        T,
    );
    let dir = run_dir_in(scratch.path());
    let cfg = Config::load(&dir.join("config.toml"))
        .expect("run config")
        .0;
    assert_eq!(cfg.controller.law, LawKind::Pid);
    let log = read_log::<1>(&dir.join("log.csv")).expect("log.csv");
    let plant: PlantSummary = summary::read(&dir.join("plant.json")).expect("plant.json");
    let v = cfg.clone().validated().unwrap();
    assert_identical_until_first_miss::<1>(&v, &log, plant.rt.fifo_priority > 0);
    let ctrl: ControllerSummary =
        summary::read(&dir.join("controller.json")).expect("controller.json");
    assert_eq!(plant.loop_allocations, 0, "plant: {plant:?}");
    assert_eq!(ctrl.loop_allocations, 0, "controller: {ctrl:?}");
    assert_eq!(services_of(&inst), Vec::<String>::new());
    replay_hil_log::<1>(&v, &log);
    // The report names the law (LawKind::name, not a list of laws in src/run.rs).
    assert_eq!(read_json(&dir.join("report.json"))["law"], "pid");

    // `fuzzyloop sim --controller pid --config configs/pid.toml` writes pid.csv and its
    // figures.
    let out = scratch.path().join("sim");
    run_ok(
        std::process::Command::new(bin("fuzzyloop"))
            .args(["sim", "--controller", "pid", "--config"])
            .arg(pid_toml())
            .arg("--out")
            .arg(&out),
        T,
    );
    let rows = read_log::<1>(&out.join("pid.csv")).expect("pid.csv");
    assert_eq!(rows.len(), 10_000);
    assert!(rms(&rows) < 1e-2);
    let png = std::fs::read(out.join("pid_states.png")).expect("pid_states.png");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    // Without --controller, sim runs the paper's pair and the config's own law beside them.
    let out = scratch.path().join("sim-default");
    run_ok(
        std::process::Command::new(bin("fuzzyloop"))
            .args(["sim", "--no-plots", "--config"])
            .arg(pid_toml())
            .arg("--out")
            .arg(&out),
        T,
    );
    for law in ["baseline", "robust", "pid"] {
        let rows = read_log::<1>(&out.join(format!("{law}.csv")))
            .unwrap_or_else(|e| panic!("{law}.csv: {e}"));
        assert_eq!(rows.len(), 10_000, "{law}");
    }
    let summary = read_json(&out.join("summary.json"));
    assert!(
        summary["pid"]["rms_error_after_2s_rad"]
            .as_f64()
            .is_some_and(|r| r < 1e-2),
        "{summary}"
    );
}

/// `bench controllers` runs fuzzyloop's controller with the PID config (a smoke run, no
/// figures).
#[test]
fn bench_controllers_runs_the_pid_config() {
    let scratch = Scratch::new("pid-bench");
    let out = scratch.path().join("bench");
    let o = run(
        std::process::Command::new(bin("fuzzyloop"))
            .args(["bench", "controllers", "--duration", "1s", "--rounds", "1"])
            .args(["--controller", "builtin", "--config"])
            .arg(pid_toml())
            .arg("--out")
            .arg(&out)
            .env("FUZZYLOOP_IPC_ROOT", scratch.path().join("ipc")),
        Duration::from_secs(180),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v = read_bench_controllers_json(&out);
    let c = &v["controllers"][0];
    assert_eq!(c["label"], "builtin");
    assert_eq!(c["rounds"][0]["ticks"], 1000, "{c}");
}
