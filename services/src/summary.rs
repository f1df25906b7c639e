//! The typed summaries each service writes to `<run-dir>/<role>.json` when it stops, read
//! back by `fuzzyloop run`'s report, `bench jitter` and the tests. One struct per role is the
//! schema; serde keeps the writer and every reader in step.

use anyhow::{Context, Result};
use fuzzyloop_rt::{Percentiles, RtReport};
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Latencies measured by the plant [ns].
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PlantLatency {
    /// Tick wake-up: actual wake − scheduled t_k.
    pub wakeup: Percentiles,
    /// Response latency: state published → command accepted at the plant.
    pub response: Percentiles,
    /// Plant compute per period (arbitrate + integrate + build the sample).
    pub plant_compute: Percentiles,
    /// Interval between consecutive wake-ups.
    pub period_interval: Percentiles,
}

/// `plant.json`.
/// The termination signal a process received and its sender (siginfo), if one came.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct EndedBy {
    /// Signal number.
    pub signal: i32,
    /// SIGTERM, SIGINT.
    pub signal_name: String,
    /// The sender's pid (None: sent by the kernel, e.g. a terminal).
    pub sender_pid: Option<i32>,
    /// The sender's real uid.
    pub sender_uid: Option<u32>,
    /// The sender's command line when it was read (the sender may have exited).
    pub sender_command: Option<String>,
}

impl std::fmt::Display for EndedBy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.signal_name)?;
        match self.sender_pid {
            Some(pid) => {
                write!(f, " from pid {pid}")?;
                if let Some(uid) = self.sender_uid {
                    write!(f, " (uid {uid})")?;
                }
                if let Some(c) = &self.sender_command {
                    write!(f, " `{c}`")?;
                }
                Ok(())
            }
            None => write!(f, " from the kernel (no sender pid)"),
        }
    }
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PlantSummary {
    /// Always "plant".
    pub role: String,
    /// Instance name.
    pub instance: String,
    /// Build id of this process.
    pub build: String,
    /// n of the loop.
    pub dof: usize,
    /// Periods run.
    pub ticks: u64,
    /// Periods planned (u64::MAX with --forever).
    pub planned_ticks: u64,
    /// Stopped by a signal before the planned end.
    pub terminated_early: bool,
    /// The termination signal and its sender, if one came.
    #[serde(default)]
    pub ended_by: Option<EndedBy>,
    /// Periods whose event wake-ups reached `MAX_WAKEUPS_PER_PERIOD` without a valid command
    /// (a flood of notifications): the plant slept to the deadline instead.
    #[serde(default)]
    pub wakeup_flood_periods: u64,
    /// State samples published.
    pub states_published: u64,
    /// Periods without a valid command (deadline misses).
    pub deadline_misses: u64,
    /// Longest run of consecutive misses.
    pub max_consecutive_misses: u64,
    /// Watchdog trips into the safe state (u = 0).
    pub safe_state_entries: u64,
    /// Periods spent in the safe state.
    pub safe_state_periods: u64,
    /// Commands for the awaited period published after its deadline.
    pub late_commands: u64,
    /// Command samples for another period (duplicates, stale, from the future).
    pub other_period_commands: u64,
    /// Command samples refused for their header (layout, version, n).
    pub refused_header_commands: u64,
    /// Command samples refused for a NaN or infinite value.
    pub refused_non_finite_commands: u64,
    /// Command samples refused for their publisher (not the controller the plant is bound to).
    pub refused_sender_commands: u64,
    /// Controllers the plant bound itself to (1 = the first one only; each further one is a
    /// controller that took over after the safe state, e.g. a restarted one).
    pub controller_binds: u64,
    /// Periods the drive clamped u at plant.drive_limit.
    pub drive_limited_periods: u64,
    /// Periods whose integration hit timing.max_substeps.
    pub substep_budget_periods: u64,
    /// Periods the model could not advance (state kept).
    pub plant_faults: u64,
    /// Most RK4 substeps one period took.
    pub max_substeps_used: u32,
    /// System-allocator calls in the loop body (must be 0).
    pub loop_allocations: u64,
    /// Blocks served by the pre-allocated pool in the loop body.
    pub loop_pool_allocations: u64,
    /// Wall time of the loop [s].
    #[serde(with = "fuzzyloop_engine::nonfinite")]
    pub wall_time_s: f64,
    /// Ts [ns].
    pub period_ns: u64,
    /// CPU time of the process [s].
    #[serde(default)]
    #[serde(with = "fuzzyloop_engine::nonfinite")]
    pub cpu_time_s: f64,
    /// Periods the plant's own code (period + bookkeeping) ran past the deadline.
    #[serde(default)]
    pub self_overrun: Overrun,
    /// Ticks that had passed while the plant still ran (a stall), so it ran them at once
    /// without sleeping: not in `latency_ns.wakeup` (its count + this = ticks), as cyclictest
    /// skips the cycles it overslept. Absent in summaries of builds before the field (0).
    #[serde(default)]
    pub overdue_ticks: u64,
    /// How it waited for commands, and what the spinning cost.
    #[serde(default)]
    pub wait: WaitSummary,
    /// Real-time settings in force.
    pub rt: RtReport,
    /// Latencies.
    pub latency_ns: PlantLatency,
    /// q at the end [rad].
    #[serde(with = "fuzzyloop_engine::nonfinite::vec")]
    pub final_position: Vec<f64>,
    /// q̇ at the end [rad/s].
    #[serde(with = "fuzzyloop_engine::nonfinite::vec")]
    pub final_velocity: Vec<f64>,
}

/// Latencies measured by the controller [ns].
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ControllerLatency {
    /// State in hand → command published.
    pub compute: Percentiles,
    /// State published → controller awake with it.
    pub state_to_wake: Percentiles,
    /// Spin strategy: lateness of the absolute sleep that ends `rt.spin_lead` before each
    /// tick (the controller CPU's timer wake-up, as cyclictest measures it).
    #[serde(default)]
    pub timer_wakeup: Percentiles,
}

/// The plant still busy with period k at t_{k+1}: its own time past the deadline, as opposed
/// to a late wake-up (asleep while the OS or the hypervisor ran something else).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct Overrun {
    /// Periods that ended after their deadline.
    pub periods: u64,
    /// The longest such overrun [ns].
    pub max_ns: u64,
    /// Its period k.
    pub max_at_period: u64,
}

/// A side's wait strategy and its cost (`rt.wait`, docs/latency.md).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct WaitSummary {
    /// "event" or "spin".
    pub strategy: String,
    /// Longest poll per wait [ns] (0 for event waits).
    pub spin_window_ns: u64,
    /// Time spent polling, all waits [ns].
    pub spin_ns_total: u64,
    /// spin_ns_total / wall time: the CPU share the polling took.
    #[serde(with = "fuzzyloop_engine::nonfinite")]
    pub spin_cpu_fraction: f64,
    /// Waits that found the sample while polling.
    pub spin_hits: u64,
    /// Waits that polled their whole window and fell back to the event.
    pub spin_fallbacks: u64,
}

impl WaitSummary {
    /// Build from counters over `wall_s` seconds.
    pub fn new(
        strategy: fuzzyloop_engine::WaitStrategy,
        spin_ns_total: u64,
        hits: u64,
        fallbacks: u64,
        wall_s: f64,
    ) -> Self {
        Self {
            strategy: if strategy.spins() { "spin" } else { "event" }.into(),
            spin_window_ns: strategy.spin_ns,
            spin_ns_total,
            spin_cpu_fraction: spin_ns_total as f64 * 1e-9 / wall_s.max(1e-9),
            spin_hits: hits,
            spin_fallbacks: fallbacks,
        }
    }
}

/// `controller.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ControllerSummary {
    /// Always "controller".
    pub role: String,
    /// Instance name.
    pub instance: String,
    /// Build id of this process.
    pub build: String,
    /// n of the loop.
    pub dof: usize,
    /// robust | baseline.
    pub law: String,
    /// State samples taken from the subscriber (including skipped ones).
    pub states_received: u64,
    /// Older states dropped unread because a newer one was there.
    pub states_skipped: u64,
    /// Commands published.
    pub commands_published: u64,
    /// States answered by the law.
    pub answered: u64,
    /// Non-finite states answered with u = 0.
    pub non_finite_states: u64,
    /// States without a velocity while configured to use the measured one, answered with
    /// u = 0.
    #[serde(default)]
    pub no_velocity_states: u64,
    /// States refused for their header.
    pub refused_header: u64,
    /// States refused as stale (period already answered).
    pub refused_stale: u64,
    /// States refused as off the plant's clock.
    pub refused_off_clock: u64,
    /// States left unanswered while catching up (controller.max_catch_up per state).
    pub catching_up: u64,
    /// Trajectory periods advanced without a state.
    pub caught_up_periods: u64,
    /// Restarts of the plant seen (the controller restarted with them).
    pub plant_restarts: u64,
    /// States refused for their publisher (not the bound plant, while it was alive).
    pub refused_foreign: u64,
    /// Times this controller joined a plant already running (bumpless start).
    pub joins: u64,
    /// Plants that finished or died while this controller waited on (ipc.on_plant_loss).
    pub plants_lost: u64,
    /// Periods over the discrete-time gain limit.
    pub over_gain_limit_periods: u64,
    /// Periods with adaptation frozen (anti-windup).
    pub adaptation_frozen_periods: u64,
    /// System-allocator calls in the loop body (must be 0).
    pub loop_allocations: u64,
    /// Blocks served by the pre-allocated pool in the loop body.
    pub loop_pool_allocations: u64,
    /// How it waited for states, and what the spinning cost.
    pub wait: WaitSummary,
    /// Wall time [s].
    #[serde(with = "fuzzyloop_engine::nonfinite")]
    pub wall_time_s: f64,
    /// CPU time [s].
    #[serde(with = "fuzzyloop_engine::nonfinite")]
    pub cpu_time_s: f64,
    /// Real-time settings in force.
    pub rt: RtReport,
    /// Latencies.
    pub latency_ns: ControllerLatency,
    /// ρ̂, ε̂ at the end.
    #[serde(with = "fuzzyloop_engine::nonfinite::pair")]
    pub final_bounds: (f64, f64),
    /// Why the controller stopped, if not cleanly.
    pub error: Option<String>,
}

/// `logger.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct LoggerSummary {
    /// Always "logger".
    pub role: String,
    /// Instance name.
    pub instance: String,
    /// Build id of this process.
    pub build: String,
    /// n of the loop.
    pub dof: usize,
    /// The first log segment this logger wrote.
    pub log: String,
    /// Every segment it wrote, in order (docs/log-format.md, "Segments").
    #[serde(default)]
    pub segments: Vec<String>,
    /// The MCAP files it wrote beside the segments (`logging.format = "both"`), in order.
    #[serde(default)]
    pub mcap_segments: Vec<String>,
    /// Rows whose messages are in those MCAP files: `rows`, unless a write failed (the MCAP
    /// is then cut back to its last whole chunk). None without MCAP.
    #[serde(default)]
    pub mcap_rows: Option<u64>,
    /// Complete rows in it.
    pub rows: u64,
    /// Rows without a command (missed or lost).
    pub rows_without_command: u64,
    /// State samples received.
    pub states_received: u64,
    /// State samples lost (sequence gaps).
    pub states_lost: u64,
    /// State samples out of order.
    pub states_out_of_order: u64,
    /// Command samples received.
    pub commands_received: u64,
    /// Command samples lost (gaps in publish_index).
    pub commands_lost: u64,
    /// Controller restarts seen (publish_index back to 0).
    pub controller_restarts: u64,
    /// Commands whose state never came.
    pub commands_unjoined: u64,
    /// Samples refused for their header (another layout, version or n): never logged.
    pub refused_header: u64,
    /// States refused for a seq at or before one already logged (a replay, a duplicate).
    pub refused_stale_states: u64,
    /// Commands refused: for a period whose state it has not (or no longer) pending, quoting
    /// another state's publication time, or a second command for a period.
    pub refused_commands: u64,
    /// The first state seq this logger saw: states before it were published before it
    /// started (not counted as lost by it; `fuzzyloop run` accounts for them across loggers).
    pub first_state_seq: Option<u64>,
    /// The last state seq it logged.
    pub last_state_seq: Option<u64>,
    /// Why the logger stopped, if not cleanly.
    pub error: Option<String>,
}

/// Write `<run_dir>/<role>.json` atomically (temp file + rename).
pub fn write<T: Serialize>(run_dir: &Path, role: &str, value: &T) -> Result<PathBuf> {
    let p = run_dir.join(format!("{role}.json"));
    let tmp = run_dir.join(format!(".{role}.json.partial"));
    std::fs::write(&tmp, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &p).with_context(|| format!("cannot write {}", p.display()))?;
    Ok(p)
}

/// Read a summary written by [`write`].
pub fn read<T: DeserializeOwned>(path: &Path) -> Result<T> {
    // A summary is a few kB: not followed through a symlink, a regular file, bounded.
    let text = fuzzyloop_engine::safe_file::read_text_bounded(
        path,
        fuzzyloop_engine::safe_file::MAX_SMALL_FILE,
    )
    .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not a summary of this build", path.display()))
}
