//! The replay library on logs it made itself (no processes): a schedule read back from a
//! replayed log is the schedule, a replay verifies against its own log, and losses, edits and
//! misses are found where they are. The real runs are in tests/replay.rs at the workspace root.

use fuzzyloop_config::{Config, ValidConfig};
use fuzzyloop_engine::{simulate_loop, LogRow, MissSchedule};
use fuzzyloop_replay::metrics::Metrics;
use fuzzyloop_replay::set::{apply_set, SetError};
use fuzzyloop_replay::sweep::{grid, sweep, Axis};
use fuzzyloop_replay::{replay, verify, Loss, RecordedPeriod, Schedule};

fn cfg(seconds: f64) -> ValidConfig {
    let mut c = Config::default();
    c.timing.duration = fuzzyloop_config::from_seconds(seconds).expect("a run length");
    c.validated().expect("valid config")
}

/// A schedule of `n` clean periods with command k lost for k in `lost`.
fn schedule(n: usize, lost: std::ops::Range<u64>) -> Schedule {
    let mut periods = vec![
        RecordedPeriod {
            logged: true,
            answer: Some((20_000, 40_000)),
            applied: Some(true),
            refusals: 0,
        };
        n
    ];
    for k in lost {
        periods[k as usize].applied = Some(false);
    }
    Schedule {
        t0_ns: 5_000_000_000,
        periods,
        planned_periods: n as u64,
    }
}

#[test]
fn a_replayed_log_gives_back_its_schedule_and_verifies() {
    let c = cfg(1.0);
    let s = schedule(1000, 300..340);
    let run = replay::<1>(&c, &s).unwrap();
    assert_eq!(run.rows.len(), 1000);
    assert_eq!(run.arbiter.misses, 40);
    // rt.watchdog_periods = 10 by default: 30 periods in the safe state.
    assert_eq!(run.arbiter.safe_state_entries, 1);
    let back = Schedule::from_log(&c, &run.rows).unwrap();
    assert_eq!(back.misses(), (300..340).collect::<Vec<_>>());
    assert_eq!(back.t0_ns, s.t0_ns);
    let v = verify(&run.rows, &back, &run);
    assert!(v.identical(), "{}", v.line());
    assert_eq!(v.line(), "reproduced 1000 of 1000 periods bit for bit");
}

#[test]
fn without_misses_a_replay_is_the_simulation() {
    let c = cfg(1.0);
    let r = replay::<1>(&c, &schedule(1000, 0..0)).unwrap();
    let sim = simulate_loop::<1>(&c, c.controller.law, &MissSchedule::none()).unwrap();
    for (a, b) in r.rows.iter().zip(&sim.rows) {
        assert_eq!((a.state, a.command), (b.state, b.command), "period {}", a.k);
    }
    // The simulator's own losses are the schedule's: a stall of 20 commands at 500.
    let stalled = simulate_loop::<1>(&c, c.controller.law, &MissSchedule::stall(500, 20)).unwrap();
    let r = replay::<1>(&c, &schedule(1000, 500..520)).unwrap();
    for (a, b) in r.rows.iter().zip(&stalled.rows) {
        assert_eq!(a.state, b.state, "period {}", a.k);
    }
}

fn log_of(c: &ValidConfig) -> Vec<LogRow<1>> {
    replay::<1>(c, &schedule(1000, 300..340)).unwrap().rows
}

#[test]
fn lost_rows_an_edit_and_a_cut_are_found_at_their_period() {
    let c = cfg(1.0);
    let full = log_of(&c);
    // Rows 100..110 lost (a logger restart): reproduced up to 100, the rest matches.
    let gap: Vec<_> = full
        .iter()
        .filter(|r| !(100..110).contains(&r.k))
        .copied()
        .collect();
    let s = Schedule::from_log(&c, &gap).unwrap();
    let v = verify(&gap, &s, &replay::<1>(&c, &s).unwrap());
    assert_eq!(v.reproduced, 100);
    assert_eq!(v.first_loss, Some(Loss::Rows { from: 100, to: 110 }));
    assert_eq!((v.after_loss_checked, v.after_loss_identical), (890, 890));
    assert!(!v.identical());
    // An edited command.
    let mut edited = full.clone();
    edited[777].command.as_mut().unwrap().u[0] += 1e-9;
    let s = Schedule::from_log(&c, &edited).unwrap();
    let v = verify(&edited, &s, &replay::<1>(&c, &s).unwrap());
    let d = v.first_difference.clone().unwrap();
    assert_eq!((v.reproduced, d.k, d.field.as_str()), (777, 777, "u"));
    // A log cut at 600 (no END_OF_RUN): reproduced 600 of the planned 1000.
    let cut = &full[..600];
    let s = Schedule::from_log(&c, cut).unwrap();
    let v = verify(cut, &s, &replay::<1>(&c, &s).unwrap());
    assert_eq!((v.reproduced, v.periods), (600, 1000));
    assert!(matches!(v.first_loss, Some(Loss::Tail { last: 599, .. })));
    // A simulator's log has no schedule.
    let sim = simulate_loop::<1>(&c, c.controller.law, &MissSchedule::none()).unwrap();
    assert!(Schedule::from_log(&c, &sim.rows).is_err());
}

#[test]
fn set_takes_any_key_and_names_the_one_it_refuses() {
    let c = cfg(1.0);
    let d = apply_set(
        &c,
        &[
            "controller.law=baseline".into(),
            "controller.baseline.k=[0.3]".into(),
            "controller.robust.gamma1=4".into(),
            "plant.sensor.seed=7".into(),
        ],
    )
    .unwrap();
    assert_eq!(d.controller.law, fuzzyloop_config::LawKind::Baseline);
    assert_eq!(d.controller.baseline.as_ref().unwrap().k, vec![0.3]);
    assert_eq!(d.controller.robust.as_ref().unwrap().gamma1, 4.0);
    for (arg, key) in [
        ("controller.robust.gama1=4", "controller.robust.gama1"),
        ("controller.robust.gamma1=-4", "controller.robust.gamma1"),
        ("controller.robust.gamma1.x=4", "controller.robust.gamma1"),
        // A moved key names its new place.
        ("controller.gamma1=4", "controller.robust.gamma1"),
        ("controller.k=[0.3]", "controller.robust.k"),
        ("plant.inertia=0.003", "plant.motor.inertia"),
        ("timing.period=0.002", "timing.period"),
    ] {
        let e = apply_set(&c, &[arg.into()]).unwrap_err();
        assert!(e.to_string().contains(key), "{arg}: {e}");
    }
    assert!(matches!(
        apply_set(&c, &["=3".into()]),
        Err(SetError::Syntax { .. })
    ));
    assert!(matches!(
        apply_set(&c, &["controller.fls.centres=[[0.1]]".into()]),
        Err(SetError::Moved { .. })
    ));
}

#[test]
fn sweep_axes_grids_and_points() {
    let c = cfg(0.5);
    let a = Axis::parse("controller.robust.gamma1=1:3:3", &c).unwrap();
    assert_eq!(
        (a.values.clone(), a.recorded),
        (vec![1.0, 2.0, 3.0], Some(2.0))
    );
    let k = Axis::parse("controller.robust.k=0.1:0.2:2", &c).unwrap();
    assert_eq!(k.per_joint, Some(1));
    let w = Axis::parse("rt.watchdog_periods=5:20:4", &c).unwrap();
    assert!(w.integer);
    assert_eq!(w.values, vec![5.0, 10.0, 15.0, 20.0]);
    for bad in [
        "controller.robust.gamma1=1:3",
        "controller.robust.gamma1=1:x:3",
        "controller.robust.gamma1=1:3:0",
        "controller.law=1:2:2",
    ] {
        assert!(Axis::parse(bad, &c).is_err(), "{bad}");
    }
    assert_eq!(
        grid(&[a.clone(), k.clone()]),
        vec![
            vec![1.0, 0.1],
            vec![1.0, 0.2],
            vec![2.0, 0.1],
            vec![2.0, 0.2],
            vec![3.0, 0.1],
            vec![3.0, 0.2]
        ]
    );
    let s = schedule(500, 100..130);
    let points = sweep::<1>(&c, &s, &[a, k]).unwrap();
    assert_eq!(points.len(), 6);
    // Each point is the replay with that setting, whatever thread ran it.
    let at = apply_set(
        &c,
        &[
            "controller.robust.gamma1=3".into(),
            "controller.robust.k=[0.2]".into(),
        ],
    )
    .unwrap();
    assert_eq!(
        points[5].metrics,
        Metrics::of(&replay::<1>(&at, &s).unwrap().rows)
    );
    assert_ne!(points[0].metrics, points[5].metrics);
}
