//! `run --controller external` / `--plant external`: the user's process takes one role of the
//! loop (docs/interop.md "Writing a controller", "Writing a plant"). `run` starts the other
//! roles, and fuzzyloop's side binds to and checks the user's process exactly as it does its
//! own peer (the plant's `Arbiter`, the controller's `ControllerNode`). The user's process
//! writes no summary, so its side of the report is derived here from what the logger
//! recorded of its samples — and what cannot be known of a foreign process (its real-time
//! settings, allocations, CPU) is reported as not measured, never as 0.

use anyhow::Result;
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{read_run_log, with_dof, DofVisitor, LogRow};
use fuzzyloop_rt::LatencyHistogram;
use fuzzyloop_samples::{
    STATE_FLAG_COMMAND_MISSED, STATE_FLAG_COMMAND_REFUSED, STATE_FLAG_DRIVE_LIMITED,
    STATE_FLAG_END_OF_RUN, STATE_FLAG_FOREIGN_COMMAND, STATE_FLAG_PLANT_FAULT,
    STATE_FLAG_SAFE_STATE, STATE_FLAG_SUBSTEP_BUDGET, STATE_FLAG_TICK_OVERDUE,
};
use fuzzyloop_services::summary::{ControllerSummary, PlantSummary};
use std::path::Path;

/// The role the user's process takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum External {
    /// The user's controller; `run` starts plant + logger.
    Controller,
    /// The user's plant; `run` starts controller + logger.
    Plant,
}

impl External {
    /// "controller" | "plant": the role's name in files and messages.
    pub fn role(self) -> &'static str {
        match self {
            Self::Controller => "controller",
            Self::Plant => "plant",
        }
    }
}

/// Why an external side's figure is missing from the report.
pub const NOT_MEASURED: &str = "not measured (external process)";

struct FromLog<'a> {
    run_dir: &'a Path,
    cfg: &'a ValidConfig,
    external: External,
}

/// The summary of the external side, from the log.
pub enum Derived {
    /// Of an external controller.
    Controller(Box<ControllerSummary>),
    /// Of an external plant.
    Plant(Box<PlantSummary>),
}

impl DofVisitor for FromLog<'_> {
    type Output = Result<Derived>;
    fn visit<const N: usize>(self) -> Result<Derived> {
        let rows = read_run_log::<N>(self.run_dir)?;
        Ok(match self.external {
            External::Controller => {
                Derived::Controller(Box::new(controller_from_rows(&rows, self.cfg)))
            }
            External::Plant => Derived::Plant(Box::new(plant_from_rows(&rows, self.cfg))),
        })
    }
}

/// The external side's summary, derived from the run's log (all segments).
pub fn derive(run_dir: &Path, cfg: &ValidConfig, external: External) -> Result<Derived> {
    with_dof(
        cfg.dof(),
        FromLog {
            run_dir,
            cfg,
            external,
        },
    )
    .map_err(anyhow::Error::from)?
}

/// An external controller as its commands in the log show it: what it answered and how fast
/// (its `compute_ns`, and state published → its `t_receive_ns`). The plant's figures (misses,
/// refusals, response at the plant) come from the plant's own summary.
pub fn controller_from_rows<const N: usize>(
    rows: &[LogRow<N>],
    cfg: &ValidConfig,
) -> ControllerSummary {
    let mut compute = LatencyHistogram::new();
    let mut wake = LatencyHistogram::new();
    let mut answered = 0u64;
    for r in rows {
        let (Some(_), Some(t)) = (&r.command, &r.timing) else {
            continue;
        };
        answered += 1;
        if let Some(c) = t.ctrl_compute_ns {
            compute.record(c as i64);
        }
        if let Some(recv) = t.t_ctrl_recv_ns {
            wake.record(recv.saturating_sub(t.t_state_pub_ns) as i64);
        }
    }
    ControllerSummary {
        role: "controller".into(),
        instance: cfg.ipc.instance.clone(),
        build: "external".into(),
        dof: N,
        law: "external".into(),
        states_received: answered,
        commands_published: answered,
        answered,
        latency_ns: fuzzyloop_services::summary::ControllerLatency {
            compute: compute.percentiles(),
            state_to_wake: wake.percentiles(),
            timer_wakeup: LatencyHistogram::new().percentiles(),
        },
        ..ControllerSummary::default()
    }
}

/// An external plant as its states in the log show it: periods, the flags it set (misses, safe
/// state, refusals, drive limit), its wake-up (t_wake − t_tick it stamped) and the response
/// (command published − state published: the plant's own view of when the command arrived is
/// not on the wire).
pub fn plant_from_rows<const N: usize>(rows: &[LogRow<N>], cfg: &ValidConfig) -> PlantSummary {
    let mut s = PlantSummary {
        role: "plant".into(),
        instance: cfg.ipc.instance.clone(),
        build: "external".into(),
        dof: N,
        planned_ticks: cfg.periods(),
        period_ns: fuzzyloop_engine::period_ns(cfg),
        ..PlantSummary::default()
    };
    let mut wakeup = LatencyHistogram::new();
    let mut response = LatencyHistogram::new();
    let (mut run, mut in_safe) = (0u64, false);
    let mut ended = false;
    for r in rows {
        s.ticks += 1;
        s.states_published = s.states_published.max(r.k + 1);
        let Some(t) = &r.timing else { continue };
        let f = t.plant_flags;
        let has = |bit: u32| f & bit != 0;
        if has(STATE_FLAG_COMMAND_MISSED) {
            s.deadline_misses += 1;
            run += 1;
            s.max_consecutive_misses = s.max_consecutive_misses.max(run);
        } else {
            run = 0;
        }
        if has(STATE_FLAG_SAFE_STATE) {
            s.safe_state_periods += 1;
            if !in_safe {
                s.safe_state_entries += 1;
            }
        }
        in_safe = has(STATE_FLAG_SAFE_STATE);
        s.refused_header_commands +=
            u64::from(has(STATE_FLAG_COMMAND_REFUSED) && !has(STATE_FLAG_FOREIGN_COMMAND));
        s.refused_sender_commands += u64::from(has(STATE_FLAG_FOREIGN_COMMAND));
        s.drive_limited_periods += u64::from(has(STATE_FLAG_DRIVE_LIMITED));
        s.substep_budget_periods += u64::from(has(STATE_FLAG_SUBSTEP_BUDGET));
        s.plant_faults += u64::from(has(STATE_FLAG_PLANT_FAULT));
        ended |= has(STATE_FLAG_END_OF_RUN);
        if has(STATE_FLAG_TICK_OVERDUE) {
            s.overdue_ticks += 1;
        } else {
            wakeup.record(t.t_wake_ns.saturating_sub(t.t_tick_ns) as i64);
        }
        if let Some(c) = t.t_cmd_pub_ns {
            response.record(c.saturating_sub(t.t_state_pub_ns) as i64);
        }
    }
    s.terminated_early = !ended || s.ticks < s.planned_ticks;
    s.latency_ns.wakeup = wakeup.percentiles();
    s.latency_ns.response = response.percentiles();
    if let Some(last) = rows.last() {
        s.final_position = last.state.q.to_vec();
        s.final_velocity = last.state.qdot.to_vec();
    }
    s
}
