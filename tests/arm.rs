//! The 2-link arm (docs/arm.md) end to end, with the same law code as the motor: the robust
//! law against the baseline (5.5) with the same 20 %-off known model, the three-process loop
//! against the offline run, and a plant and controller of different n refusing each other.

mod common;

use common::*;
use fuzzyloop_config::{Config, FlsInput, LawKind};
use fuzzyloop_engine::{read_log, simulate_loop, LogRow, MissSchedule};
use fuzzyloop_services::summary::{self, PlantSummary};
use std::path::{Path, PathBuf};
use std::time::Duration;

const T: Duration = Duration::from_secs(60);

fn arm_toml() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/arm.toml")
}

fn arm_config() -> Config {
    let (cfg, warnings) = Config::load(&arm_toml()).expect("configs/arm.toml");
    assert!(warnings.is_empty(), "{warnings:?}");
    cfg
}

/// RMS of q_j − q_d,j over the rows with t ≥ 2 s and a command, per joint.
fn rms_per_joint(rows: &[LogRow<2>]) -> [f64; 2] {
    let mut sq = [0.0; 2];
    let mut n = 0usize;
    for r in rows.iter().filter(|r| r.t >= 2.0) {
        let Some(c) = &r.command else { continue };
        for (j, acc) in sq.iter_mut().enumerate() {
            let e = r.state.q[j] - c.q_d[j];
            *acc += e * e;
        }
        n += 1;
    }
    assert!(n > 0, "no period after 2 s");
    sq.map(|s| (s / n as f64).sqrt())
}

#[test]
fn the_shipped_arm_config_is_the_arm_with_a_20_percent_model_error() {
    let cfg = arm_config();
    assert_eq!(cfg.dof(), 2);
    assert_eq!(cfg.controller.model_error, Some(0.2));
    // The nominal model is the plant's arm with masses and inertias 20 % higher.
    let plant = arm_dynamics(&cfg);
    assert_eq!(
        fuzzyloop_engine::KnownPart::<2>::from_config(&cfg.clone().validated().unwrap())
            .map(|k| match k {
                fuzzyloop_engine::KnownPart::TwoLinkArm(a) => a.dynamics,
                _ => panic!("the arm's nominal model"),
            })
            .unwrap(),
        plant.scaled(1.2)
    );
    // The drive can hold the arm against gravity at the shoulder and the elbow.
    let g = plant.gravity_torque_bound();
    for j in 0..2 {
        assert!(cfg.plant.drive_limit[j] > g[j], "joint {j}: {g:?}");
        assert!(cfg.controller.u_limit[j] > g[j], "joint {j}: {g:?}");
    }
    // Printing and reading back gives the same run.
    assert_eq!(Config::from_toml_str(&cfg.to_toml_string()).unwrap(), cfg);
}

#[test]
fn robust_law_is_ten_times_better_than_baseline_on_each_joint_with_20_percent_model_error() {
    let cfg = arm_config();
    let baseline = simulate_loop::<2>(
        &cfg.clone().validated().unwrap(),
        LawKind::Baseline,
        &MissSchedule::none(),
    )
    .unwrap();
    let robust = simulate_loop::<2>(
        &cfg.clone().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    let b = rms_per_joint(&baseline.rows);
    let r = rms_per_joint(&robust.rows);
    println!("RMS after 2 s per joint: baseline {b:?} rad, robust {r:?} rad");
    // The summary's per-joint figures are these (its rows start at t >= 2 s − 1e-9).
    for (run, mine) in [(&baseline, b), (&robust, r)] {
        let per = &run.summary.rms_error_after_2s_per_joint;
        assert_eq!(per.len(), 2, "{per:?}");
        for j in 0..2 {
            assert!(
                (per[j] - mine[j]).abs() <= 1e-3 * mine[j],
                "{per:?} vs {mine:?}"
            );
        }
    }
    // Measured (x86-64, release; per-joint FLS, δ1 = 0.2): baseline [5.37e-2, 1.297e-1],
    // robust [2.82e-3, 6.59e-4] rad, i.e. 19× and 197×. Asserted: 10× on each joint (the figure), and the
    // robust RMS below 5e-3 rad on each joint.
    for j in 0..2 {
        assert!(
            b[j] >= 10.0 * r[j],
            "joint {j}: baseline {} rad, robust {} rad: ratio {:.2} < 10",
            b[j],
            r[j],
            b[j] / r[j]
        );
        assert!(r[j] < 5e-3, "joint {j}: robust RMS {} rad", r[j]);
    }
    // The robust loop stays under the discrete-time gain limit of the true arm, 2·m1/Ts with
    // m1 = 0.010902 kg·m² (21.8 at 1 ms): no chattering loop behind the small error.
    let m1 = arm_dynamics(&cfg).inertia_lower_bound();
    let limit = 2.0 * m1 / cfg.timing.period.as_secs_f64();
    assert!(
        robust.summary.max_effective_gain < limit,
        "max effective gain {} >= {limit}",
        robust.summary.max_effective_gain
    );
    assert_eq!(robust.arbiter.misses, 0);
}

#[test]
fn a_per_joint_grid_over_position_and_velocity_also_beats_the_baseline_tenfold() {
    // controller.fls.input = "position_velocity": per joint a 2 × 2 grid over (q_j, q̇_j),
    // position sets at ±0.5 rad (width 0.5 rad) crossed with P/N on q̇_j, W0 by the velocity
    // set only. Measured (x86-64, release): robust [2.86e-3, 6.84e-4] rad (19× / 190× below
    // the baseline), max loop gain 18.9 (‖ξʲ‖² ∈ [1/4, 1] with 4 rules per joint).
    let mut cfg = arm_config();
    let f = &mut cfg
        .controller
        .robust
        .get_or_insert_with(Default::default)
        .fls;
    f.input = FlsInput::PositionVelocity;
    f.centres = vec![
        vec![0.5, 0.5, 0.05, 0.05],
        vec![0.5, 0.5, -0.05, -0.05],
        vec![-0.5, -0.5, 0.05, 0.05],
        vec![-0.5, -0.5, -0.05, -0.05],
    ];
    f.widths = vec![vec![0.5, 0.5, 0.05, 0.05]; 4];
    f.nominal_weights = vec![vec![0.1, -0.1, 0.1, -0.1]; 2];
    cfg.validate().expect("valid per-joint (q, q̇) grid");
    let baseline = simulate_loop::<2>(
        &cfg.clone().validated().unwrap(),
        LawKind::Baseline,
        &MissSchedule::none(),
    )
    .unwrap();
    let robust = simulate_loop::<2>(
        &cfg.clone().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    let b = rms_per_joint(&baseline.rows);
    let r = rms_per_joint(&robust.rows);
    println!("(q, q̇) grid per joint: baseline {b:?} rad, robust {r:?} rad");
    for j in 0..2 {
        assert!(b[j] >= 10.0 * r[j], "joint {j}: {b:?} vs {r:?}");
    }
    // Not the velocity-only FLS: the position sets change the run.
    let velocity_only = simulate_loop::<2>(
        &arm_config().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    assert_ne!(rms_per_joint(&velocity_only.rows), r);
    assert!(robust.summary.max_effective_gain < 21.8);
}

#[test]
fn three_process_arm_run_is_bit_identical_to_sim_until_a_counted_miss_and_replays_exactly() {
    let scratch = Scratch::new("arm");
    let inst = instance("arm");
    let out = run_ok(
        loop_run(&bin("fuzzyloop"), &inst, "3s", scratch.path())
            .arg("--config")
            .arg(arm_toml()),
        T,
    );
    let dir = run_dir_in(scratch.path());
    let cfg = Config::load(&dir.join("config.toml"))
        .expect("run config")
        .0;
    assert_eq!(cfg.dof(), 2);
    let log = read_log::<2>(&dir.join("log.csv")).expect("log.csv of a 2-DOF run");
    let plant: PlantSummary = summary::read(&dir.join("plant.json")).expect("plant.json");
    assert_identical_until_first_miss::<2>(
        &cfg.clone().validated().unwrap(),
        &log,
        plant.rt.fifo_priority > 0,
    );
    assert_eq!(services_of(&inst), Vec::<String>::new());
    // The report gives the tracking RMS per joint, in report.json and printed.
    let report = read_json(&dir.join("report.json"));
    let t = &report["tracking"];
    let per = assert_rms_per_joint(
        &t["rms_error_after_2s_per_joint"],
        t["rms_error_after_2s"].as_f64().expect("RMS after 2 s"),
        2,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let printed = format!(
        "  RMS per joint         joint 1 {:.4e}, joint 2 {:.4e} rad",
        per[0], per[1]
    );
    assert!(
        text.lines().any(|l| l == printed),
        "{printed:?} not in:\n{text}"
    );
    // The whole log, misses included, replayed through the engine's own nodes for n = 2.
    replay_hil_log::<2>(&cfg.clone().validated().unwrap(), &log);
}

#[test]
fn arm_plant_and_motor_controller_refuse_each_other_naming_both_sizes() {
    // Plant n = 2 first, controller n = 1 second: the controller refuses.
    let dir = Scratch::new("armdof");
    let inst = instance("armdof");
    let plant = Guarded::spawn(
        role_cmd("plant")
            .arg("--config")
            .arg(arm_toml())
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
    );
    // The plant marks itself ready only once a controller is connected: wait for its
    // services instead.
    let start = std::time::Instant::now();
    while services_of(&inst).is_empty() {
        assert!(start.elapsed() < T, "the arm plant created no services");
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = run(
        role_cmd("controller")
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
        T,
    );
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(e.contains("n = 2") && e.contains("n = 1"), "{e}");
    plant.signal(libc::SIGTERM);
    let _ = plant.wait(T);

    // Controller n = 1 first, plant n = 2 second: the plant refuses.
    let dir = Scratch::new("armdof2");
    let inst = instance("armdof2");
    let ctrl = Guarded::spawn(
        role_cmd("controller")
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
    );
    wait_for_file(&dir.path().join("controller.ready"), T);
    let out = run(
        role_cmd("plant")
            .arg("--config")
            .arg(arm_toml())
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
        T,
    );
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(e.contains("n = 2") && e.contains("n = 1"), "{e}");
    ctrl.signal(libc::SIGTERM);
    let _ = ctrl.wait(T);
    assert_eq!(services_of(&inst), Vec::<String>::new());
}

/// The dynamics of the config's `[plant.arm]` table.
fn arm_dynamics(cfg: &Config) -> fuzzyloop_plant::ArmDynamics {
    let table = cfg.plant.arm.as_ref().expect("[plant.arm]");
    table
        .params(&fuzzyloop_plant::InitialState::at_rest())
        .expect("valid table")
        .dynamics
}
