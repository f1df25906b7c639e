//! The hardened real-time path against real processes over real iceoryx2: this test process
//! plays the peer (a plant for the real controller, a controller for the real plant) and sends
//! what a broken or hostile local peer could: seq = u64::MAX, NaN states, 1e9 Nm and NaN
//! commands. Each must be refused or bounded, counted in the summary, flagged in the samples,
//! and leave the real-time loop within its period budget.

mod common;

use common::*;
use fuzzyloop_config::Config;
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_samples::{
    CommandSample, StateSample, STATE_FLAG_COMMAND_MISSED, STATE_FLAG_COMMAND_REFUSED,
    STATE_FLAG_DRIVE_LIMITED,
};
use fuzzyloop_services::summary::{self, ControllerSummary, PlantSummary};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(60);

fn period_ns() -> u64 {
    fuzzyloop_engine::period_ns(&fuzzyloop_config::ValidConfig::default())
}

#[test]
fn the_controller_refuses_seq_u64_max_and_answers_nan_states_with_zero() {
    let dir = Scratch::new("trust-ctrl");
    let inst = instance("trust-ctrl");
    let i = Instance::new(&inst).unwrap();
    let node = i.node(Role::Plant).unwrap();
    let ports = i
        .plant_ports::<1>(&node, Config::default().ipc.logger_buffer)
        .unwrap();
    let ctrl = Guarded::spawn(
        role_cmd("controller")
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
    );
    wait_for_file(&dir.path().join("controller.ready"), T);
    let start = Instant::now();
    while ports.command_publishers() == 0 {
        assert!(start.elapsed() < T, "controller never connected");
        std::thread::sleep(Duration::from_millis(5));
    }
    // A plant's clock: tick k at t0 + k·Ts, published at its tick.
    let ts = period_ns();
    let t0 = fuzzyloop_rt::now_ns();
    let state = |k: u64| {
        let mut s = StateSample::<1>::zeroed(k);
        s.t_tick_ns = t0 + k * ts;
        s.position = [0.001 * k as f64];
        s
    };
    let await_command = |want: Option<u64>| -> Option<CommandSample<1>> {
        // Wait for the answer (or, when none is due, 50 periods to be sure none comes: the
        // controller must have taken the sample by then, or the refusal count below fails).
        let limit = if want.is_some() {
            Duration::from_secs(5)
        } else {
            Duration::from_millis(50)
        };
        let t = Instant::now();
        loop {
            if let Some((c, _)) = ports.try_receive_command().unwrap() {
                return Some(c);
            }
            if t.elapsed() > limit {
                return None;
            }
            ports.wait_command_event(Duration::from_millis(2));
        }
    };
    let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    let (mut bogus, mut non_finite) = (0u64, 0u64);
    for k in 0..40u64 {
        // Publish no earlier than the tick (the controller refuses states from the future).
        fuzzyloop_rt::sleep_until_ns(t0 + k * ts);
        if k % 4 == 2 {
            // A sample claiming period u64::MAX: on this clock, off it, or at time 0.
            let mut s = state(k);
            s.header.seq = u64::MAX;
            s.t_tick_ns = [u64::MAX, s.t_tick_ns, 0][(k as usize / 4) % 3];
            s.header.t_publish_ns = fuzzyloop_rt::now_ns();
            ports.publish_state(s).unwrap();
            bogus += 1;
            assert!(
                await_command(None).is_none(),
                "a command for a u64::MAX state"
            );
        }
        let mut s = state(k);
        if k == 39 {
            // The plant's last period: the controller then exits cleanly.
            s.flags |= fuzzyloop_samples::STATE_FLAG_END_OF_RUN;
        }
        if k >= 20 && k % 2 == 1 {
            s.velocity = [bad[(k % 3) as usize]];
            non_finite += 1;
        }
        s.header.t_publish_ns = fuzzyloop_rt::now_ns();
        ports.publish_state(s).unwrap();
        let c = await_command(Some(k)).unwrap_or_else(|| panic!("no command for state {k}"));
        assert_eq!(c.header.seq, k);
        assert!(c.command[0].is_finite());
        if s.velocity[0].is_finite() {
            assert_eq!(c.flags & fuzzyloop_samples::COMMAND_FLAG_SAFE_ANSWER, 0);
        } else {
            assert_eq!(c.command, [0.0], "non-finite state {k} must get u = 0");
            assert_ne!(c.flags & fuzzyloop_samples::COMMAND_FLAG_SAFE_ANSWER, 0);
        }
    }
    drop(ports);
    drop(node);
    // The controller notices the plant is gone, exits 0 and counts what it refused.
    let out = ctrl.wait(T);
    assert!(out.status.success(), "{}", stderr(&out));
    let s: ControllerSummary = summary::read(&dir.path().join("controller.json")).unwrap();
    assert_eq!(s.refused_off_clock, bogus, "{s:?}");
    assert_eq!(s.non_finite_states, non_finite, "{s:?}");
    assert_eq!(s.commands_published, 40);
    // No catch-up was triggered by the bogus seq: every period was answered in order.
    assert_eq!(s.caught_up_periods, 0, "{s:?}");
    // Bounded work: even the slowest answer took well under a period.
    assert!(
        s.latency_ns.compute.p99 < period_ns(),
        "compute p99 {} ns",
        s.latency_ns.compute.p99
    );
}

#[test]
fn the_plant_clamps_1e9_nm_commands_and_refuses_nan_ones() {
    let dir = Scratch::new("trust-plant");
    let inst = instance("trust-plant");
    let i = Instance::new(&inst).unwrap();
    let node = i.node(Role::Controller).unwrap();
    let ports = i
        .controller_ports::<1>(&node, Config::default().ipc.logger_buffer)
        .unwrap();
    // A 10 ms period gives this (not real-time) test process time to answer in the period
    // even on a loaded machine; the plant's checks do not depend on the period. 100 substeps
    // keep the paper's RK4 step of 0.1 ms.
    let cfg_path = dir.path().join("slow.toml");
    std::fs::write(
        &cfg_path,
        "[timing]\nperiod = 0.01\nsubsteps = 100\nduration = 2.0\n",
    )
    .unwrap();
    let plant = Guarded::spawn(
        role_cmd("plant")
            .args(["--instance", &inst, "--config"])
            .arg(&cfg_path)
            .arg("--run-dir")
            .arg(dir.path()),
    );
    // Answer every state: odd periods with u = 1e9 Nm, even ones (from 20 on) with NaN.
    let mut states = Vec::new();
    let mut published_at = std::collections::HashMap::new();
    let (mut huge, mut nan) = (0u64, 0u64);
    let start = Instant::now();
    loop {
        assert!(start.elapsed() < T, "plant did not finish");
        ports.wait_state_event(Duration::from_millis(50));
        let mut got = false;
        while let Some((s, _)) = ports.try_receive_state().unwrap() {
            got = true;
            let k = s.header.seq;
            let mut c = CommandSample::<1>::zeroed(k);
            c.command = if k % 2 == 1 {
                huge += 1;
                [1e9]
            } else if k >= 20 {
                nan += 1;
                [f64::NAN]
            } else {
                [0.1]
            };
            c.header.t_publish_ns = fuzzyloop_rt::now_ns();
            ports.publish_command(c).unwrap();
            published_at.insert(k, c.header.t_publish_ns);
            states.push(s);
        }
        if !got && ports.state_publishers() == 0 && !states.is_empty() {
            break;
        }
    }
    let out = plant.wait(T);
    assert!(out.status.success(), "{}", stderr(&out));
    let p: PlantSummary = summary::read(&dir.path().join("plant.json")).unwrap();
    assert_eq!(p.ticks, 200);
    // Every state stayed finite; 1e9 was applied as the drive limit, flagged in the state
    // that followed it.
    assert!(states
        .iter()
        .all(|s| s.position[0].is_finite() && s.velocity[0].is_finite()));
    let limit = Config::default().plant.drive_limit[0];
    let mut nan_in_time = 0u64;
    for w in states.windows(2) {
        let (prev, next) = (&w[0], &w[1]);
        if next.header.seq != prev.header.seq + 1 {
            continue;
        }
        if prev.header.seq % 2 == 1 && next.flags & STATE_FLAG_COMMAND_MISSED == 0 {
            assert_eq!(next.applied_command, [limit], "period {}", next.header.seq);
            assert_ne!(next.flags & STATE_FLAG_DRIVE_LIMITED, 0);
        }
        if prev.header.seq % 2 == 0 && prev.header.seq >= 20 {
            // A NaN is never applied: a miss.
            assert_ne!(next.flags & STATE_FLAG_COMMAND_MISSED, 0);
            assert!(next.applied_command[0].is_finite());
            // Sent before the plant closed that period (its next tick), it was offered for
            // its own period and refused: flagged. A later one is for a past period and
            // ignored as such (not applied either).
            if published_at[&prev.header.seq] < next.t_tick_ns {
                nan_in_time += 1;
                // Refused by the drive: u = 0 for that period.
                assert_eq!(next.applied_command, [0.0], "period {}", next.header.seq);
                assert_ne!(
                    next.flags & STATE_FLAG_COMMAND_REFUSED,
                    0,
                    "period {}",
                    next.header.seq
                );
            }
        }
    }
    // Counted: every NaN that came in time was refused, none was applied.
    assert!(
        p.refused_non_finite_commands >= nan_in_time && p.refused_non_finite_commands <= nan,
        "{} refused of {nan} ({nan_in_time} in time)",
        p.refused_non_finite_commands
    );
    assert!(
        nan_in_time > nan / 2,
        "the test sent most NaNs late: {nan_in_time} of {nan}"
    );
    // Every clamped period (a fresh 1e9 or a held one during a NaN miss) is counted and flagged.
    let flagged = states
        .iter()
        .filter(|s| s.flags & STATE_FLAG_DRIVE_LIMITED != 0)
        .count() as u64;
    assert_eq!(states.len() as u64, p.ticks, "the test saw every state");
    assert_eq!(p.drive_limited_periods, flagged);
    assert!(
        flagged >= huge / 2,
        "{flagged} clamped periods for {huge} 1e9 commands"
    );
    // No 1e6-substep period: at the drive limit the motor reaches ~390 rad/s, whose bristle
    // stiffness would ask for up to ~3600 substeps per 10 ms; the integrator's budget bounds
    // every period, and each period it bound is counted and flagged. Nothing faulted.
    let budget = Config::default().timing.max_substeps;
    assert!(p.max_substeps_used <= budget, "{p:?}");
    let over = states
        .iter()
        .filter(|s| s.flags & fuzzyloop_samples::STATE_FLAG_SUBSTEP_BUDGET != 0)
        .count() as u64;
    assert_eq!(p.substep_budget_periods, over);
    assert_eq!(p.plant_faults, 0);
    assert!(
        p.latency_ns.plant_compute.p99 < p.period_ns,
        "plant compute p99 {} ns",
        p.latency_ns.plant_compute.p99
    );
    drop(ports);
    drop(node);
}
