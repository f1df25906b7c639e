//! The report of a supervised run: one typed struct, [`RunReport`], built from the three
//! summaries and the log (`assemble.rs`), written to `<run_dir>/report.json` and read back
//! ([`RunReport::write`], [`RunReport::read`]), printed as JSON (`run --json`) or rendered as
//! text (`text.rs`). The text is rendered from the struct, so the file and the screen cannot
//! disagree. Thresholds (`--max-misses` …) are checked against the same struct.
//!
//! ```no_run
//! use fuzzyloop::report::RunReport;
//! let report = RunReport::read(std::path::Path::new("runs/x/report.json"))?;
//! assert!(report.breaches.is_empty(), "{}", report.to_text());
//! # Ok::<(), anyhow::Error>(())
//! ```

mod assemble;
mod text;

pub(crate) use assemble::Inputs;

use anyhow::{Context, Result};
use fuzzyloop_engine::RunSummary;
use fuzzyloop_rt::Percentiles;
use fuzzyloop_services::summary::WaitSummary;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Version of the report's schema (bump when a field changes meaning or is removed).
pub const REPORT_SCHEMA: u32 = 1;

/// Everything `fuzzyloop run` reports about one run.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunReport {
    /// [`REPORT_SCHEMA`].
    pub schema: u32,
    /// The run directory.
    pub run_dir: String,
    /// Instance name.
    pub instance: String,
    /// robust | baseline.
    pub law: String,
    /// n of the loop.
    pub dof: usize,
    /// Wall-clock start of the run (RFC 3339, UTC).
    pub started_utc: String,
    /// The run was ended by SIGINT/SIGTERM before the planned end (the figures are of what ran).
    pub interrupted: bool,
    /// sha256 of the run's `config.toml` (the effective configuration).
    pub config_sha256: String,
    /// Build id and package version of the executable.
    pub build: BuildInfo,
    /// Where it ran.
    pub machine: Machine,
    /// Periods run and planned.
    pub ticks: u64,
    /// Periods planned.
    pub planned_ticks: u64,
    /// Tracking figures from the log (None when the log cannot be read: `log_error` says why).
    pub tracking: Option<RunSummary>,
    /// Why the log could not be read.
    pub log_error: Option<String>,
    /// Step figures (reference = "step") or the closed-loop frequency response (reference =
    /// "chirp") from the log; absent for other references.
    #[serde(default, skip_serializing_if = "crate::response::Response::is_empty")]
    pub response: crate::response::Response,
    /// Deadline misses and the safe state.
    pub deadlines: Deadlines,
    /// Samples refused at the trust boundaries.
    pub refused: Refused,
    /// Drive and integrator limits.
    pub limits: Limits,
    /// Latencies [ns].
    pub latency_ns: Latencies,
    /// What the logger recorded.
    pub logged: Logged,
    /// System-allocator calls in the loop bodies (must be 0).
    pub loop_allocations: Allocations,
    /// Real-time settings in force.
    pub realtime: Realtime,
    /// The log segments, in order.
    pub log_files: Vec<String>,
    /// The MCAP files beside them (`logging.format = "both"`), in order.
    #[serde(default)]
    pub mcap_files: Vec<String>,
    /// The plots written.
    pub plots: Vec<String>,
    /// Why no plots were written, if asked for and failed.
    pub plot_error: Option<String>,
    /// Thresholds checked and the breaches found.
    pub thresholds: Thresholds,
    /// Breached thresholds, each naming the limit and the measured value (empty: passed).
    pub breaches: Vec<String>,
    /// The role the user's own process took (`run --controller external` → "controller",
    /// `--plant external` → "plant"): that side's figures are derived from the log, and its
    /// real-time settings, waits and allocations are not measured (`realtime.<role>` and
    /// `loop_allocations.<role>` are then 0 and mean nothing).
    #[serde(default)]
    pub external: Option<String>,
    /// How the run ended: planned, asked by `run`'s own SIGINT/SIGTERM, or cut short by
    /// someone else (and by whom).
    #[serde(default)]
    pub end: RunEnd,
}

/// How a run ended (issue 24, item 4).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct RunEnd {
    /// "planned" (all planned ticks), "interrupted" (SIGINT/SIGTERM to `run`), or
    /// "truncated" (the loop ended before its planned ticks, not asked by `run`).
    pub reason: String,
    /// The termination signal the plant received and its sender (siginfo), if any.
    pub plant_signal: Option<fuzzyloop_services::summary::EndedBy>,
}

impl RunEnd {
    /// True when the loop ended early without `run` being asked to stop.
    pub fn truncated(&self) -> bool {
        self.reason == "truncated"
    }
    fn describe(&self, ticks: u64, planned: u64) -> String {
        let by = self
            .plant_signal
            .as_ref()
            .map(|e| format!(": the plant got {e}"))
            .unwrap_or_default();
        match self.reason.as_str() {
            "planned" => format!("planned ({ticks} ticks)"),
            "interrupted" => {
                format!("interrupted by a signal to `run` after {ticks} of {planned} ticks")
            }
            _ => format!(
                "TRUNCATED after {ticks} of {planned} planned ticks, not asked by `run`{by}"
            ),
        }
    }
}

/// The executable.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BuildInfo {
    /// Build id (git commit and state, see crates/ipc).
    pub build_id: String,
    /// Cargo package version.
    pub version: String,
}

/// The machine.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Machine {
    /// Host name.
    pub hostname: String,
    /// Kernel: `uname -srv`.
    pub kernel: String,
    /// `uname -m`.
    pub arch: String,
    /// Online CPUs.
    pub cpus: usize,
    /// PREEMPT_DYNAMIC's mode in effect (`none`, `full`, …), where known: with `none` a
    /// neighbour inside the kernel can stall the loop for ms (docs/latency.md "Placement").
    /// Absent in reports of builds before the field.
    #[serde(default)]
    pub preempt_mode: Option<String>,
}

impl Machine {
    /// This machine (uname(2), available_parallelism).
    pub fn this() -> Self {
        let u = crate::machine::uname();
        Self {
            kernel: format!("{} {} {}", u.sysname, u.release, u.version),
            hostname: u.nodename,
            arch: u.machine,
            cpus: crate::machine::cpus(),
            preempt_mode: crate::machine::preempt_mode(),
        }
    }
}

/// Deadline misses and the safe state.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Deadlines {
    /// Periods without a valid command.
    pub misses: u64,
    /// Longest run of consecutive misses.
    pub max_consecutive: u64,
    /// Watchdog trips into u = 0.
    pub safe_state_entries: u64,
    /// Periods in the safe state.
    pub safe_state_periods: u64,
    /// Commands published after their deadline.
    pub late_commands: u64,
    /// Ticks that passed while the plant still ran (a stall), run at once without sleeping:
    /// not in `latency_ns.wakeup`, whose count + this = ticks. Absent in reports of builds
    /// before the field (read as 0).
    #[serde(default)]
    pub overdue_ticks: u64,
}

/// Samples refused at the trust boundaries.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Refused {
    /// Commands the plant refused for their header.
    pub plant_header: u64,
    /// Commands the plant refused for a NaN or infinite value.
    pub plant_non_finite: u64,
    /// Commands the plant refused for their publisher (not its bound controller).
    pub plant_foreign: u64,
    /// States the controller refused for their header.
    pub controller_header: u64,
    /// States refused as stale.
    pub controller_stale: u64,
    /// States refused as off the plant's clock.
    pub controller_off_clock: u64,
    /// States left unanswered while catching up.
    pub controller_catching_up: u64,
    /// States the controller refused for their publisher (not its bound plant).
    pub controller_foreign: u64,
    /// Commands the logger refused (future period, quoting another state, duplicate).
    pub logger_commands: u64,
    /// Non-finite states answered with u = 0.
    pub non_finite_states: u64,
    /// Periods whose wake-ups the plant bounded: more than `MAX_WAKEUPS_PER_PERIOD` event
    /// wake-ups without a valid command (a flood of notifications), after which it slept to
    /// the deadline. Absent in reports of builds before the field (read as 0).
    #[serde(default)]
    pub wakeup_flood_periods: u64,
}

/// Drive and integrator limits.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Limits {
    /// Periods at the drive limit.
    pub drive_limited_periods: u64,
    /// Periods over the substep budget.
    pub substep_budget_periods: u64,
    /// Periods the model could not advance.
    pub plant_faults: u64,
}

/// Latencies [ns].
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Latencies {
    /// State published → command accepted at the plant.
    pub response: Percentiles,
    /// Tick wake-up: actual wake − scheduled t_k, of the ticks the plant slept for
    /// (`deadlines.overdue_ticks` are the others).
    pub wakeup: Percentiles,
    /// Law compute per state.
    pub controller_compute: Percentiles,
}

/// What the logger recorded, across every logger of the run (the supervisor restarts a
/// logger that dies) and counted from the log segments themselves.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Logged {
    /// States in the log (= rows).
    pub states: u64,
    /// States the plant published.
    pub states_published: u64,
    /// States published and in no segment: published − logged, exactly.
    pub states_lost: u64,
    /// Commands in the log (rows with a command), across every logger's segments.
    pub commands: u64,
    /// Command samples lost.
    pub commands_lost: u64,
    /// Rows in the log.
    pub rows: u64,
    /// Loggers that ran (1 + restarts).
    pub loggers: u64,
    /// What happened to loggers that died.
    pub logger_events: Vec<String>,
}

/// Allocator calls in the loop bodies.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Allocations {
    /// Plant.
    pub plant: u64,
    /// Controller.
    pub controller: u64,
}

/// Real-time settings of one process.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RtInForce {
    /// "SCHED_FIFO" or "SCHED_OTHER".
    pub policy: String,
    /// SCHED_FIFO priority (0 for SCHED_OTHER).
    pub priority: i32,
    /// CPU pinned to.
    pub cpu: Option<usize>,
    /// Memory locked.
    pub memory_locked: bool,
    /// PM QoS held for the process's lifetime [µs] (None: off, or not granted: see warnings).
    pub cpu_dma_latency_us: Option<u32>,
    /// Its wait strategy and what the spinning cost (filled by [`RtInForce::with_wait`]).
    pub wait: WaitSummary,
    /// CPU time / wall time of the process.
    #[serde(with = "fuzzyloop_engine::nonfinite")]
    pub cpu_fraction: f64,
    /// Settings requested but not applied.
    pub warnings: Vec<String>,
}

impl RtInForce {
    /// With the side's wait figures and CPU share.
    fn with_wait(mut self, wait: &WaitSummary, cpu_s: f64, wall_s: f64) -> Self {
        self.wait = wait.clone();
        self.cpu_fraction = cpu_s / wall_s.max(1e-9);
        self
    }
}

impl From<&fuzzyloop_rt::RtReport> for RtInForce {
    fn from(r: &fuzzyloop_rt::RtReport) -> Self {
        Self {
            policy: if r.fifo_priority > 0 {
                "SCHED_FIFO"
            } else {
                "SCHED_OTHER"
            }
            .into(),
            priority: r.fifo_priority,
            cpu: r.cpu,
            memory_locked: r.memory_locked,
            cpu_dma_latency_us: r.cpu_dma_latency_us,
            wait: WaitSummary::default(),
            cpu_fraction: 0.0,
            warnings: r.warnings.clone(),
        }
    }
}

/// Real-time settings of the two loop processes.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Realtime {
    /// Plant.
    pub plant: RtInForce,
    /// Controller.
    pub controller: RtInForce,
}

/// Pass/fail limits of a run (`run --max-…`); None = not checked.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct Thresholds {
    /// Most deadline misses allowed.
    pub max_misses: Option<u64>,
    /// Most safe-state entries allowed.
    pub max_safe_state_entries: Option<u64>,
    /// Largest tracking RMS error after 2 s [rad].
    pub max_rms: Option<f64>,
    /// Largest response latency p99 [s].
    pub max_response_p99: Option<f64>,
    /// Most samples (states + commands) the logger may lose.
    pub max_lost_samples: Option<u64>,
    /// Most plant faults allowed (None: 0; plant faults are always checked).
    #[serde(default)]
    pub max_plant_faults: Option<u64>,
}

impl Thresholds {
    /// Whether any limit is set.
    pub fn any(&self) -> bool {
        *self != Self::default()
    }
}

impl RunReport {
    /// Read a `report.json` back (its schema is this struct: a renamed or retyped field is an
    /// error here, not a silently absent key).
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{} is not a run report", path.display()))
    }

    /// Write `<run_dir>/report.json` (temp file + rename, as the summaries).
    pub fn write(&self, run_dir: &Path) -> Result<PathBuf> {
        let p = run_dir.join("report.json");
        let tmp = run_dir.join(".report.json.partial");
        std::fs::write(&tmp, self.to_json())
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        std::fs::rename(&tmp, &p).with_context(|| format!("cannot write {}", p.display()))?;
        Ok(p)
    }

    /// Pretty JSON with a final newline.
    pub fn to_json(&self) -> String {
        // Plain data of numbers, strings and vectors: serialising cannot fail.
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }
}
