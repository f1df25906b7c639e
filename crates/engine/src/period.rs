//! The order of one plant period, written once (architecture.md "One period"):
//!
//! 1. sleep to the absolute tick t_k — unless t_k has already passed (a stall made the plant
//!    late): the period then runs at once and is reported overdue, not as a wake-up;
//! 2. offer every command that came in since the wait ended (a command for k−1 that was
//!    published before t_k still counts), let the arbiter decide u, advance x_{k−1} → x_k;
//! 3. publish the state sample x_k (which wakes the controller);
//! 4. wait for command k until t_{k+1}, offering every sample that arrives: with the spin
//!    strategy ([`crate::WaitStrategy`]) first by polling for at most `rt.spin_window`, then
//!    on the event.
//!
//! The plant process runs it over iceoryx2, the offline simulator over [`crate::Loopback`].

use crate::plant::{Applied, Offer, PlantNode};
use fuzzyloop_samples::{
    CommandSample, SenderId, StateSample, STATE_FLAG_END_OF_RUN, STATE_FLAG_TICK_OVERDUE,
};

/// Event wake-ups one period may take without a valid command before the plant stops
/// waiting on the event and sleeps to the deadline (issue 24, item 1: a foreign notifier in a
/// loop kept a FIFO 80 plant at 90 % CPU). The controller's own wake-ups are one per command:
/// a period with more than this many and none valid is a flood, whoever sends it.
pub const MAX_WAKEUPS_PER_PERIOD: u32 = 16;

/// What the plant period needs from its transport and clock (iceoryx2 ports and
/// CLOCK_MONOTONIC in the process; a direct hand-over and a virtual clock in sim). Every
/// method is called from the real-time loop: implementations must not allocate or block
/// beyond what is asked.
pub trait PlantLink<const N: usize> {
    /// Transport error.
    type Error;
    /// Now [ns].
    fn now_ns(&mut self) -> u64;
    /// Sleep until the absolute time `t_ns`.
    fn sleep_until_ns(&mut self, t_ns: u64);
    /// Publish x_k; wake the controller's event wait if `wake` (else [`wake_controller`]
    /// follows when needed).
    ///
    /// [`wake_controller`]: PlantLink::wake_controller
    fn publish_state(&mut self, s: &StateSample<N>, wake: bool) -> Result<(), Self::Error>;
    /// Wake the controller's event wait (a state was published with `wake = false`).
    fn wake_controller(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
    /// The next received command sample and its publisher, if any (any sender, any content:
    /// the arbiter checks both).
    fn try_receive_command(&mut self) -> Result<Option<(CommandSample<N>, SenderId)>, Self::Error>;
    /// Block until a command may have arrived or `timeout_ns` passed.
    fn wait_command(&mut self, timeout_ns: u64);
    /// One step of the spin strategy's poll loop (a CPU pause hint; a virtual clock advances).
    fn relax(&mut self) {
        core::hint::spin_loop();
    }
    /// A command was taken by polling: consume its pending wake-up (without blocking) so the
    /// next event wait does not return for it.
    fn consume_wakeups(&mut self) {}
}

/// Timing of one period, for histograms and status (all ns, CLOCK_MONOTONIC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeriodReport {
    /// k.
    pub k: u64,
    /// Scheduled tick t_k.
    pub t_tick: u64,
    /// When the plant woke for it (with `overdue`: when it began it, without sleeping).
    pub t_wake: u64,
    /// t_k had passed before the plant went to sleep for it (the previous period ended late,
    /// after a stall): it ran without sleeping, so `t_wake − t_tick` is how far behind it
    /// was, not a wake-up latency. Wake-up histograms leave such ticks out and count them
    /// apart, as cyclictest skips the cycles it overslept (docs/latency.md).
    pub overdue: bool,
    /// When x_k was published.
    pub t_publish: u64,
    /// State published → command k accepted, if it came in before t_{k+1}.
    pub response_ns: Option<u64>,
    /// Command k−1 accepted after the wait for it had ended (before t_k): its response,
    /// measured from its state's publication to this wake-up.
    pub late_response_ns: Option<u64>,
    /// STATE_FLAG_* bits of x_k.
    pub flags: u32,
    /// x_k carried END_OF_RUN: the run ends after this period.
    pub end_of_run: bool,
    /// Time spent polling for command k (spin strategy) [ns].
    pub spin_ns: u64,
    /// Command k was accepted while polling.
    pub spin_hit: bool,
    /// Event waits that returned in this period.
    pub wakeups: u32,
    /// The period hit [`MAX_WAKEUPS_PER_PERIOD`] and slept to its deadline.
    pub wakeups_bounded: bool,
}

impl<const N: usize> PlantNode<N> {
    /// Period k with tick `t_tick` (steps 1–4 above). `stop` is polled while waiting (an
    /// atomic load in the process).
    pub fn period<L: PlantLink<N>>(
        &mut self,
        k: u64,
        t_tick: u64,
        period_ns: u64,
        link: &mut L,
        stop: &impl Fn() -> bool,
    ) -> Result<PeriodReport, L::Error> {
        // Was the plant asleep at t_k? Either it sleeps for it now, or the previous period's
        // last wait (no command came) blocked until its deadline, which is t_k, and woke
        // then. Otherwise t_k passed while it ran (a stall): this period runs at once, and
        // t_wake − t_tick is the backlog, not a wake-up latency.
        let t_before = link.now_ns();
        let slept_into = self.woke_at_deadline.take();
        let (t_wake, overdue) = if t_before < t_tick {
            link.sleep_until_ns(t_tick);
            (link.now_ns(), false)
        } else if let Some(woke) = slept_into {
            (woke, false)
        } else {
            (t_before, true)
        };
        let mut late_response_ns = None;
        let applied = if k > 0 {
            while let Some((c, from)) = link.try_receive_command()? {
                if self.arbiter().offer_from(&c, from, k - 1, t_tick) == Offer::Accepted {
                    late_response_ns = Some(t_wake.saturating_sub(c.t_state_publish_ns));
                }
            }
            self.advance()
        } else {
            Applied {
                u: [0.0; N],
                flags: 0,
            }
        };
        let mut s = self.measure(k, &applied);
        // The last period: planned, or asked for by a signal. Decided once, here, so that the
        // run ends exactly after the state that says so (a signal arriving later costs one
        // more period instead of ending the run without the flag).
        let end_of_run = k + 1 >= self.planned_periods || stop();
        if end_of_run {
            s.flags |= STATE_FLAG_END_OF_RUN;
        }
        if overdue {
            s.flags |= STATE_FLAG_TICK_OVERDUE;
        }
        s.t_tick_ns = t_tick;
        s.t_wake_ns = t_wake;
        let t_publish = link.now_ns();
        s.compute_ns = t_publish.saturating_sub(t_wake);
        s.header.t_publish_ns = t_publish;
        let deadline = t_tick + period_ns;
        // Poll until here (spin strategy), then sleep on the event.
        let spin_end = deadline.min(t_publish + self.wait.spin_ns);
        // Spin strategy: while the controller's own poll window (from spin_lead before t_k)
        // is open it is polling, or still in its timed sleep, and needs no wake-up: the
        // event's system call stays off the hand-over. If no command comes within our own
        // window, the controller is in its event wait after all: wake it then.
        let mut wake_pending = self.wait.spins()
            && t_publish < t_tick.saturating_sub(self.wait.lead_ns) + self.wait.spin_ns;
        link.publish_state(&s, !wake_pending)?;

        let mut response_ns = None;
        let mut spin_hit = false;
        let (mut wakeups, mut wakeups_bounded) = (0u32, false);
        let mut now;
        // The last step of the loop was a blocking wait (its return is the next `now`).
        let mut blocked = false;
        'wait: loop {
            while let Some((c, from)) = link.try_receive_command()? {
                if self.arbiter().offer_from(&c, from, k, deadline) == Offer::Accepted {
                    now = link.now_ns();
                    response_ns = Some(now.saturating_sub(t_publish));
                    spin_hit = now < spin_end;
                    break 'wait;
                }
            }
            now = link.now_ns();
            if now >= deadline || (end_of_run && stop()) {
                if blocked && now >= deadline {
                    self.woke_at_deadline = Some(now);
                }
                break;
            }
            blocked = now >= spin_end;
            if !blocked {
                link.relax();
            } else {
                if wake_pending {
                    wake_pending = false;
                    link.wake_controller()?;
                }
                if wakeups >= MAX_WAKEUPS_PER_PERIOD {
                    // Flooded: no more event waits this period. A command that comes in
                    // meanwhile is taken at the deadline (the loop's first check above).
                    wakeups_bounded = true;
                    link.sleep_until_ns(deadline);
                } else {
                    wakeups += 1;
                    link.wait_command(deadline - now);
                }
            }
        }
        let spin_ns = now.min(spin_end).saturating_sub(t_publish);
        if spin_hit {
            link.consume_wakeups();
        }
        Ok(PeriodReport {
            k,
            t_tick,
            t_wake,
            overdue,
            t_publish,
            response_ns,
            late_response_ns,
            flags: s.flags,
            end_of_run,
            spin_ns,
            spin_hit,
            wakeups,
            wakeups_bounded,
        })
    }

    /// Periods 0 … `periods` − 1 from the tick `t0`, until `stop()`; `on_period` sees every
    /// period's report (histograms, status, watchdog: it must not allocate; an error ends
    /// the run). Returns the number of periods run.
    pub fn run<L: PlantLink<N>>(
        &mut self,
        link: &mut L,
        t0: u64,
        period_ns: u64,
        periods: u64,
        stop: &impl Fn() -> bool,
        mut on_period: impl FnMut(&PeriodReport, &PlantNode<N>) -> Result<(), L::Error>,
    ) -> Result<u64, L::Error> {
        self.planned_periods = periods;
        self.woke_at_deadline = None;
        let mut k = 0;
        while k < periods {
            let r = self.period(k, t0 + k * period_ns, period_ns, link, stop)?;
            on_period(&r, self)?;
            k += 1;
            if r.end_of_run {
                break;
            }
        }
        Ok(k)
    }
}
