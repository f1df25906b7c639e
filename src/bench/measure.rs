//! The loop's side of a round: its figures accumulated over the rounds, and round 1's response
//! time series with the deadline misses by cause, read from the run's log.

use super::hist::{new_hist, percentiles, ratio};
use super::load::{start_load, Load};
use super::results::{Floors, HandOver, LoopLatency, LoopTotals, LoopVariant, RoundLoop, Sides};
use crate::bench_ipc::{hand_over, Mode, Pacing, Placement};
use anyhow::{Context, Result};
use fuzzyloop_config::{CpuDmaLatency, WaitMode};
use fuzzyloop_engine::{read_run_log, DofVisitor};
use fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED;
use hdrhistogram::Histogram;
use std::path::Path;

/// Round 1's response time series and deadline misses from the run's log, for its n.
pub(super) struct ResponseSeries<'a> {
    /// The run directory (all its log segments).
    pub(super) run_dir: &'a Path,
    /// Where the misses are marked [us].
    pub(super) period_us: f64,
}

/// (t, command published − state published [us]), and the misses by cause (see
/// [`MissMarks`]).
pub(super) type Series2 = (Vec<(f64, f64)>, MissMarks);

/// Deadline misses of the time series by what the log shows of their cause.
#[derive(Clone, Default)]
pub(super) struct MissMarks {
    /// The plant woke half a period or more after its tick at the miss or the period after
    /// (a stall of the plant: its own overrun, preemption or the hypervisor), drawn at that
    /// lateness [us].
    pub(super) plant_late: Vec<(f64, f64)>,
    /// The command came after the deadline, drawn at its response [us].
    pub(super) command_late: Vec<(f64, f64)>,
    /// No command at all for that period, drawn at one period.
    pub(super) no_command: Vec<(f64, f64)>,
}

impl MissMarks {
    pub(super) fn len(&self) -> usize {
        self.plant_late.len() + self.command_late.len() + self.no_command.len()
    }
}

impl DofVisitor for ResponseSeries<'_> {
    type Output = Result<Series2>;
    fn visit<const N: usize>(self) -> Result<Series2> {
        let (mut series, mut misses) = (Vec::new(), MissMarks::default());
        let rows = read_run_log::<N>(self.run_dir)?;
        let late_us = |i: usize| {
            rows.get(i)
                .and_then(|r| r.timing)
                .map(|t| t.t_wake_ns.saturating_sub(t.t_tick_ns) as f64 / 1000.0)
                .unwrap_or(0.0)
        };
        for (i, r) in rows.iter().enumerate() {
            let Some(t) = &r.timing else { continue };
            let response = t
                .t_cmd_pub_ns
                .map(|cp| cp.saturating_sub(t.t_state_pub_ns) as f64 / 1000.0);
            if let Some(v) = response {
                series.push((r.t, v));
            }
            if t.plant_flags & STATE_FLAG_COMMAND_MISSED != 0 {
                let late = late_us(i).max(late_us(i + 1));
                if late >= self.period_us / 2.0 {
                    misses.plant_late.push((r.t, late));
                } else if let Some(v) = response {
                    misses.command_late.push((r.t, v.max(self.period_us)));
                } else {
                    misses.no_command.push((r.t, self.period_us));
                }
            }
        }
        Ok((series, misses))
    }
}

/// Round trips per hand-over kind and round: about 0.5 s of event round trips (each followed
/// by 200 µs of sleep), enough for a p99 of 20 samples.
pub(super) const FLOOR_ITERATIONS: u64 = 2000;

/// The hand-over kinds measured for the floors, with the wait strategy each belongs to.
const FLOOR_KINDS: [(Mode, WaitMode); 4] = [
    (Mode::Busy, WaitMode::Spin),
    (Mode::Event, WaitMode::Event),
    (Mode::Paced, WaitMode::Spin),
    (Mode::PacedEvent, WaitMode::Event),
];

/// The hand-over floors of one condition over the rounds (busy, event, and each paced as the
/// loop: [`FLOOR_KINDS`]).
pub(super) struct FloorAcc {
    one_way: [Histogram<u64>; 4],
    round_trip: [Histogram<u64>; 4],
    qos_not_held: bool,
    warnings: Vec<String>,
}

impl FloorAcc {
    pub(super) fn new() -> Self {
        Self {
            one_way: std::array::from_fn(|_| new_hist()),
            round_trip: std::array::from_fn(|_| new_hist()),
            qos_not_held: false,
            warnings: Vec::new(),
        }
    }

    /// One round: the kinds the bench's wait strategies use (busy and busy paced for spin,
    /// event and event paced for event)
    /// under the condition's PM QoS (held here, as the loop's processes hold it) and load,
    /// placed as the loop's plant and controller. Only those: a busy hand-over between two
    /// SCHED_FIFO threads on one CPU never completes (the spinning side keeps the CPU the other
    /// needs), and a config with plant and controller on one CPU runs only event waits.
    pub(super) fn measure(
        &mut self,
        qos: CpuDmaLatency,
        load: Load,
        placement: Placement,
        pacing: Pacing,
        waits: &[WaitMode],
    ) -> Result<()> {
        let _load = start_load(load, 5.0)?;
        let _hold = match qos.us().map(fuzzyloop_rt::CpuDmaLatencyHold::new) {
            Some(Err(e)) => {
                self.qos_not_held = true;
                self.note(format!(
                    "cannot hold cpu_dma_latency {qos} for the floors: {e}"
                ));
                None
            }
            hold => hold.and_then(Result::ok),
        };
        for (i, (mode, wait)) in FLOOR_KINDS.into_iter().enumerate() {
            if !waits.contains(&wait) {
                continue;
            }
            let (ow, rtt, warnings) = hand_over(mode, FLOOR_ITERATIONS, placement, pacing)?;
            self.one_way[i]
                .add(ow.inner())
                .context("merging the one-way hand-over")?;
            self.round_trip[i]
                .add(rtt.inner())
                .context("merging the round trip")?;
            for w in warnings {
                self.note(w);
            }
        }
        Ok(())
    }

    fn note(&mut self, w: String) {
        if !self.warnings.contains(&w) {
            eprintln!("warning: {w}");
            self.warnings.push(w);
        }
    }

    pub(super) fn floors(&self) -> Floors {
        let h = |i: usize| HandOver {
            one_way_ns: percentiles(&self.one_way[i]),
            round_trip_ns: percentiles(&self.round_trip[i]),
        };
        Floors {
            iterations_per_round: FLOOR_ITERATIONS,
            busy: h(0),
            event: h(1),
            busy_paced: h(2),
            event_paced: h(3),
            qos_not_held: self.qos_not_held,
            warnings: self.warnings.clone(),
        }
    }
}

/// One loop variant's accumulators over the rounds.
pub(super) struct LoopAcc {
    pub(super) wait: WaitMode,
    pub(super) h: Vec<Histogram<u64>>,
    pub(super) ctrl_compute: Histogram<u64>,
    pub(super) timer_wakeup: Histogram<u64>,
    pub(super) ticks: u64,
    pub(super) misses: u64,
    pub(super) safe_entries: u64,
    pub(super) states_pub: u64,
    pub(super) states_logged: u64,
    pub(super) states_lost: u64,
    pub(super) overdue_ticks: u64,
    pub(super) cpu: Sides,
    pub(super) spin: Sides,
    pub(super) qos_not_held: bool,
    pub(super) rounds: Vec<RoundLoop>,
    /// Round 1's response series and miss markers.
    pub(super) series: Series2,
}

pub(super) const LOOP_HISTOGRAMS: [&str; 4] =
    ["wakeup", "response", "plant_compute", "period_interval"];

impl LoopAcc {
    pub(super) fn new(wait: WaitMode) -> Self {
        Self {
            wait,
            h: LOOP_HISTOGRAMS.iter().map(|_| new_hist()).collect(),
            ctrl_compute: new_hist(),
            timer_wakeup: new_hist(),
            ticks: 0,
            misses: 0,
            safe_entries: 0,
            states_pub: 0,
            states_logged: 0,
            states_lost: 0,
            overdue_ticks: 0,
            cpu: Sides::default(),
            spin: Sides::default(),
            qos_not_held: false,
            rounds: Vec::new(),
            series: Default::default(),
        }
    }

    pub(super) fn variant(&self, rounds: u32) -> LoopVariant {
        let n = rounds.max(1) as f64;
        let mean = |s: Sides| Sides {
            plant: s.plant / n,
            controller: s.controller / n,
        };
        LoopVariant {
            wait: self.wait,
            qos_not_held: self.qos_not_held,
            totals: LoopTotals {
                ticks: self.ticks,
                deadline_misses: self.misses,
                comparable_misses: self.misses,
                miss_ratio: ratio(self.misses, self.ticks).unwrap_or(0.0),
                safe_state_entries: self.safe_entries,
                states_published: self.states_pub,
                states_logged: self.states_logged,
                states_lost: self.states_lost,
                overdue_ticks: self.overdue_ticks,
                cpu_fraction: mean(self.cpu),
                spin_cpu_fraction: mean(self.spin),
                latency_ns: LoopLatency {
                    wakeup: percentiles(&self.h[0]),
                    response: percentiles(&self.h[1]),
                    plant_compute: percentiles(&self.h[2]),
                    period_interval: percentiles(&self.h[3]),
                    controller_compute: percentiles(&self.ctrl_compute),
                    controller_timer_wakeup: percentiles(&self.timer_wakeup),
                },
            },
            per_round: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{LoopAcc, MissMarks};
    use fuzzyloop_config::WaitMode;

    #[test]
    fn a_variant_sums_counts_and_averages_cpu_over_the_rounds() {
        let mut acc = LoopAcc::new(WaitMode::Spin);
        acc.ticks = 4000;
        acc.misses = 10;
        acc.cpu.plant = 0.5 + 0.7;
        acc.spin.controller = 0.2 + 0.4;
        acc.h[0].record_n(20_000, 4000).unwrap();
        let v = acc.variant(2);
        assert_eq!(v.wait, WaitMode::Spin);
        assert_eq!(v.totals.deadline_misses, 10);
        assert_eq!(v.totals.comparable_misses, 10);
        assert_eq!(v.totals.miss_ratio, 10.0 / 4000.0);
        assert!((v.totals.cpu_fraction.plant - 0.6).abs() < 1e-12);
        assert!((v.totals.spin_cpu_fraction.controller - 0.3).abs() < 1e-12);
        assert_eq!(v.totals.latency_ns.wakeup.count, 4000);
        assert_eq!(v.totals.latency_ns.response.count, 0);
        assert!(v.per_round.is_empty());
        // No ticks: a ratio of 0, not NaN.
        assert_eq!(
            LoopAcc::new(WaitMode::Event).variant(0).totals.miss_ratio,
            0.0
        );
    }

    #[test]
    fn misses_count_over_all_causes() {
        let m = MissMarks {
            plant_late: vec![(0.1, 900.0)],
            command_late: vec![(0.2, 1000.0), (0.3, 1200.0)],
            no_command: vec![(0.4, 1000.0)],
        };
        assert_eq!(m.len(), 4);
        assert_eq!(MissMarks::default().len(), 0);
    }
}
