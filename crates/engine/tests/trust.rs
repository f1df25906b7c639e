//! The trust boundary of the engine's nodes: whatever a sample from shared memory holds, the
//! period does bounded work, applies nothing unchecked, and counts and flags what it refused.
//! The same nodes run in the processes (tests/hil.rs and tests/bad_input.rs drive them over
//! real iceoryx2).

use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{
    simulate_loop, Answer, Arbiter, CommandRefusal, ControllerNode, MissSchedule, Offer, PlantNode,
    StateRefusal,
};
use fuzzyloop_samples::{
    CommandSample, SampleHeader, StateSample, STATE_FLAG_COMMAND_MISSED,
    STATE_FLAG_COMMAND_REFUSED, STATE_FLAG_DRIVE_LIMITED, STATE_FLAG_SAFE_STATE,
};

const TS_NS: u64 = 1_000_000;
const T0: u64 = 5_000_000_000;

fn command(seq: u64, u: f64) -> CommandSample<1> {
    let mut c = CommandSample::<1>::zeroed(seq);
    c.command = [u];
    c
}

fn state(seq: u64) -> StateSample<1> {
    let mut s = StateSample::<1>::zeroed(seq);
    s.t_tick_ns = T0 + seq * TS_NS;
    s.header.t_publish_ns = s.t_tick_ns;
    s
}

#[test]
fn arbiter_refuses_non_finite_and_foreign_layouts_and_applies_zero_for_a_non_finite_one() {
    let mut a = Arbiter::<1>::new(10, [5.0]);
    assert_eq!(a.offer(&command(0, 0.2), 0, u64::MAX), Offer::Accepted);
    assert_eq!(a.decide().u, [0.2]);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(
            a.offer(&command(1, bad), 1, u64::MAX),
            Offer::Refused(CommandRefusal::NonFinite)
        );
    }
    let mut foreign = command(1, 0.3);
    foreign.header = SampleHeader {
        version: 99,
        dof: 7,
        ..foreign.header
    };
    assert!(matches!(
        a.offer(&foreign, 1, u64::MAX),
        Offer::Refused(CommandRefusal::Header(_))
    ));
    // Nothing valid for period 1: a miss, flagged as refused, and — a non-finite command was
    // among them — u = 0 (the drive refuses it), not the last command held.
    let d = a.decide();
    assert_eq!(d.u, [0.0]);
    assert_eq!(
        d.flags,
        STATE_FLAG_COMMAND_MISSED | STATE_FLAG_COMMAND_REFUSED
    );
    let c = a.counters();
    assert_eq!(
        (c.refused_non_finite, c.refused_header, c.misses),
        (3, 1, 1)
    );
}

#[test]
fn arbiter_holds_the_last_command_when_only_a_foreign_layout_was_refused() {
    let mut a = Arbiter::<1>::new(10, [5.0]);
    assert_eq!(a.offer(&command(0, 0.2), 0, u64::MAX), Offer::Accepted);
    a.decide();
    let mut foreign = command(1, 0.3);
    foreign.header.version = 99;
    assert!(matches!(
        a.offer(&foreign, 1, u64::MAX),
        Offer::Refused(CommandRefusal::Header(_))
    ));
    let d = a.decide();
    assert_eq!(d.u, [0.2], "a plain miss holds the last valid command");
    assert_eq!(
        d.flags,
        STATE_FLAG_COMMAND_MISSED | STATE_FLAG_COMMAND_REFUSED
    );
}

#[test]
fn arbiter_clamps_at_the_drive_limit_and_trips_the_watchdog() {
    let mut a = Arbiter::<1>::new(3, [5.0]);
    assert_eq!(a.offer(&command(0, 1e9), 0, u64::MAX), Offer::Accepted);
    let d = a.decide();
    assert_eq!(d.u, [5.0]);
    assert_eq!(d.flags, STATE_FLAG_DRIVE_LIMITED);
    // Wrong period and late commands are not applied.
    assert_eq!(
        a.offer(&command(7, 1.0), 1, u64::MAX),
        Offer::OtherPeriod { seq: 7 }
    );
    let mut late = command(1, 1.0);
    late.header.t_publish_ns = 10;
    assert_eq!(a.offer(&late, 1, 9), Offer::Late);
    // Misses 1 and 2 hold u (clamped), the third puts the plant in the safe state.
    assert_eq!(a.decide().u, [5.0]);
    assert_eq!(a.decide().u, [5.0]);
    let d = a.decide();
    assert_eq!(d.u, [0.0]);
    assert_ne!(d.flags & STATE_FLAG_SAFE_STATE, 0);
    assert_eq!(a.counters().safe_state_entries, 1);
    // A command comes back: the safe state is left.
    assert_eq!(a.offer(&command(4, -0.1), 4, u64::MAX), Offer::Accepted);
    let d = a.decide();
    assert_eq!((d.u, d.flags), ([-0.1], 0));
    assert!(!a.in_safe_state());
}

#[test]
fn a_1e9_nm_command_neither_blows_up_the_plant_nor_its_substep_count() {
    let cfg = Config::default();
    let mut p = PlantNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
    for k in 0..2000 {
        assert_eq!(
            p.arbiter().offer(&command(k, 1e9), k, u64::MAX),
            Offer::Accepted
        );
        let applied = p.advance();
        assert_eq!(applied.u, [5.0]);
        let s = p.measure(k + 1, &applied);
        assert!(s.position[0].is_finite() && s.velocity[0].is_finite());
    }
    let m = p.model_counters();
    // The drive limit bounds the speed, so the stiffness-driven substep count stays far
    // below the 1e6 of the unguarded integrator and within timing.max_substeps.
    assert!(
        m.max_substeps <= cfg.timing.max_substeps,
        "{} substeps",
        m.max_substeps
    );
    assert_eq!(p.arbiter_counters().drive_limited, 2000);
}

fn node() -> ControllerNode<1> {
    ControllerNode::<1>::from_config(&fuzzyloop_config::ValidConfig::default()).unwrap()
}

#[test]
fn controller_refuses_a_seq_of_u64_max_without_looping() {
    let mut c = node();
    assert!(matches!(c.on_state(&state(0), T0, 0), Answer::Command(..)));
    // A sample claiming period u64::MAX (on the plant's tick, or on any other): refused at
    // once, the trajectory not advanced by a single period.
    for t_tick in [T0 + 5 * TS_NS, u64::MAX, 0] {
        let mut s = state(1);
        s.header.seq = u64::MAX;
        s.t_tick_ns = t_tick;
        assert_eq!(
            c.on_state(&s, T0 + TS_NS, 0),
            Answer::Refused(StateRefusal::OffClock { seq: u64::MAX })
        );
    }
    assert_eq!(c.core().next_k(), 1);
    assert_eq!(c.counters().off_clock_refused, 3);
    // The real next state is still answered.
    assert!(matches!(
        c.on_state(&state(1), T0 + TS_NS, 0),
        Answer::Command(..)
    ));
}

#[test]
fn controller_answers_non_finite_states_with_zero_and_refuses_stale_ones() {
    let mut c = node();
    for k in 0..3 {
        assert!(matches!(
            c.on_state(&state(k), T0 + k * TS_NS, 0),
            Answer::Command(..)
        ));
    }
    let mut s = state(3);
    s.velocity = [f64::NAN];
    match c.on_state(&s, T0 + 3 * TS_NS, 0) {
        Answer::Safe(cmd) => assert_eq!(cmd.command, [0.0]),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        c.on_state(&state(2), T0 + 4 * TS_NS, 0),
        Answer::Refused(StateRefusal::Stale {
            seq: 2,
            expected: 4
        })
    );
    // A state from the future (tick after the receive time) is not the plant's.
    assert!(matches!(
        c.on_state(&state(9), T0 + 4 * TS_NS, 0),
        Answer::Refused(StateRefusal::OffClock { seq: 9 })
    ));
    assert_eq!(c.counters().non_finite_states, 1);
    assert_eq!(c.counters().stale_refused, 1);
}

#[test]
fn controller_catch_up_is_bounded_per_state() {
    let mut cfg = Config::default();
    cfg.controller.max_catch_up = 100;
    let mut c = ControllerNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
    assert!(matches!(c.on_state(&state(0), T0, 0), Answer::Command(..)));
    // 250 periods later (a 250 ms stop): two states left unanswered while catching up, at most
    // 100 trajectory periods each, then the law runs on the plant's clock again.
    let mut answers = Vec::new();
    for k in 251..255 {
        answers.push(c.on_state(&state(k), T0 + k * TS_NS, 0));
    }
    assert!(matches!(
        answers[0],
        Answer::Refused(StateRefusal::CatchingUp { behind: 150 })
    ));
    assert!(matches!(
        answers[1],
        Answer::Refused(StateRefusal::CatchingUp { behind: 51 })
    ));
    assert!(matches!(answers[2], Answer::Command(..)));
    assert!(matches!(answers[3], Answer::Command(..)));
    assert_eq!(c.core().next_k(), 255);
    assert_eq!(c.counters().catching_up, 2);
}

#[test]
fn a_lossless_loop_has_no_misses_and_reproduces_the_paper_run() {
    let run = simulate_loop::<1>(
        &fuzzyloop_config::ValidConfig::default(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    assert_eq!(run.rows.len(), 10_000);
    assert!(run.rows.iter().all(|r| r.command.is_some()));
    assert_eq!(run.arbiter.misses, 0);
    assert_eq!(run.arbiter.drive_limited, 0);
    // paper.md §6: RMS after 2 s ≈ 2–3e-3 rad (tests/paper.rs checks every figure).
    let rms = run.summary.rms_error_after_2s.unwrap();
    assert!((2e-3..3e-3).contains(&rms), "{rms}");
}

/// Two senders at once on the command stream (iceoryx2 admits one; this is the arbiter's own
/// line behind that): the plant binds to the first valid command, refuses the other sender
/// (counted, flagged FOREIGN_COMMAND), is not rebound by a stray sample, and binds a new
/// sender only after the safe state and only with a command that passes every check.
#[test]
fn arbiter_binds_one_sender_and_a_stray_sample_binds_nothing() {
    use fuzzyloop_samples::{SenderId, STATE_FLAG_FOREIGN_COMMAND};
    let (a, b) = (SenderId(11), SenderId(22));
    let mut arb = Arbiter::<1>::new(3, [5.0]);
    // A stray sample (wrong header) from b while unbound binds nothing.
    let mut stray = command(0, 0.1);
    stray.header.version = 99;
    assert!(matches!(
        arb.offer_from(&stray, b, 0, u64::MAX),
        Offer::Refused(CommandRefusal::Header(_))
    ));
    assert_eq!(arb.bound_sender(), None);
    assert_eq!(
        arb.offer_from(&command(0, 0.2), a, 0, u64::MAX),
        Offer::Accepted
    );
    assert_eq!(arb.bound_sender(), Some(a));
    assert_eq!(arb.decide().u, [0.2]);
    // b while a is alive: refused, counted, flagged; a's command still applies.
    assert_eq!(
        arb.offer_from(&command(1, 4.0), b, 1, u64::MAX),
        Offer::Refused(CommandRefusal::ForeignSender(b))
    );
    assert_eq!(
        arb.offer_from(&command(1, 0.3), a, 1, u64::MAX),
        Offer::Accepted
    );
    let d = arb.decide();
    assert_eq!(d.u, [0.3]);
    assert_ne!(d.flags & STATE_FLAG_FOREIGN_COMMAND, 0);
    assert_eq!(arb.counters().refused_sender, 1);
    // a falls silent: 3 misses into the safe state.
    for _ in 0..3 {
        arb.decide();
    }
    assert!(arb.in_safe_state());
    // In the safe state a stray sample from b still binds nothing…
    assert!(matches!(
        arb.offer_from(&stray, b, 5, u64::MAX),
        Offer::Refused(CommandRefusal::Header(_))
    ));
    assert_eq!(arb.bound_sender(), Some(a));
    // …a valid command from b does: the restarted controller.
    assert_eq!(
        arb.offer_from(&command(5, 0.4), b, 5, u64::MAX),
        Offer::Accepted
    );
    assert_eq!(arb.bound_sender(), Some(b));
    assert_eq!(arb.counters().controller_binds, 2);
    assert_eq!(arb.decide().u, [0.4]);
    // And now a is the stranger.
    assert_eq!(
        arb.offer_from(&command(6, 0.5), a, 6, u64::MAX),
        Offer::Refused(CommandRefusal::ForeignSender(a))
    );
}

/// Two state senders: the controller binds to the first plant, refuses another while it is
/// alive, and a stray sample after the silence resets nothing; a valid one is a new plant run.
#[test]
fn controller_binds_one_plant_and_a_stray_sample_resets_nothing() {
    use fuzzyloop_samples::SenderId;
    let (p1, p2) = (SenderId(1), SenderId(2));
    let mut c = node();
    for k in 0..5 {
        let s = state(k);
        assert!(matches!(
            c.on_state_from(&s, p1, s.t_tick_ns, 0),
            Answer::Command(..)
        ));
    }
    // p2 within the silence window: refused.
    let s = state(5);
    assert!(matches!(
        c.on_state_from(&s, p2, s.t_tick_ns, 0),
        Answer::Refused(StateRefusal::Foreign { .. })
    ));
    assert_eq!(c.counters().foreign_refused, 1);
    // Long after p1's last sample, a stray sample from p2 (another layout) resets nothing.
    let late = T0 + 10_000 * TS_NS;
    let mut stray = state(0);
    stray.header.dof = 7;
    assert!(matches!(
        c.on_state_from(&stray, p2, late, 0),
        Answer::Refused(StateRefusal::Header(_))
    ));
    assert_eq!(c.counters().plant_restarts, 0);
    assert_eq!(c.core().next_k(), 5, "the old run's trajectory is kept");
    // A valid state of a new plant run from p2: a fresh controller.
    let mut s = state(0);
    s.t_tick_ns = late;
    s.header.t_publish_ns = late;
    assert!(matches!(
        c.on_state_from(&s, p2, late, 0),
        Answer::Command(..)
    ));
    assert_eq!(c.counters().plant_restarts, 1);
    assert_eq!(c.core().next_k(), 1);
}
