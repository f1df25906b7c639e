//! The spin strategy runs the same period as the event wait: with the offline loop (commands
//! arrive at once) a run is row-for-row identical, and a lost command — for which the plant
//! polls its whole window, then waits — gives the same misses and safe-state policy.

use fuzzyloop_config::{Config, LawKind, WaitMode};
use fuzzyloop_engine::{simulate_loop, MissSchedule, PlantLink, PlantNode, WaitStrategy};
use fuzzyloop_samples::{CommandSample, SenderId, StateSample};
use std::time::Duration;

fn run(wait: WaitMode, schedule: &MissSchedule) -> fuzzyloop_engine::LoopRun<1> {
    let mut cfg = Config::default();
    cfg.timing.duration = Duration::from_secs(2);
    cfg.rt.wait = wait;
    // Spinning needs a CPU of its own (explicit, whatever the default placement).
    cfg.rt.controller_cpu = 1;
    simulate_loop::<1>(&cfg.clone().validated().unwrap(), LawKind::Robust, schedule)
        .expect("paper config builds")
}

#[test]
fn spin_and_event_give_the_same_run() {
    for schedule in [MissSchedule::none(), MissSchedule::stall(500, 20)] {
        let (e, s) = (
            run(WaitMode::Event, &schedule),
            run(WaitMode::Spin, &schedule),
        );
        assert_eq!(e.rows.len(), s.rows.len());
        for (a, b) in e.rows.iter().zip(&s.rows) {
            assert_eq!(a.state.q, b.state.q, "k = {}", a.k);
            assert_eq!(
                a.command.map(|c| c.u),
                b.command.map(|c| c.u),
                "k = {}",
                a.k
            );
        }
        assert_eq!(e.arbiter.misses, s.arbiter.misses);
        assert_eq!(e.arbiter.safe_state_entries, s.arbiter.safe_state_entries);
    }
    assert_eq!(
        run(WaitMode::Spin, &MissSchedule::stall(500, 20))
            .arbiter
            .misses,
        20
    );
}

/// A link on a virtual clock whose command arrives `delay` after the state; records whether
/// and when the plant woke the controller's event wait.
struct Link {
    now: u64,
    delay: u64,
    pending: Option<(u64, CommandSample<1>)>,
    woke_with_publish: Vec<bool>,
    late_wakes: Vec<u64>,
    waits: u32,
}

impl Link {
    fn at(now: u64, delay: u64) -> Self {
        Self {
            now,
            delay,
            pending: None,
            woke_with_publish: vec![],
            late_wakes: vec![],
            waits: 0,
        }
    }
}

impl PlantLink<1> for Link {
    type Error = core::convert::Infallible;
    fn now_ns(&mut self) -> u64 {
        self.now
    }
    fn sleep_until_ns(&mut self, t: u64) {
        self.now = self.now.max(t);
    }
    fn publish_state(&mut self, s: &StateSample<1>, wake: bool) -> Result<(), Self::Error> {
        self.woke_with_publish.push(wake);
        let mut c = CommandSample::<1>::zeroed(s.header.seq);
        c.t_state_publish_ns = s.header.t_publish_ns;
        self.pending = Some((self.now + self.delay, c));
        Ok(())
    }
    fn wake_controller(&mut self) -> Result<(), Self::Error> {
        self.late_wakes.push(self.now);
        Ok(())
    }
    fn try_receive_command(&mut self) -> Result<Option<(CommandSample<1>, SenderId)>, Self::Error> {
        match self.pending {
            Some((at, mut c)) if at <= self.now => {
                self.pending = None;
                c.header.t_publish_ns = self.now;
                Ok(Some((c, SenderId(7))))
            }
            _ => Ok(None),
        }
    }
    fn wait_command(&mut self, timeout: u64) {
        self.waits += 1;
        self.now = match self.pending {
            Some((at, _)) => at.min(self.now + timeout),
            None => self.now + timeout,
        };
    }
    fn relax(&mut self) {
        self.now += 500;
    }
}

/// The plant's half of the spin strategy: a command within the window is taken by polling
/// (no event wait, no wake-up of the controller); one that comes later makes the plant wake
/// the controller once, at the end of its window, and then wait on the event.
#[test]
fn plant_polls_its_window_and_wakes_the_controller_only_when_needed() {
    let mut cfg = Config::default();
    cfg.rt.wait = WaitMode::Spin;
    cfg.rt.controller_cpu = 1;
    cfg.rt.spin_window = Duration::from_micros(100);
    cfg.rt.spin_lead = Duration::from_micros(20);
    let t0 = 1_000_000_000;
    for (delay, hit) in [(10_000u64, true), (300_000, false)] {
        let mut plant = PlantNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
        assert_eq!(
            plant.wait_strategy(),
            WaitStrategy {
                spin_ns: 100_000,
                lead_ns: 20_000
            }
        );
        let mut link = Link::at(0, delay);
        let r = plant
            .period(0, t0, 1_000_000, &mut link, &|| false)
            .unwrap();
        assert_eq!(
            link.woke_with_publish,
            [false],
            "published at the tick: controller polling"
        );
        assert_eq!(r.spin_hit, hit, "{r:?}");
        assert!(r.response_ns.is_some());
        if hit {
            assert!((10_000..=10_500).contains(&r.spin_ns), "{r:?}");
            assert_eq!((link.waits, link.late_wakes.len()), (0, 0));
        } else {
            assert_eq!(r.spin_ns, 100_000);
            assert_eq!(link.late_wakes, [t0 + 100_000]);
            assert_eq!(link.waits, 1);
        }
    }
    // Published after the controller's window closed (t0 - 20 us + 100 us; a late plant
    // wake-up): wake it at once, with the state.
    let mut plant = PlantNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
    let mut link = Link::at(t0 + 90_000, 10_000);
    let r = plant
        .period(0, t0, 1_000_000, &mut link, &|| false)
        .unwrap();
    assert_eq!(link.woke_with_publish, [true]);
    assert!(r.spin_hit && link.late_wakes.is_empty(), "{r:?}");
}

/// The spin strategy's warm-up (`ControllerNode::rehearse`, run while the controller waits
/// `rt.spin_lead` for x_k) changes no answer: a node that rehearses the next period before
/// every state answers bit for bit as one that does not, for every law, through a missed
/// state, a non-finite one and a flag that freezes the adaptation.
#[test]
fn the_controllers_warm_up_changes_no_answer() {
    use fuzzyloop_engine::{Answer, ControllerNode};
    use fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED;
    const TS_NS: u64 = 1_000_000;
    for law in [LawKind::Robust, LawKind::Baseline, LawKind::Pid] {
        let mut cfg = Config::default();
        cfg.controller.law = law;
        let cfg = cfg.validated().unwrap();
        let mut plain = ControllerNode::<1>::from_config(&cfg).unwrap();
        let mut warmed = plain.clone();
        let mut last: Option<StateSample<1>> = None;
        let mut answered = 0;
        for k in 0..3000u64 {
            if k == 1200 {
                // A state the plant lost: the next one is two periods on.
                continue;
            }
            let mut s = StateSample::<1>::zeroed(k);
            s.t_tick_ns = 7_000_000_000 + k * TS_NS;
            s.header.t_publish_ns = s.t_tick_ns + 20_000;
            let t = k as f64 * 1e-3;
            s.position = [0.3 * (2.0 * t).sin() + 0.01 * (37.0 * t).cos()];
            s.velocity = [0.6 * (2.0 * t).cos()];
            if k == 2000 {
                s.position = [f64::NAN];
            }
            if k % 700 == 5 {
                s.flags |= STATE_FLAG_COMMAND_MISSED;
            }
            let t_recv = s.header.t_publish_ns + 2_000;
            if let Some(l) = &last {
                warmed.rehearse(l);
            }
            let (a, b) = (
                plain.on_state(&s, t_recv, 0),
                warmed.on_state(&s, t_recv, 0),
            );
            assert_eq!(a, b, "{law:?} k = {k}");
            if matches!(a, Answer::Command(..)) {
                answered += 1;
                last = Some(s);
            }
        }
        assert!(answered > 2900, "{law:?}: {answered}");
        assert_eq!(plain.counters(), warmed.counters(), "{law:?}");
    }
}
