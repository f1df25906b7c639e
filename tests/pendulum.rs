//! The pendulum plant (`plant.model = "pendulum"`, crates/plant/src/pendulum.rs), added as one
//! file and one registry line (docs/extending.md): its physics (energy decays with friction
//! and is kept without; the small-angle period; the static holding torque), its config keys,
//! `sim` of configs/pendulum.toml with the robust law, the three-process run bit-identical to
//! sim and replayed exactly, and `bench controllers` on it.

mod common;

use common::*;
use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{read_log, simulate_loop, LogRow, MissSchedule};
use fuzzyloop_plant::pendulum::{Pendulum, PendulumParams};
use fuzzyloop_plant::{InitialState, Plant, PlantModel};
use fuzzyloop_services::summary::{self, ControllerSummary, PlantSummary};
use nalgebra::SVector;
use std::path::{Path, PathBuf};
use std::time::Duration;

const T: Duration = Duration::from_secs(120);
const TS: f64 = 1e-3;

fn pendulum_toml() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/pendulum.toml")
}

fn pendulum_config() -> Config {
    let (cfg, warnings) = Config::load(&pendulum_toml()).expect("configs/pendulum.toml");
    assert!(warnings.is_empty(), "{warnings:?}");
    cfg
}

fn at(p: &PendulumParams, q: f64, qdot: f64) -> Pendulum {
    let initial = InitialState {
        position: [q],
        velocity: [qdot],
        internal: [0.0],
    };
    Pendulum::from_params(p, &initial).expect("valid pendulum")
}

fn step(pend: &mut Pendulum, u: f64) {
    let r = pend.step(&SVector::from([u]), TS, 10, 1000);
    assert!(!r.fault && !r.budget_hit, "{r:?}");
}

fn frictionless() -> PendulumParams {
    PendulumParams {
        viscous: 0.0,
        coulomb: 0.0,
        ..Default::default()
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
fn energy_decays_with_friction_and_is_kept_without() {
    // Released at 1 rad, u = 0, 20 s. With friction: E never rises (a dissipative step loses
    // energy; 1e-12 J of slack for rounding) and most of it is gone. Without: E is kept to
    // rounding-level drift (measured ~1e-14 relative; asserted 1e-10).
    let p = PendulumParams::default();
    let mut pend = at(&p, 1.0, 0.0);
    let e0 = pend.energy();
    let mut prev = e0;
    for _ in 0..20_000 {
        step(&mut pend, 0.0);
        let e = pend.energy();
        assert!(e <= prev + 1e-12, "energy rose: {prev} -> {e}");
        prev = e;
    }
    println!("with friction: E {e0} J -> {prev} J in 20 s");
    assert!(prev < 0.2 * e0, "E(20 s) = {prev} J of {e0} J");

    let mut pend = at(&frictionless(), 1.0, 0.0);
    let e0 = pend.energy();
    let mut worst: f64 = 0.0;
    for _ in 0..20_000 {
        step(&mut pend, 0.0);
        worst = worst.max(((pend.energy() - e0) / e0).abs());
    }
    println!("frictionless: relative energy drift {worst:e}");
    assert!(worst < 1e-10, "{worst}");
}

#[test]
fn small_angle_period_is_two_pi_sqrt_l_over_g() {
    // Frictionless, J = m l² (no added inertia), released at 0.01 rad: T = 2π√(l/g) up to the
    // amplitude correction θ0²/16 = 6e-6. Upward zero crossings, linearly interpolated
    // between periods, over 9 swings; asserted within 1e-4 relative (measured ~6e-6).
    let p = frictionless();
    let mut pend = at(&p, 0.01, 0.0);
    let mut crossings = Vec::new();
    let mut q_prev = pend.position()[0];
    for k in 1..=11_000 {
        step(&mut pend, 0.0);
        let q = pend.position()[0];
        if q_prev < 0.0 && q >= 0.0 {
            let frac = -q_prev / (q - q_prev);
            crossings.push((k as f64 - 1.0 + frac) * TS);
        }
        q_prev = q;
    }
    assert!(crossings.len() >= 10, "{crossings:?}");
    let n = crossings.len() - 1;
    let measured = (crossings[n] - crossings[0]) / n as f64;
    let expected = 2.0 * std::f64::consts::PI * (p.length / p.gravity).sqrt();
    let rel = (measured - expected).abs() / expected;
    println!("period {measured} s, 2π√(l/g) = {expected} s, relative {rel:e}");
    assert!(rel < 1e-4, "period {measured} vs {expected}");
}

#[test]
fn holding_still_takes_exactly_m_g_l_sin_theta() {
    // At rest at θ = 0.7 rad, u = m g l sin θ is an equilibrium (friction is 0 at q̇ = 0): the
    // state does not move in 5 s. 10 % less and it falls back towards 0.
    let p = PendulumParams::default();
    let theta: f64 = 0.7;
    let hold = p.mass * p.gravity * p.length * theta.sin();
    let mut pend = at(&p, theta, 0.0);
    for _ in 0..5000 {
        step(&mut pend, hold);
    }
    let [q, qdot] = pend.state();
    assert!(
        (q - theta).abs() < 1e-12 && qdot.abs() < 1e-12,
        "{q} {qdot}"
    );
    let mut weak = at(&p, theta, 0.0);
    for _ in 0..500 {
        step(&mut weak, 0.9 * hold);
    }
    assert!(weak.position()[0] < theta - 0.01, "{:?}", weak.state());
    // The controller's m1 and the plant's agree: J = m l².
    assert_eq!(
        <Pendulum as PlantModel<1>>::inertia_lower_bound_of(&p),
        p.mass * p.length * p.length
    );
    assert_eq!(pend.inertia_lower_bound(), p.inertia());
}

#[test]
fn config_keys_are_checked_by_name() {
    let base = std::fs::read_to_string(pendulum_toml()).unwrap();
    let refuse = |from: &str, to: &str, key: &str| {
        let text = base.replacen(from, to, 1);
        assert_ne!(text, base, "{from} not in the config");
        let e = Config::from_toml_str(&text)
            .and_then(|c| c.validated())
            .expect_err(key)
            .to_string();
        assert!(e.contains(key), "{key} not in: {e}");
    };
    refuse("mass = 0.5", "mass = -0.5", "plant.pendulum.mass");
    refuse(
        "coulomb_velocity = 0.01",
        "coulomb_velocity = 0.0",
        "plant.pendulum.coulomb_velocity",
    );
    refuse(
        "initial_bristle = [0.0]",
        "initial_bristle = [0.1]",
        "plant.initial_bristle[0]",
    );
    refuse(
        "model_error = 0.2",
        "known_inertia = [0.05]",
        "controller.known_inertia",
    );
    // config print fills the table in and feeds back.
    let cfg = pendulum_config();
    assert_eq!(cfg.dof(), 1);
    assert_eq!(cfg.plant.pendulum, Some(PendulumParams::default()));
    assert_eq!(Config::from_toml_str(&cfg.to_toml_string()).unwrap(), cfg);
}

#[test]
fn robust_law_tracks_the_pendulum_in_sim_and_beats_the_baseline() {
    let v = pendulum_config().validated().unwrap();
    let robust = simulate_loop::<1>(&v, LawKind::Robust, &MissSchedule::none()).unwrap();
    let baseline = simulate_loop::<1>(&v, LawKind::Baseline, &MissSchedule::none()).unwrap();
    let (r, b) = (rms(&robust.rows), rms(&baseline.rows));
    println!("RMS after 2 s: robust {r:e} rad, baseline {b:e} rad");
    // Measured (x86-64, release): robust 2.37e-3 rad, baseline 1.90e-2 rad (8.0x; the PID of
    // the config's [controller.pid] 7.24e-3). Asserted: the robust law tracks
    // (under 5 mrad, against a 1 rad sine) and is better than the baseline, which lacks the
    // friction compensation.
    assert!(r < 5e-3, "robust RMS {r}");
    assert!(r < b, "robust {r}, baseline {b}");
    assert_eq!(robust.arbiter.misses, 0);
    let gain_limit = 2.0 * PendulumParams::default().inertia() / TS;
    assert!(robust.summary.max_effective_gain < gain_limit);
}

#[test]
fn three_process_pendulum_run_is_bit_identical_to_sim_and_replays_exactly() {
    let scratch = Scratch::new("pendulum");
    let inst = instance("pendulum");
    run_ok(
        loop_run(&bin("fuzzyloop"), &inst, "2s", scratch.path())
            .arg("--config")
            .arg(pendulum_toml()),
        T,
    );
    let dir = run_dir_in(scratch.path());
    let cfg = Config::load(&dir.join("config.toml"))
        .expect("run config")
        .0;
    assert_eq!(cfg.plant.model.name(), "pendulum");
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

    // `fuzzyloop sim --config configs/pendulum.toml` from the CLI.
    let out = scratch.path().join("sim");
    run_ok(
        std::process::Command::new(bin("fuzzyloop"))
            .args(["sim", "--no-plots", "--config"])
            .arg(pendulum_toml())
            .arg("--out")
            .arg(&out),
        T,
    );
    let rows = read_log::<1>(&out.join("robust.csv")).expect("robust.csv");
    assert_eq!(rows.len(), 10_000);
    assert!(rms(&rows) < 5e-3);
}

/// `bench controllers` runs fuzzyloop's controller on the pendulum (a smoke run, no figures).
#[test]
fn bench_controllers_runs_the_pendulum_config() {
    let scratch = Scratch::new("pend-bench");
    let out = scratch.path().join("bench");
    let o = run(
        std::process::Command::new(bin("fuzzyloop"))
            .args(["bench", "controllers", "--duration", "1s", "--rounds", "1"])
            .args(["--controller", "builtin", "--config"])
            .arg(pendulum_toml())
            .arg("--out")
            .arg(&out)
            .env("FUZZYLOOP_IPC_ROOT", scratch.path().join("ipc")),
        Duration::from_secs(180),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v = read_bench_controllers_json(&out);
    assert_eq!(v["controllers"][0]["rounds"][0]["ticks"], 1000);
}
