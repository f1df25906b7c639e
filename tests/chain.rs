//! The synthetic 6-joint chain (docs/arm.md, "The 6-joint chain") end to end, n = 6, with the
//! same law code as the motor and the arm: one 2-rule FLS per joint, a per-joint reference
//! (frequencies and phases), robust against baseline with a 20 %-off known model, and the
//! three-process loop against the offline run.

mod common;

use common::*;
use fuzzyloop_config::{Config, FlsStructure, JointValues, LawKind};
use fuzzyloop_engine::{read_log, simulate_loop, LogRow, MissSchedule, SUPPORTED_DOF};
use fuzzyloop_services::summary::{self, ControllerSummary, PlantSummary};
use std::path::{Path, PathBuf};
use std::time::Duration;

const T: Duration = Duration::from_secs(60);
const N: usize = 6;

fn chain_toml() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/chain.toml")
}

fn chain_config() -> Config {
    let (cfg, warnings) = Config::load(&chain_toml()).expect("configs/chain.toml");
    assert!(warnings.is_empty(), "{warnings:?}");
    cfg
}

/// RMS of q_j − q_d,j over the rows with t ≥ 2 s and a command, per joint.
fn rms_per_joint(rows: &[LogRow<N>]) -> [f64; N] {
    let mut sq = [0.0; N];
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
fn the_shipped_chain_config_has_six_joints_per_joint_rules_and_references() {
    let cfg = chain_config();
    assert_eq!(cfg.dof(), N);
    assert!(SUPPORTED_DOF.contains(&N));
    assert_eq!(
        cfg.controller
            .robust
            .as_ref()
            .expect("robust table")
            .fls
            .structure,
        FlsStructure::PerJoint
    );
    assert!(matches!(cfg.trajectory.frequency, JointValues::Each(ref f) if f.len() == N));
    assert!(matches!(cfg.trajectory.phase, JointValues::Each(ref p) if p.len() == N));
    let g = chain_dynamics(&cfg).gravity_torque_bound();
    for j in 0..N {
        assert!(cfg.plant.drive_limit[j] > g[j], "joint {j}: {g:?}");
    }
    assert_eq!(Config::from_toml_str(&cfg.to_toml_string()).unwrap(), cfg);
}

#[test]
fn robust_law_is_ten_times_better_than_baseline_on_each_of_six_joints() {
    let cfg = chain_config();
    let baseline = simulate_loop::<N>(
        &cfg.clone().validated().unwrap(),
        LawKind::Baseline,
        &MissSchedule::none(),
    )
    .unwrap();
    let robust = simulate_loop::<N>(
        &cfg.clone().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    let b = rms_per_joint(&baseline.rows);
    let r = rms_per_joint(&robust.rows);
    println!("RMS after 2 s per joint: baseline {b:?} rad, robust {r:?} rad");
    // Measured (x86-64, release): baseline [4.96e-2, 6.36e-2, 4.49e-2, 6.72e-2, 7.49e-2,
    // 9.78e-2], robust [1.33e-3, 1.42e-3, 6.83e-4, 7.47e-4, 5.93e-4, 6.01e-4] rad (37× to
    // 163×). Asserted: 10× and robust < 3e-3 rad on each joint.
    for j in 0..N {
        assert!(
            b[j] >= 10.0 * r[j],
            "joint {j}: baseline {} rad, robust {} rad",
            b[j],
            r[j]
        );
        assert!(r[j] < 3e-3, "joint {j}: robust RMS {} rad", r[j]);
    }
    // The per-joint references differ: joints 0 and 1 share a frequency but not a phase.
    let row = &robust.rows[1000];
    let c = row.command.as_ref().unwrap();
    assert!((c.q_d[0] - c.q_d[1]).abs() > 1e-3, "{:?}", c.q_d);
    // Under the true chain's gain limit 2·m1/Ts (m1 = 0.01787 kg·m², 35.7 at 1 ms).
    let m1 = chain_dynamics(&cfg).inertia_lower_bound();
    assert!(robust.summary.max_effective_gain < 2.0 * m1 / cfg.timing.period.as_secs_f64());
    assert_eq!(robust.arbiter.misses, 0);
}

#[test]
fn three_process_chain_run_is_bit_identical_to_sim_until_a_counted_miss_and_replays_exactly() {
    let scratch = Scratch::new("chain");
    let inst = instance("chain");
    run_ok(
        loop_run(&bin("fuzzyloop"), &inst, "2s", scratch.path())
            .arg("--config")
            .arg(chain_toml()),
        T,
    );
    let dir = run_dir_in(scratch.path());
    let cfg = Config::load(&dir.join("config.toml"))
        .expect("run config")
        .0;
    assert_eq!(cfg.dof(), N);
    let log = read_log::<N>(&dir.join("log.csv")).expect("log.csv of a 6-DOF run");
    let plant: PlantSummary = summary::read(&dir.join("plant.json")).expect("plant.json");
    assert_identical_until_first_miss::<N>(
        &cfg.clone().validated().unwrap(),
        &log,
        plant.rt.fifo_priority > 0,
    );
    // n = 6 samples and the per-joint FLS keep the loop bodies allocation-free.
    let ctrl: ControllerSummary =
        summary::read(&dir.join("controller.json")).expect("controller.json");
    assert_eq!(plant.loop_allocations, 0, "plant: {plant:?}");
    assert_eq!(ctrl.loop_allocations, 0, "controller: {ctrl:?}");
    assert_eq!(services_of(&inst), Vec::<String>::new());
    replay_hil_log::<N>(&cfg.clone().validated().unwrap(), &log);
}

#[test]
fn sim_and_config_print_of_the_chain_from_the_cli() {
    let dir = Scratch::new("chainsim");
    let out = run(
        std::process::Command::new(bin("fuzzyloop"))
            .args(["sim", "--controller", "robust", "--config"])
            .arg(chain_toml())
            .arg("--out")
            .arg(dir.path()),
        T,
    );
    assert!(out.status.success(), "{}", stderr(&out));
    // One column per joint: the CSV is the n = 6 log, read back by the one reader.
    let csv = std::fs::read_to_string(dir.path().join("robust.csv")).unwrap();
    assert!(csv.starts_with(&format!("{}\n", fuzzyloop_engine::log_header::<N>(false))));
    assert!(csv.lines().next().unwrap().contains("q_6"));
    let rows = read_log::<N>(&dir.path().join("robust.csv")).unwrap();
    assert_eq!(rows.len(), 10_000);
    // summary.json and the printout give the RMS per joint besides the overall figure.
    let j = read_json(&dir.path().join("summary.json"));
    let r = &j["robust"];
    let rms = r["rms_error_after_2s_rad"].as_f64().expect("overall RMS");
    let per = assert_rms_per_joint(&r["rms_error_after_2s_per_joint_rad"], rms, N);
    let printed: Vec<String> = per
        .iter()
        .enumerate()
        .map(|(j, r)| format!("joint {} {r:.4e}", j + 1))
        .collect();
    let printed = format!(
        "          RMS error after 2 s per joint: {} rad",
        printed.join(", ")
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.lines().any(|l| l == printed),
        "{printed:?} not in:\n{text}"
    );
    // And they are the summary of the rows (the CSV's log read back).
    let s = fuzzyloop_engine::RunSummary::from_rows(&rows);
    assert_eq!(s.rms_error_after_2s_per_joint, per);
    assert_eq!(s.rms_error_after_2s, Some(rms));
    let png = std::fs::read(dir.path().join("robust_states.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // config print shows the filled-in [plant.chain] and the per-joint lists, and feeds back.
    let out = run(
        std::process::Command::new(bin("fuzzyloop"))
            .args(["config", "print", "--config"])
            .arg(chain_toml()),
        T,
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    for needle in [
        "[plant.chain]",
        "coupling = 0.2",
        "phase = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]",
        "frequency = [0.2, 0.2, 0.3, 0.3, 0.4, 0.4]",
        "structure = \"per_joint\"",
    ] {
        assert!(text.contains(needle), "{needle} not in\n{text}");
    }
    assert_eq!(Config::from_toml_str(&text).unwrap(), chain_config());
}

/// The dynamics of the config's `[plant.chain]` table.
fn chain_dynamics(cfg: &Config) -> fuzzyloop_plant::ChainDynamics {
    let table = cfg.plant.chain.as_ref().expect("[plant.chain]");
    table
        .params(&fuzzyloop_plant::InitialState::at_rest())
        .expect("valid table")
        .dynamics
}
