//! The real loop: `fuzzyloop run` starts the three real processes over real iceoryx2 shared
//! memory. One 5 s run is shared by the tests below.

mod common;

use common::*;
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{read_log, LogRow};
use fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED;
use fuzzyloop_services::summary::{self, ControllerSummary, LoggerSummary, PlantSummary};
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Duration;

struct Run {
    dir: PathBuf,
    _scratch: Scratch,
    instance: String,
}

fn shared_run() -> &'static Run {
    static RUN: OnceLock<Run> = OnceLock::new();
    RUN.get_or_init(|| {
        let scratch = Scratch::new("hil");
        // A static is never dropped, so its Scratch would stay in /tmp: removed at exit.
        static DIR: OnceLock<PathBuf> = OnceLock::new();
        extern "C" fn remove_shared_run() {
            if let Some(d) = DIR.get() {
                let _ = std::fs::remove_dir_all(d);
            }
        }
        let _ = DIR.set(scratch.path().to_path_buf());
        // SAFETY: registers a plain function with no arguments, run once at exit.
        unsafe { libc::atexit(remove_shared_run) };
        let inst = instance("hil");
        run_ok(
            &mut loop_run(&bin("fuzzyloop"), &inst, "5s", scratch.path()),
            Duration::from_secs(60),
        );
        let dir = run_dir_in(scratch.path());
        Run {
            dir,
            _scratch: scratch,
            instance: inst,
        }
    })
}

fn rows(run: &Run) -> Vec<LogRow<1>> {
    read_log::<1>(&run.dir.join("log.csv")).expect("log.csv of a 1-DOF run")
}

fn config(run: &Run) -> ValidConfig {
    ValidConfig::load(&run.dir.join("config.toml"))
        .expect("run config")
        .0
}

fn plant(run: &Run) -> PlantSummary {
    summary::read(&run.dir.join("plant.json")).expect("plant.json")
}

fn flags(r: &LogRow<1>) -> u32 {
    r.timing.expect("a HIL row has timing").plant_flags
}

#[test]
fn hil_run_reproduces_sim_bit_for_bit_until_a_counted_miss() {
    let run = shared_run();
    let cfg = config(run);
    let log = rows(run);
    let p = plant(run);
    let flagged = log
        .iter()
        .filter(|r| flags(r) & STATE_FLAG_COMMAND_MISSED != 0)
        .count() as u64;
    assert_eq!(
        p.deadline_misses, flagged,
        "every miss is flagged in the log"
    );
    assert_identical_until_first_miss::<1>(&cfg, &log, p.rt.fifo_priority > 0);
}

#[test]
fn every_logged_period_is_explained_by_the_same_code() {
    let run = shared_run();
    replay_hil_log::<1>(&config(run), &rows(run));
}

#[test]
fn logger_accounts_for_every_published_sample() {
    let run = shared_run();
    let p = plant(run);
    let ctrl: ControllerSummary = summary::read(&run.dir.join("controller.json")).unwrap();
    let logger: LoggerSummary = summary::read(&run.dir.join("logger.json")).unwrap();
    assert_eq!(p.states_published, 5000);
    assert_eq!(
        logger.states_received + logger.states_lost,
        p.states_published
    );
    assert_eq!(
        logger.commands_received + logger.commands_lost,
        ctrl.commands_published
    );
    assert_eq!(logger.rows, logger.states_received);
    assert_eq!(logger.error, None);
    assert_eq!(logger.refused_header, 0);
    // The file parses back: consecutive sequence numbers, one per row.
    for (i, r) in rows(run).iter().enumerate() {
        assert_eq!(r.k, i as u64);
    }
    // Nothing was refused on a healthy loop.
    assert_eq!(p.refused_header_commands + p.refused_non_finite_commands, 0);
    assert_eq!(
        ctrl.refused_header + ctrl.refused_stale + ctrl.refused_off_clock,
        0
    );
    assert_eq!(
        (
            p.drive_limited_periods,
            p.substep_budget_periods,
            p.plant_faults
        ),
        (0, 0, 0)
    );
}

#[test]
fn loop_bodies_do_not_allocate_and_controller_sleeps() {
    let run = shared_run();
    let p = plant(run);
    let ctrl: ControllerSummary = summary::read(&run.dir.join("controller.json")).unwrap();
    // Counting global allocator in the executable: no system-allocator call in the loop body.
    assert_eq!(p.loop_allocations, 0, "plant: {p:?}");
    assert_eq!(ctrl.loop_allocations, 0, "controller: {ctrl:?}");
    // iceoryx2's per-loan block comes from the pre-allocated pool instead: one per publish.
    assert!(p.loop_pool_allocations >= 5000);
    // Event waits by default: no polling, and CPU time is a small share of wall time (an
    // unbounded spin would be at ~100 %).
    assert_eq!(ctrl.wait.strategy, "event");
    assert_eq!((ctrl.wait.spin_ns_total, p.wait.spin_ns_total), (0, 0));
    let share = ctrl.cpu_time_s / ctrl.wall_time_s;
    assert!(share < 0.5, "controller used {:.0} % CPU", share * 100.0);
}

#[test]
fn clean_exit_leaves_no_shared_memory() {
    let run = shared_run();
    assert_eq!(services_of(&run.instance), Vec::<String>::new());
}

/// The loop with the sensor and drive models on (docs/results/hil-realism.md, "all"): an
/// encoder, position noise, no velocity sensor (alpha-beta estimate), a 2-period delay, a
/// 0.5 ms current lag and a slew-rate limit, seeded. A separate 3 s run of the three real
/// processes.
const HIL_EFFECTS: &str = r#"
[plant.sensor]
counts_per_rev = 4096
position_noise = 2e-4
velocity = "none"
seed = 2026

[plant.drive]
slew_rate = 100.0
current_lag = 5e-4
delay_periods = 2

[controller.velocity]
estimator = "alpha_beta"
"#;

#[test]
fn seeded_sensor_and_drive_effects_run_bit_identical_to_sim_until_a_miss() {
    // Two real-time loops on the same two CPUs would make each other miss: run after the
    // shared run (the OnceLock blocks until it is done).
    shared_run();
    let scratch = Scratch::new("hil-fx");
    let cfg_path = scratch.path().join("effects.toml");
    std::fs::write(&cfg_path, HIL_EFFECTS).unwrap();
    let out = scratch.path().join("out");
    run_ok(
        loop_run(&bin("fuzzyloop"), &instance("hil-fx"), "3s", &out)
            .arg("--config")
            .arg(&cfg_path),
        Duration::from_secs(60),
    );
    let dir = run_dir_in(&out);
    let run = Run {
        dir,
        _scratch: scratch,
        instance: String::new(),
    };
    let cfg = config(&run);
    assert_eq!(
        cfg.plant.drive.delay_periods, 2,
        "the run used the effects config"
    );
    let log = rows(&run);
    let p = plant(&run);
    assert_eq!(p.loop_allocations, 0, "no allocation with the effects on");
    // What the controller saw is in the log next to the truth: the encoder's steps, no q̇.
    let step = std::f64::consts::TAU / 4096.0;
    for r in &log {
        let m = r.measured.expect("sensor model on: q_meas column");
        assert!(((m.q[0] / step) - (m.q[0] / step).round()).abs() < 1e-9);
        assert_eq!(m.qdot, None);
        let f = flags(r);
        assert_ne!(f & fuzzyloop_samples::STATE_FLAG_SENSOR_MODEL, 0);
        assert_ne!(f & fuzzyloop_samples::STATE_FLAG_VELOCITY_NOT_SENT, 0);
    }
    assert_identical_until_first_miss::<1>(&cfg, &log, p.rt.fifo_priority > 0);
    // With the drive's delay, slew and lag and the seeded noise, the whole log, misses
    // included, is the replay of its schedule (`fuzzyloop replay`).
    replay_hil_log::<1>(&cfg, &log);
    // The drive's torque is the command of two periods earlier, slewed and lagged: the
    // logged applied torque is not the command of the same period.
    let differs = log
        .windows(2)
        .filter(|w| match (w[0].command, w[1].timing) {
            (Some(c), Some(t)) => c.u != t.applied_u,
            _ => false,
        })
        .count();
    assert!(
        differs > log.len() / 2,
        "{differs} of {} periods",
        log.len()
    );
}
