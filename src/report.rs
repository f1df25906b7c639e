//! The report of a supervised run: one typed struct, [`RunReport`], built from the three
//! summaries and the log, written to `<run_dir>/report.json`, printed as JSON (`run --json`)
//! or rendered as text. The text is rendered from the struct, so the file and the screen
//! cannot disagree. Thresholds (`--max-misses` …) are checked against the same struct.

use anyhow::{Context, Result};
use fuzzyloop_engine::RunSummary;
use fuzzyloop_rt::Percentiles;
use fuzzyloop_services::summary::{ControllerSummary, PlantSummary, WaitSummary};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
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
    /// Tick wake-up: actual wake − scheduled t_k.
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

/// The inputs of a report.
pub struct Inputs<'a> {
    pub run_dir: &'a Path,
    pub config_toml: &'a str,
    pub law: &'a str,
    pub started: std::time::SystemTime,
    pub interrupted: bool,
    pub plant: &'a PlantSummary,
    pub controller: &'a ControllerSummary,
    pub logger: &'a crate::run::LogAccount,
    /// What the supervisor did about loggers that died (restarts), in order.
    pub logger_events: &'a [String],
    pub tracking: Result<RunSummary, String>,
    pub response: crate::response::Response,
    pub log_files: Vec<PathBuf>,
    pub plots: Option<Result<Vec<PathBuf>, String>>,
    pub thresholds: Thresholds,
    /// The role the user's own process took ("controller" | "plant"), if any.
    pub external: Option<&'static str>,
}

/// sha256 of a text, hex.
pub fn sha256_hex(text: &str) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(text.as_bytes())
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

impl RunReport {
    /// The report of a run from its summaries and log figures; thresholds checked.
    pub fn build(i: Inputs<'_>) -> Self {
        let (p, c, l) = (i.plant, i.controller, i.logger);
        let loggers = 1 + i
            .logger_events
            .iter()
            .filter(|e| e.contains("restarted ("))
            .count() as u64;
        let (tracking, log_error) = match i.tracking {
            Ok(s) => (Some(s), None),
            Err(e) => (None, Some(e)),
        };
        let (plots, plot_error) = match i.plots {
            Some(Ok(v)) => (v.iter().map(|p| p.display().to_string()).collect(), None),
            Some(Err(e)) => (Vec::new(), Some(e)),
            None => (Vec::new(), None),
        };
        let mut r = Self {
            schema: REPORT_SCHEMA,
            run_dir: i.run_dir.display().to_string(),
            instance: p.instance.clone(),
            law: i.law.to_string(),
            dof: p.dof,
            started_utc: humantime::format_rfc3339_seconds(i.started).to_string(),
            interrupted: i.interrupted,
            config_sha256: sha256_hex(i.config_toml),
            build: BuildInfo {
                build_id: fuzzyloop_ipc::build_id().to_string(),
                version: env!("CARGO_PKG_VERSION").to_string(),
            },
            machine: Machine::this(),
            ticks: p.ticks,
            planned_ticks: p.planned_ticks,
            tracking,
            log_error,
            response: i.response,
            deadlines: Deadlines {
                misses: p.deadline_misses,
                max_consecutive: p.max_consecutive_misses,
                safe_state_entries: p.safe_state_entries,
                safe_state_periods: p.safe_state_periods,
                late_commands: p.late_commands,
            },
            refused: Refused {
                plant_header: p.refused_header_commands,
                plant_non_finite: p.refused_non_finite_commands,
                plant_foreign: p.refused_sender_commands,
                controller_header: c.refused_header,
                controller_stale: c.refused_stale,
                controller_off_clock: c.refused_off_clock,
                controller_catching_up: c.catching_up,
                controller_foreign: c.refused_foreign,
                logger_commands: l.refused_commands,
                non_finite_states: c.non_finite_states,
                wakeup_flood_periods: p.wakeup_flood_periods,
            },
            limits: Limits {
                drive_limited_periods: p.drive_limited_periods,
                substep_budget_periods: p.substep_budget_periods,
                plant_faults: p.plant_faults,
            },
            latency_ns: Latencies {
                response: p.latency_ns.response,
                wakeup: p.latency_ns.wakeup,
                controller_compute: c.latency_ns.compute,
            },
            logged: Logged {
                states: l.rows,
                states_published: p.states_published,
                states_lost: l.states_lost,
                commands: l.commands_logged,
                commands_lost: l.commands_lost,
                rows: l.rows,
                loggers,
                logger_events: i.logger_events.to_vec(),
            },
            loop_allocations: Allocations {
                plant: p.loop_allocations,
                controller: c.loop_allocations,
            },
            realtime: Realtime {
                plant: RtInForce::from(&p.rt).with_wait(&p.wait, p.cpu_time_s, p.wall_time_s),
                controller: RtInForce::from(&c.rt).with_wait(&c.wait, c.cpu_time_s, c.wall_time_s),
            },
            log_files: i
                .log_files
                .iter()
                .map(|p| p.display().to_string())
                .collect(),
            // Each segment's MCAP, where the logger wrote one (or a dead one left it).
            mcap_files: i
                .log_files
                .iter()
                .map(|p| p.with_extension("mcap"))
                .filter(|p| p.exists())
                .map(|p| p.display().to_string())
                .collect(),
            plots,
            plot_error,
            thresholds: i.thresholds,
            breaches: Vec::new(),
            external: i.external.map(str::to_string),
            end: RunEnd {
                reason: if p.ticks >= p.planned_ticks {
                    "planned"
                } else if i.interrupted {
                    "interrupted"
                } else {
                    "truncated"
                }
                .into(),
                plant_signal: p.ended_by.clone(),
            },
        };
        r.breaches = r.check();
        r
    }

    /// The thresholds this run breaks, each naming the option, its limit and the measured value.
    pub fn check(&self) -> Vec<String> {
        let t = &self.thresholds;
        let mut out = Vec::new();
        if let Some(max) = t.max_misses {
            if self.deadlines.misses > max {
                out.push(format!(
                    "--max-misses {max}: {} deadline misses",
                    self.deadlines.misses
                ));
            }
        }
        if let Some(max) = t.max_safe_state_entries {
            if self.deadlines.safe_state_entries > max {
                out.push(format!(
                    "--max-safe-state-entries {max}: {} safe-state entries",
                    self.deadlines.safe_state_entries
                ));
            }
        }
        if let Some(max) = t.max_rms {
            // No figure is a failure too: a limit that cannot be checked must not pass.
            match self.tracking.as_ref().and_then(|s| s.rms_error_after_2s) {
                Some(rms) if rms <= max => {}
                Some(rms) => out.push(format!(
                    "--max-rms {max:e}: tracking RMS error {rms:.4e} rad after 2 s"
                )),
                None => out.push(format!(
                    "--max-rms {max:e}: no tracking RMS error (no period after 2 s with a command, or no log)"
                )),
            }
        }
        if let Some(max) = t.max_response_p99 {
            let r = &self.latency_ns.response;
            let p99 = r.p99 as f64 * 1e-9;
            if r.count == 0 {
                out.push(format!(
                    "--max-response-p99 {}: no response latency was measured",
                    fmt_seconds(max)
                ));
            } else if p99 > max {
                out.push(format!(
                    "--max-response-p99 {}: response latency p99 {:.1} us",
                    fmt_seconds(max),
                    r.p99 as f64 / 1e3
                ));
            }
        }
        // Always checked: a model that could not advance is not a run that passed.
        let max_faults = t.max_plant_faults.unwrap_or(0);
        if self.limits.plant_faults > max_faults {
            out.push(format!(
                "--max-plant-faults {max_faults}: {} plant faults (periods the model could not advance; check the plant parameters)",
                self.limits.plant_faults
            ));
        }
        if t.any() && self.end.truncated() {
            out.push(format!(
                "planned ticks: {}",
                self.end.describe(self.ticks, self.planned_ticks)
            ));
        }
        if let Some(max) = t.max_lost_samples {
            let lost = self.logged.states_lost + self.logged.commands_lost;
            if lost > max {
                out.push(format!(
                    "--max-lost-samples {max}: {lost} samples lost by the logger ({} states, {} commands)",
                    self.logged.states_lost, self.logged.commands_lost
                ));
            }
        }
        out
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

    /// The report as text, every figure from this struct.
    pub fn to_text(&self) -> String {
        let mut o = String::new();
        let mut line = |label: &str, text: String| {
            let _ = writeln!(o, "  {label:<21} {text}");
        };
        let head = format!(
            "fuzzyloop run: {}{}",
            self.run_dir,
            if self.interrupted {
                "  (interrupted: figures of what ran)"
            } else {
                ""
            }
        );
        line(
            "law, instance",
            format!(
                "{} (n = {}), {}, started {}",
                self.law, self.dof, self.instance, self.started_utc
            ),
        );
        line(
            "ticks",
            format!("{} of {} planned", self.ticks, self.planned_ticks),
        );
        let ext = self.external.as_deref();
        if let Some(role) = ext {
            line(
                "external",
                format!("the {role} was your process: its figures below come from the log (what its samples carry); its real-time settings, waits and allocations are not measured"),
            );
        }
        let side = |role: &str, text: String| {
            if ext == Some(role) {
                crate::external::NOT_MEASURED.to_string()
            } else {
                text
            }
        };
        line("ended", self.end.describe(self.ticks, self.planned_ticks));
        line(
            "tracking RMS error",
            match (&self.tracking, &self.log_error) {
                (Some(s), _) => match s.rms_error_after_2s {
                    Some(rms) => {
                        format!("{rms:.4e} rad after 2 s ({} periods)", s.periods_after_2s)
                    }
                    None => format!(
                        "none: no period after 2 s with a command ({} rows in the log)",
                        s.periods
                    ),
                },
                (None, Some(e)) => format!("unknown: the log cannot be read: {e}"),
                (None, None) => "unknown".into(),
            },
        );
        if let Some(per) = self.tracking.as_ref().and_then(crate::sim::rms_per_joint) {
            line("RMS per joint", per);
        }
        for (label, text) in self.response.lines(self.dof) {
            line(&label, text);
        }
        let d = &self.deadlines;
        line(
            "deadline misses",
            format!(
                "{} (max consecutive {}, safe-state entries {})",
                d.misses, d.max_consecutive, d.safe_state_entries
            ),
        );
        let f = &self.refused;
        line(
            "refused samples",
            format!(
                "plant: {} commands (header {}, non-finite {}, not its controller {}), controller: {} states (header {}, stale {}, off-clock {}, catching up {}, not its plant {}), logger: {} commands; non-finite states answered with u = 0: {}; wake-up floods (slept to the deadline): {} periods",
                f.plant_header + f.plant_non_finite + f.plant_foreign,
                f.plant_header,
                f.plant_non_finite,
                f.plant_foreign,
                f.controller_header + f.controller_stale + f.controller_off_clock + f.controller_catching_up + f.controller_foreign,
                f.controller_header,
                f.controller_stale,
                f.controller_off_clock,
                f.controller_catching_up,
                f.controller_foreign,
                f.logger_commands,
                f.non_finite_states,
                f.wakeup_flood_periods
            ),
        );
        let lim = &self.limits;
        line(
            "drive/integrator",
            format!(
                "{} periods at the drive limit, {} over the substep budget, {} plant faults",
                lim.drive_limited_periods, lim.substep_budget_periods, lim.plant_faults
            ),
        );
        let (r, w, c) = (
            &self.latency_ns.response,
            &self.latency_ns.wakeup,
            &self.latency_ns.controller_compute,
        );
        line(
            "response latency",
            format!(
                "p50 {} us  p99 {} us  p99.9 {} us  max {} us  (state published -> command at plant)",
                us(r, r.p50),
                us(r, r.p99),
                us(r, r.p99_9),
                us(r, r.max)
            ),
        );
        line(
            "tick wake-up",
            format!(
                "p50 {} us  p99 {} us  max {} us",
                us(w, w.p50),
                us(w, w.p99),
                us(w, w.max)
            ),
        );
        line(
            "controller compute",
            format!("p50 {} us  p99 {} us", us(c, c.p50), us(c, c.p99)),
        );
        let g = &self.logged;
        line(
            "samples logged",
            format!(
                "states {} of {} published (lost {}), commands {} (lost {}), rows {}{}",
                g.states,
                g.states_published,
                g.states_lost,
                g.commands,
                g.commands_lost,
                g.rows,
                if g.loggers > 1 {
                    format!(" by {} loggers", g.loggers)
                } else {
                    String::new()
                }
            ),
        );
        for e in &g.logger_events {
            line("warning (logger)", e.clone());
        }
        line(
            "loop allocations",
            format!(
                "plant {}, controller {} (system allocator calls in the loop body)",
                side("plant", self.loop_allocations.plant.to_string()),
                side("controller", self.loop_allocations.controller.to_string())
            ),
        );
        let rt = |r: &RtInForce| {
            let policy = if r.priority > 0 {
                format!("FIFO {}", r.priority)
            } else {
                "SCHED_OTHER (best effort)".to_string()
            };
            let cpu = r.cpu.map(|c| c.to_string()).unwrap_or_else(|| "any".into());
            format!("{policy} cpu {cpu}")
        };
        let waits = |r: &RtInForce| {
            let mut s = r.wait.strategy.clone();
            if r.wait.spin_window_ns > 0 {
                s += &format!(
                    " ({:.0} us window, {:.1} % CPU spinning, {} hits, {} fallbacks)",
                    r.wait.spin_window_ns as f64 / 1000.0,
                    100.0 * r.wait.spin_cpu_fraction,
                    r.wait.spin_hits,
                    r.wait.spin_fallbacks
                );
            }
            format!("{s}, CPU {:.1} %", 100.0 * r.cpu_fraction)
        };
        let qos = |r: &RtInForce| {
            r.cpu_dma_latency_us
                .map(|us| format!("held at {us} us"))
                .unwrap_or_else(|| "off".into())
        };
        line(
            "real-time",
            format!(
                "plant {}, controller {}",
                side("plant", rt(&self.realtime.plant)),
                side("controller", rt(&self.realtime.controller))
            ),
        );
        line(
            "waits",
            format!(
                "plant {}; controller {}",
                side("plant", waits(&self.realtime.plant)),
                side("controller", waits(&self.realtime.controller))
            ),
        );
        line(
            "cpu_dma_latency",
            format!(
                "plant {}, controller {}",
                side("plant", qos(&self.realtime.plant)),
                side("controller", qos(&self.realtime.controller))
            ),
        );
        for (role, r) in [
            ("plant", &self.realtime.plant),
            ("controller", &self.realtime.controller),
        ] {
            for w in &r.warnings {
                line(&format!("warning ({role})"), w.clone());
            }
        }
        line(
            "machine",
            format!(
                "{}, {} CPUs, {} {}, build {}",
                self.machine.hostname,
                self.machine.cpus,
                self.machine.kernel,
                self.machine.arch,
                self.build.build_id
            ),
        );
        for l in &self.log_files {
            line("log", l.clone());
        }
        for l in &self.mcap_files {
            line("mcap", l.clone());
        }
        for p in &self.plots {
            line("plot", p.clone());
        }
        if let Some(e) = &self.plot_error {
            line("plot", format!("none: {e}"));
        }
        line("report", format!("{}/report.json", self.run_dir));
        if self.thresholds.any() || !self.breaches.is_empty() {
            if self.breaches.is_empty() {
                line("thresholds", "passed".into());
            } else {
                for b in &self.breaches {
                    line("THRESHOLD BREACHED", b.clone());
                }
            }
        }
        format!("{head}\n{o}")
    }
}

/// A latency in us with one decimal, "-" when nothing was recorded.
fn us(p: &Percentiles, v: u64) -> String {
    if p.count == 0 {
        "-".into()
    } else {
        format!("{:.1}", v as f64 / 1000.0)
    }
}

/// Seconds as the command line writes them (250us, 1.5ms, 2s).
pub fn fmt_seconds(s: f64) -> String {
    humantime::format_duration(std::time::Duration::from_secs_f64(s.max(0.0))).to_string()
}
