//! Which ticks the plant slept for (issue 25, item 4): a tick already past when the previous
//! period is done runs at once, without a sleep, and is reported overdue (and flagged in its
//! state); a tick reached in the previous period's event wait (no command came) was slept
//! for, and that wait's return is its wake-up.

use fuzzyloop_config::Config;
use fuzzyloop_engine::{PlantLink, PlantNode};
use fuzzyloop_samples::{CommandSample, SenderId, StateSample, STATE_FLAG_TICK_OVERDUE};

const PERIOD: u64 = 1_000_000;

/// A virtual clock whose controller answers after `delay` (never with `None`); counts the
/// absolute sleeps and keeps the published states' flags.
struct Link {
    now: u64,
    delay: Option<u64>,
    pending: Option<(u64, CommandSample<1>)>,
    sleeps: u32,
    flags: Vec<u32>,
}

impl PlantLink<1> for Link {
    type Error = core::convert::Infallible;
    fn now_ns(&mut self) -> u64 {
        self.now
    }
    fn sleep_until_ns(&mut self, t: u64) {
        self.sleeps += 1;
        self.now = self.now.max(t);
    }
    fn publish_state(&mut self, s: &StateSample<1>, _wake: bool) -> Result<(), Self::Error> {
        self.flags.push(s.flags);
        self.pending = self.delay.map(|d| {
            let mut c = CommandSample::<1>::zeroed(s.header.seq);
            c.t_state_publish_ns = s.header.t_publish_ns;
            (self.now + d, c)
        });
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
        self.now = match self.pending {
            Some((at, _)) => at.min(self.now + timeout),
            None => self.now + timeout,
        };
    }
}

fn plant() -> PlantNode<1> {
    PlantNode::<1>::from_config(&Config::default().validated().unwrap()).unwrap()
}

#[test]
fn a_tick_already_past_runs_without_a_sleep_and_is_overdue() {
    let mut p = plant();
    let t0 = 10 * PERIOD;
    let mut link = Link {
        now: 0,
        delay: Some(50_000),
        pending: None,
        sleeps: 0,
        flags: vec![],
    };
    let r0 = p.period(0, t0, PERIOD, &mut link, &|| false).unwrap();
    assert!(!r0.overdue && r0.response_ns.is_some(), "{r0:?}");
    assert_eq!((link.sleeps, r0.t_wake), (1, t0));
    // A 3.2 ms stall after period 0: ticks 1…3 are past.
    link.now = t0 + 3 * PERIOD + 200_000;
    let r1 = p
        .period(1, t0 + PERIOD, PERIOD, &mut link, &|| false)
        .unwrap();
    assert!(r1.overdue, "{r1:?}");
    assert_eq!(link.sleeps, 1, "no sleep for a tick already past");
    assert_eq!(
        r1.t_wake,
        t0 + 3 * PERIOD + 200_000,
        "when it began the period"
    );
    assert_ne!(link.flags[1] & STATE_FLAG_TICK_OVERDUE, 0);
    assert_eq!(link.flags[0] & STATE_FLAG_TICK_OVERDUE, 0);
}

#[test]
fn a_tick_reached_in_the_wait_for_a_command_that_never_came_was_slept_for() {
    let mut p = plant();
    let t0 = 10 * PERIOD;
    let mut link = Link {
        now: 0,
        delay: None,
        pending: None,
        sleeps: 0,
        flags: vec![],
    };
    // The event wait ends at the deadline (on this clock exactly at t_1).
    let r0 = p.period(0, t0, PERIOD, &mut link, &|| false).unwrap();
    assert!(r0.response_ns.is_none());
    assert_eq!(link.now, t0 + PERIOD);
    let r1 = p
        .period(1, t0 + PERIOD, PERIOD, &mut link, &|| false)
        .unwrap();
    assert!(!r1.overdue, "{r1:?}");
    assert_eq!(r1.t_wake, t0 + PERIOD, "its wake-up is the wait's return");
    assert_eq!(link.flags[1] & STATE_FLAG_TICK_OVERDUE, 0);
    // A period whose command came, then a stall past the next tick: that tick is overdue.
    link.delay = Some(10_000);
    let r2 = p
        .period(2, t0 + 2 * PERIOD, PERIOD, &mut link, &|| false)
        .unwrap();
    assert!(!r2.overdue && r2.response_ns.is_some(), "{r2:?}");
    link.now = t0 + 3 * PERIOD + 1;
    let r3 = p
        .period(3, t0 + 3 * PERIOD, PERIOD, &mut link, &|| false)
        .unwrap();
    assert!(r3.overdue, "{r3:?}");
}
