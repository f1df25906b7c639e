//! The offline loop: the plant node and the controller node joined by a direct hand-over on a
//! virtual clock, running the same period code as the processes. A [`MissSchedule`] drops
//! commands on the way (a stalled controller, a lossy link) so that stall experiments need no
//! copy of the miss policy.

use crate::controller::{Answer, ControllerNode};
use crate::log::LogRow;
use crate::period::PlantLink;
use fuzzyloop_samples::{CommandSample, SenderId, StateSample};

/// Which periods' commands never reach the plant.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MissSchedule {
    /// Half-open ranges of period indices k whose command k is lost.
    pub lost: Vec<core::ops::Range<u64>>,
}

impl MissSchedule {
    /// Nothing lost.
    pub fn none() -> Self {
        Self::default()
    }

    /// Commands k ∈ [start, start + len) lost.
    pub fn stall(start: u64, len: u64) -> Self {
        Self {
            lost: core::iter::once(start..start + len).collect(),
        }
    }

    /// True when command k is lost.
    pub fn loses(&self, k: u64) -> bool {
        self.lost.iter().any(|r| r.contains(&k))
    }
}

/// Virtual time of the first tick [ns] (any positive value: the plant's clock is relative).
pub const VIRTUAL_T0_NS: u64 = 1_000_000_000;

/// The publisher id of the loopback's controller (and plant): one sender per stream, as over
/// iceoryx2.
pub const LOOPBACK_SENDER: SenderId = SenderId(1);

/// The direct hand-over: publishing a state runs the controller node on it at once.
pub struct Loopback<'a, const N: usize> {
    controller: &'a mut ControllerNode<N>,
    schedule: &'a MissSchedule,
    period: f64,
    now: u64,
    inbox: Option<CommandSample<N>>,
    /// One row per period, as the logger would join them (a lost command is not logged).
    pub rows: Vec<LogRow<N>>,
}

impl<'a, const N: usize> Loopback<'a, N> {
    /// A hand-over to `controller` losing the commands `schedule` names.
    pub fn new(
        controller: &'a mut ControllerNode<N>,
        schedule: &'a MissSchedule,
        period: f64,
        capacity: usize,
    ) -> Self {
        Self {
            controller,
            schedule,
            period,
            now: VIRTUAL_T0_NS,
            inbox: None,
            rows: Vec::with_capacity(capacity),
        }
    }

    /// The controller node (for inspection).
    pub fn controller(&self) -> &ControllerNode<N> {
        self.controller
    }
}

impl<const N: usize> PlantLink<N> for Loopback<'_, N> {
    type Error = core::convert::Infallible;

    fn now_ns(&mut self) -> u64 {
        self.now
    }

    fn sleep_until_ns(&mut self, t_ns: u64) {
        self.now = self.now.max(t_ns);
    }

    fn publish_state(&mut self, s: &StateSample<N>, _wake: bool) -> Result<(), Self::Error> {
        let command = match self
            .controller
            .on_state_from(s, LOOPBACK_SENDER, self.now, 0)
        {
            Answer::Command(c) | Answer::Safe(c) => Some(c),
            Answer::Refused(_) => None,
        }
        .map(|mut c| {
            c.header.t_publish_ns = self.now;
            c
        })
        .filter(|c| !self.schedule.loses(c.header.seq));
        self.rows
            .push(LogRow::from_samples(self.period, s, command.as_ref()));
        self.inbox = command;
        Ok(())
    }

    fn try_receive_command(&mut self) -> Result<Option<(CommandSample<N>, SenderId)>, Self::Error> {
        Ok(self.inbox.take().map(|c| (c, LOOPBACK_SENDER)))
    }

    fn wait_command(&mut self, timeout_ns: u64) {
        // Nothing else can arrive: the period ends.
        self.now += timeout_ns;
    }

    fn relax(&mut self) {
        // The virtual clock must move, or a poll for a lost command would never end.
        self.now += 1_000;
    }
}
