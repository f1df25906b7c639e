//! How each side of the loop waits for the other (docs/latency.md): the wait strategy of
//! `rt.wait`, written once for the plant (inside [`crate::PlantNode::period`]) and the
//! controller ([`WaitStrategy::wait_for_state`]).
//!
//! - **Event**: sleep on the iceoryx2 event. No CPU while waiting; every hand-over pays an OS
//!   wake-up (tens of µs on a VM whose idle CPUs halt).
//! - **Spin**: poll for at most `rt.spin_window`, then fall back to the event wait. The plant
//!   polls right after publishing x_k; the controller sleeps on the absolute clock until
//!   `rt.spin_lead` before t_{k+1} (it knows t_k from the samples) and polls from there. The
//!   window is bounded (≤ half the period, `fuzzyloop_config::bounds::SPIN_FRACTION`) so that a
//!   spinning SCHED_FIFO thread leaves its CPU to the kernel's threads every period.

use fuzzyloop_config::{ValidConfig, WaitMode};

/// The wait strategy of one side, from `rt.wait`, `rt.spin_window`, `rt.spin_lead`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WaitStrategy {
    /// Longest poll before the event wait [ns]; 0 = event wait only.
    pub spin_ns: u64,
    /// Controller: how long before the next tick it starts polling [ns].
    pub lead_ns: u64,
}

impl WaitStrategy {
    /// Event waits only.
    pub const EVENT: Self = Self {
        spin_ns: 0,
        lead_ns: 0,
    };

    /// From a validated config.
    pub fn from_config(cfg: &ValidConfig) -> Self {
        match cfg.rt.wait {
            WaitMode::Event => Self::EVENT,
            WaitMode::Spin => Self {
                spin_ns: crate::span_ns(cfg.rt.spin_window),
                lead_ns: crate::span_ns(cfg.rt.spin_lead),
            },
        }
    }

    /// True when this side polls before it sleeps on the event.
    pub fn spins(&self) -> bool {
        self.spin_ns > 0
    }

    /// The controller's wait for the next state: with the spin strategy and a known next tick
    /// `next_tick_ns`, sleep until `lead_ns` before it, then poll `link` for at most `spin_ns`;
    /// then (or with the event strategy) one event wait of at most `timeout_ns`. Returns what
    /// the wait cost.
    pub fn wait_for_state<L: StateWait>(
        &self,
        link: &mut L,
        next_tick_ns: Option<u64>,
        timeout_ns: u64,
    ) -> WaitOutcome {
        let mut out = WaitOutcome::default();
        if let (true, Some(tick)) = (self.spins(), next_tick_ns) {
            let wake_at = tick.saturating_sub(self.lead_ns);
            if link.now_ns() < wake_at {
                link.sleep_until_ns(wake_at);
                out.timer_wakeup_ns = Some(link.now_ns().saturating_sub(wake_at));
                link.before_poll();
            }
            let start = link.now_ns();
            let end = start + self.spin_ns;
            loop {
                if link.state_ready() {
                    out.spin_ns = link.now_ns().saturating_sub(start);
                    out.spin_hit = true;
                    return out;
                }
                let now = link.now_ns();
                if now >= end {
                    out.spin_ns = now - start;
                    break;
                }
                link.relax();
            }
        }
        if !link.state_ready() {
            link.wait_state_event(timeout_ns);
        }
        out
    }
}

/// What the controller's wait needs from its transport and clock. Called from the loop: no
/// allocation, no blocking beyond what is asked.
pub trait StateWait {
    /// Now [ns].
    fn now_ns(&mut self) -> u64;
    /// Sleep until the absolute time `t_ns`.
    fn sleep_until_ns(&mut self, t_ns: u64);
    /// A state sample is waiting (without taking it).
    fn state_ready(&mut self) -> bool;
    /// Block until a state may have arrived or `timeout_ns` passed.
    fn wait_state_event(&mut self, timeout_ns: u64);
    /// One step of a poll loop (a CPU pause hint).
    fn relax(&mut self) {
        core::hint::spin_loop();
    }
    /// The spin strategy's sleep ended `lead_ns` before the state is due: get ready for it
    /// (loan the command's sample, warm the period's code) while there is time. Bounded work,
    /// no blocking.
    fn before_poll(&mut self) {}
}

/// The cost of one wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WaitOutcome {
    /// Time spent polling [ns].
    pub spin_ns: u64,
    /// The sample arrived while polling (no event wait needed).
    pub spin_hit: bool,
    /// Lateness of the absolute sleep before the poll, if there was one [ns].
    pub timer_wakeup_ns: Option<u64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A virtual clock; the state arrives at `arrives`.
    struct Fake {
        now: u64,
        arrives: u64,
        slept_to: Option<u64>,
        event_waits: u32,
        /// `now` at each before_poll call.
        readied: Vec<u64>,
    }
    impl StateWait for Fake {
        fn now_ns(&mut self) -> u64 {
            self.now
        }
        fn sleep_until_ns(&mut self, t: u64) {
            self.slept_to = Some(t);
            self.now = self.now.max(t) + 3_000;
        }
        fn state_ready(&mut self) -> bool {
            self.now >= self.arrives
        }
        fn wait_state_event(&mut self, timeout: u64) {
            self.event_waits += 1;
            self.now = self.arrives.min(self.now + timeout);
        }
        fn relax(&mut self) {
            self.now += 100;
        }
        fn before_poll(&mut self) {
            self.readied.push(self.now);
        }
    }

    const SPIN: WaitStrategy = WaitStrategy {
        spin_ns: 50_000,
        lead_ns: 20_000,
    };

    #[test]
    fn spin_sleeps_to_the_lead_then_polls_until_the_state() {
        let mut f = Fake {
            now: 0,
            arrives: 1_010_000,
            slept_to: None,
            event_waits: 0,
            readied: Vec::new(),
        };
        let out = SPIN.wait_for_state(&mut f, Some(1_000_000), 50_000_000);
        assert_eq!(f.slept_to, Some(980_000));
        assert_eq!(out.timer_wakeup_ns, Some(3_000));
        // Readied once, right after the sleep, before the first poll.
        assert_eq!(f.readied, [983_000]);
        assert!(out.spin_hit);
        assert_eq!(f.event_waits, 0);
        // Polled from 983 µs to 1010 µs.
        assert!((26_000..=28_000).contains(&out.spin_ns), "{out:?}");
    }

    #[test]
    fn spin_is_bounded_then_falls_back_to_the_event() {
        let mut f = Fake {
            now: 0,
            arrives: 2_000_000,
            slept_to: None,
            event_waits: 0,
            readied: Vec::new(),
        };
        let out = SPIN.wait_for_state(&mut f, Some(1_000_000), 50_000_000);
        assert!(!out.spin_hit);
        assert!((50_000..=50_200).contains(&out.spin_ns), "{out:?}");
        assert_eq!(f.event_waits, 1);
        assert_eq!(f.now, 2_000_000);
    }

    #[test]
    fn event_strategy_and_unknown_tick_never_spin() {
        for (w, tick) in [(WaitStrategy::EVENT, Some(1_000_000)), (SPIN, None)] {
            let mut f = Fake {
                now: 0,
                arrives: 500_000,
                slept_to: None,
                event_waits: 0,
                readied: Vec::new(),
            };
            let out = w.wait_for_state(&mut f, tick, 50_000_000);
            assert_eq!(out, WaitOutcome::default());
            assert_eq!((f.slept_to, f.event_waits), (None, 1));
            assert!(f.readied.is_empty());
        }
    }

    #[test]
    fn from_config() {
        let mut cfg = fuzzyloop_config::Config::default();
        assert_eq!(
            WaitStrategy::from_config(&cfg.clone().validated().unwrap()),
            WaitStrategy::EVENT
        );
        cfg.rt.wait = WaitMode::Spin;
        // Spinning needs a CPU of its own (explicit, whatever the default placement).
        cfg.rt.controller_cpu = 1;
        assert_eq!(
            WaitStrategy::from_config(&cfg.clone().validated().unwrap()),
            WaitStrategy {
                spin_ns: 100_000,
                lead_ns: 20_000
            }
        );
    }
}
