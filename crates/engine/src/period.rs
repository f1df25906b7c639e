//! The order of one plant period, written once (architecture.md "One period"):
//!
//! 1. sleep to the absolute tick t_k;
//! 2. offer every command that came in since the wait ended (a command for k−1 that was
//!    published before t_k still counts), let the arbiter decide u, advance x_{k−1} → x_k;
//! 3. publish the state sample x_k (which wakes the controller);
//! 4. wait for command k until t_{k+1}, offering every sample that arrives.
//!
//! The plant process runs it over iceoryx2, the offline simulator over [`crate::Loopback`].

use crate::plant::{Applied, Offer, PlantNode};
use fuzzyloop_samples::{CommandSample, SenderId, StateSample, STATE_FLAG_END_OF_RUN};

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
    /// Publish x_k and wake the controller.
    fn publish_state(&mut self, s: &StateSample<N>) -> Result<(), Self::Error>;
    /// The next received command sample and its publisher, if any (any sender, any content:
    /// the arbiter checks both).
    fn try_receive_command(&mut self) -> Result<Option<(CommandSample<N>, SenderId)>, Self::Error>;
    /// Block until a command may have arrived or `timeout_ns` passed.
    fn wait_command(&mut self, timeout_ns: u64);
}

/// Timing of one period, for histograms and status (all ns, CLOCK_MONOTONIC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeriodReport {
    /// k.
    pub k: u64,
    /// Scheduled tick t_k.
    pub t_tick: u64,
    /// When the plant woke for it.
    pub t_wake: u64,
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
        link.sleep_until_ns(t_tick);
        let t_wake = link.now_ns();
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
        s.t_tick_ns = t_tick;
        s.t_wake_ns = t_wake;
        let t_publish = link.now_ns();
        s.compute_ns = t_publish.saturating_sub(t_wake);
        s.header.t_publish_ns = t_publish;
        link.publish_state(&s)?;

        let deadline = t_tick + period_ns;
        let mut response_ns = None;
        'wait: loop {
            while let Some((c, from)) = link.try_receive_command()? {
                if self.arbiter().offer_from(&c, from, k, deadline) == Offer::Accepted {
                    response_ns = Some(link.now_ns().saturating_sub(t_publish));
                    break 'wait;
                }
            }
            let now = link.now_ns();
            if now >= deadline || (end_of_run && stop()) {
                break;
            }
            link.wait_command(deadline - now);
        }
        Ok(PeriodReport {
            k,
            t_tick,
            t_wake,
            t_publish,
            response_ns,
            late_response_ns,
            flags: s.flags,
            end_of_run,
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
