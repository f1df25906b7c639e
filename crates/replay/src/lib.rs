//! What-if replay of a recorded run (docs/replay.md).
//!
//! A run's log says, period by period, what the loop's timing did to it: which states the
//! controller answered and when ([`RecordedPeriod::answer`]), whether command k reached the
//! plant before t_{k+1} (x_{k+1} not flagged `COMMAND_MISSED`), which command samples the
//! plant refused. [`Schedule::from_log`] turns that into a schedule; [`replay`] runs the
//! engine's own plant and controller nodes through it — the period of `PlantNode::run`, the
//! arbiter's miss policy and safe state, the drive and the seeded sensor, all from the
//! engine, nothing re-implemented here — on a clock that ticks at the recorded ticks. With the
//! recorded config the result is the log, bit for bit ([`verify`]); with another config
//! ([`set::apply_set`]) or no misses ([`Schedule::clean_like`]) it is the what-if.
//!
//! Generic in n and over the engine's model/law dispatch: any plant model `build_plant`
//! knows and any law `ControllerNode` builds replays without a change here.

pub mod metrics;
pub mod set;
pub mod sweep;
mod verify;

pub use verify::{verify, Difference, Loss, Verdict};

use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{
    period_ns, Answer, ArbiterCounters, BuildError, ControllerCounters, ControllerNode, LogRow,
    PlantLink, PlantNode, LOOPBACK_SENDER,
};
use fuzzyloop_samples::{
    CommandSample, SenderId, StateSample, STATE_FLAG_COMMAND_MISSED, STATE_FLAG_COMMAND_REFUSED,
    STATE_FLAG_END_OF_RUN, STATE_FLAG_FOREIGN_COMMAND,
};
use std::ops::Range;

/// What the log says about period k.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RecordedPeriod {
    /// The row of period k is in the log.
    pub logged: bool,
    /// The controller answered x_k (the row has a command): when it had the state and when
    /// it published command k, as offsets from the tick t_k [ns].
    pub answer: Option<(u64, u64)>,
    /// Command k reached the plant before t_{k+1}: x_{k+1} is not flagged `COMMAND_MISSED`.
    /// None when x_{k+1} is not in the log.
    pub applied: Option<bool>,
    /// `COMMAND_REFUSED` / `FOREIGN_COMMAND` bits of x_{k+1}: command samples the plant
    /// refused while it waited for command k.
    pub refusals: u32,
}

impl RecordedPeriod {
    /// A period the log does not describe (a gap): replayed as a period without a miss.
    const UNKNOWN: Self = Self {
        logged: false,
        answer: None,
        applied: None,
        refusals: 0,
    };
}

/// The recorded schedule of a run: one [`RecordedPeriod`] per period from 0 to the last
/// logged one.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// The plant's tick of period 0 [ns] (t_k = t0 + k·Ts).
    pub t0_ns: u64,
    /// Period k at index k.
    pub periods: Vec<RecordedPeriod>,
    /// The periods the plant planned (its last state carries `END_OF_RUN`).
    pub planned_periods: u64,
}

/// Why a log gives no schedule.
#[derive(Debug, thiserror::Error)]
pub enum ScheduleError {
    /// No row at all.
    #[error("the log has no row: nothing to replay")]
    Empty,
    /// A simulator's log (no timing columns): nothing was recorded to replay.
    #[error("row of period {k} has no timing columns: this is not the log of a run (`fuzzyloop sim` writes no schedule to replay; use the run directory of `fuzzyloop run`)")]
    NoTiming {
        /// The row's k.
        k: u64,
    },
    /// k does not increase.
    #[error("the log's rows are out of order: period {k} follows period {previous}")]
    Order {
        /// The row's k.
        k: u64,
        /// The k before it.
        previous: u64,
    },
    /// A tick that does not fit t_k = t0 + k·Ts.
    #[error("row of period {k}: its tick {tick_ns} ns is not on the plant's clock")]
    OffClock {
        /// The row's k.
        k: u64,
        /// Its t_tick_ns.
        tick_ns: u64,
    },
}

impl Schedule {
    /// The schedule of a run's log (all segments, in order) for its config.
    pub fn from_log<const N: usize>(
        cfg: &ValidConfig,
        rows: &[LogRow<N>],
    ) -> Result<Self, ScheduleError> {
        let first = rows.first().ok_or(ScheduleError::Empty)?;
        let timing = |r: &LogRow<N>| r.timing.ok_or(ScheduleError::NoTiming { k: r.k });
        let pns = period_ns(cfg);
        let t0_ns = timing(first)?
            .t_tick_ns
            .checked_sub(first.k.saturating_mul(pns))
            .ok_or(ScheduleError::OffClock {
                k: first.k,
                tick_ns: timing(first)?.t_tick_ns,
            })?;
        let last = rows[rows.len() - 1].k;
        let mut periods = vec![RecordedPeriod::UNKNOWN; last as usize + 1];
        let mut previous: Option<u64> = None;
        for r in rows {
            let t = timing(r)?;
            if previous.is_some_and(|p| r.k <= p) {
                return Err(ScheduleError::Order {
                    k: r.k,
                    previous: previous.unwrap_or(0),
                });
            }
            previous = Some(r.k);
            let tick = t0_ns + r.k * pns;
            if t.t_tick_ns != tick {
                return Err(ScheduleError::OffClock {
                    k: r.k,
                    tick_ns: t.t_tick_ns,
                });
            }
            let p = &mut periods[r.k as usize];
            p.logged = true;
            p.answer = r.command.map(|_| {
                let recv = t.t_ctrl_recv_ns.unwrap_or(tick).saturating_sub(tick);
                let publish = t.t_cmd_pub_ns.unwrap_or(tick).saturating_sub(tick);
                (recv, publish)
            });
            if r.k > 0 {
                let before = &mut periods[r.k as usize - 1];
                before.applied = Some(t.plant_flags & STATE_FLAG_COMMAND_MISSED == 0);
                before.refusals =
                    t.plant_flags & (STATE_FLAG_COMMAND_REFUSED | STATE_FLAG_FOREIGN_COMMAND);
            }
        }
        let ended = rows[rows.len() - 1]
            .timing
            .is_some_and(|t| t.plant_flags & STATE_FLAG_END_OF_RUN != 0);
        // A log that ends without END_OF_RUN lost its tail: the plant planned more.
        let planned_periods = if ended {
            last + 1
        } else {
            cfg.periods().max(last + 2)
        };
        Ok(Self {
            t0_ns,
            periods,
            planned_periods,
        })
    }

    /// The same periods and clock without a miss, a refusal or a late answer: every state
    /// answered at its tick, every command applied (`--no-misses`).
    pub fn clean_like(&self) -> Self {
        let clean = RecordedPeriod {
            logged: true,
            answer: Some((0, 0)),
            applied: Some(true),
            refusals: 0,
        };
        Self {
            t0_ns: self.t0_ns,
            periods: vec![clean; self.periods.len()],
            planned_periods: self.periods.len() as u64,
        }
    }

    /// Periods replayed (0 … last logged).
    pub fn len(&self) -> usize {
        self.periods.len()
    }

    /// True without periods (never, for a schedule of a log).
    pub fn is_empty(&self) -> bool {
        self.periods.is_empty()
    }

    /// Periods missing from the log, as ranges.
    pub fn gaps(&self) -> Vec<Range<u64>> {
        let mut out: Vec<Range<u64>> = Vec::new();
        for (k, p) in self.periods.iter().enumerate() {
            let k = k as u64;
            if p.logged {
                continue;
            }
            match out.last_mut() {
                Some(r) if r.end == k => r.end = k + 1,
                _ => out.push(k..k + 1),
            }
        }
        out
    }

    /// Periods whose command reached the plant but not the log (the logger lost it).
    pub fn lost_commands(&self) -> Vec<u64> {
        (0..self.periods.len() as u64)
            .filter(|&k| {
                let p = &self.periods[k as usize];
                p.logged && p.answer.is_none() && p.applied == Some(true)
            })
            .collect()
    }

    /// Recorded misses: the periods k whose command did not reach the plant in time.
    pub fn misses(&self) -> Vec<u64> {
        (0..self.periods.len() as u64)
            .filter(|&k| self.periods[k as usize].applied == Some(false))
            .collect()
    }

    fn period(&self, k: u64) -> RecordedPeriod {
        self.periods
            .get(k as usize)
            .copied()
            .unwrap_or(RecordedPeriod::UNKNOWN)
    }
}

/// The end of the schedule (the replay's [`PlantLink`] error).
#[derive(Debug)]
pub struct EndOfSchedule;

/// The sender a refused foreign command sample is replayed from.
const FOREIGN: SenderId = SenderId(u128::MAX);

/// The recorded schedule as the plant's link: publishing x_k runs the controller node on it
/// when the log says it answered x_k (at the recorded receive time), and hands the plant the
/// refused samples and the command of period k as the log says they came.
struct ReplayLink<'a, const N: usize> {
    controller: &'a mut ControllerNode<N>,
    schedule: &'a Schedule,
    period: f64,
    now: u64,
    /// Samples to hand over, in order (refused ones first, then the command).
    queue: [Option<(CommandSample<N>, SenderId)>; 2],
    rows: Vec<LogRow<N>>,
}

impl<const N: usize> PlantLink<N> for ReplayLink<'_, N> {
    type Error = EndOfSchedule;

    fn now_ns(&mut self) -> u64 {
        self.now
    }

    fn sleep_until_ns(&mut self, t_ns: u64) {
        self.now = self.now.max(t_ns);
    }

    fn publish_state(&mut self, s: &StateSample<N>, _wake: bool) -> Result<(), Self::Error> {
        let k = s.header.seq;
        let p = self.schedule.period(k);
        let tick = s.t_tick_ns;
        // Answered: as logged; a period the log does not show (a gap), or whose command the
        // plant applied but the logger lost, as answered at its tick.
        let answer = match p.answer {
            Some(a) => Some(a),
            None if !p.logged || p.applied == Some(true) => Some((0, 0)),
            None => None,
        };
        let command = answer.and_then(|(recv, publish)| {
            match self
                .controller
                .on_state_from(s, LOOPBACK_SENDER, tick + recv, 0)
            {
                Answer::Command(c) | Answer::Safe(c) => Some(c),
                Answer::Refused(_) => None,
            }
            .map(|mut c| {
                c.header.t_publish_ns = tick + publish;
                c
            })
        });
        self.rows.push(
            LogRow::from_samples(self.period, s, command.as_ref()).with_timing(s, command.as_ref()),
        );
        self.queue = [None, None];
        if p.refusals != 0 {
            // A sample the arbiter refuses for its header (from a foreign sender when the log
            // says FOREIGN_COMMAND): the same refusal flags, no effect on u.
            let mut bad = CommandSample::<N>::zeroed(k);
            bad.header.version = bad.header.version.wrapping_add(1);
            let from = if p.refusals & STATE_FLAG_FOREIGN_COMMAND != 0 {
                FOREIGN
            } else {
                LOOPBACK_SENDER
            };
            self.queue[0] = Some((bad, from));
        }
        if p.applied != Some(false) {
            self.queue[1] = command.map(|c| (c, LOOPBACK_SENDER));
        }
        Ok(())
    }

    fn try_receive_command(&mut self) -> Result<Option<(CommandSample<N>, SenderId)>, Self::Error> {
        Ok(self.queue.iter_mut().find_map(Option::take))
    }

    fn wait_command(&mut self, timeout_ns: u64) {
        self.now += timeout_ns;
    }

    fn relax(&mut self) {
        self.now += 1_000;
    }
}

/// A replayed run: one row per period of the schedule, in the log's format (timing columns
/// on the replay's clock; the flags and applied u are the plant node's own).
#[derive(Debug, Clone)]
pub struct ReplayRun<const N: usize> {
    /// Period k at index k.
    pub rows: Vec<LogRow<N>>,
    /// The plant's arbiter counters.
    pub arbiter: ArbiterCounters,
    /// The controller's counters.
    pub controller: ControllerCounters,
}

/// Run the engine's plant and controller nodes, built from `cfg`, through `schedule`.
pub fn replay<const N: usize>(
    cfg: &ValidConfig,
    schedule: &Schedule,
) -> Result<ReplayRun<N>, BuildError> {
    let mut controller = ControllerNode::<N>::from_config(cfg)?;
    let mut plant = PlantNode::<N>::from_config(cfg)?;
    let last = schedule.len().saturating_sub(1) as u64;
    let mut link = ReplayLink {
        controller: &mut controller,
        schedule,
        // The rows' t = k·Ts in f64 seconds, as the logger computes it.
        period: cfg.timing.period.as_secs_f64(),
        now: schedule.t0_ns,
        queue: [None, None],
        rows: Vec::with_capacity(schedule.len()),
    };
    // The run ends with EndOfSchedule after the last period (or with END_OF_RUN there).
    let _ = plant.run(
        &mut link,
        schedule.t0_ns,
        period_ns(cfg),
        schedule.planned_periods,
        &|| false,
        |r, _| {
            if r.k >= last {
                Err(EndOfSchedule)
            } else {
                Ok(())
            }
        },
    );
    let rows = core::mem::take(&mut link.rows);
    Ok(ReplayRun {
        rows,
        arbiter: *plant.arbiter_counters(),
        controller: *controller.counters(),
    })
}
