//! A [`RunReport`] from the three summaries and the log, and its thresholds checked.

use super::*;
use fuzzyloop_engine::RunSummary;
use fuzzyloop_services::summary::{ControllerSummary, PlantSummary};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The inputs of a report.
pub(crate) struct Inputs<'a> {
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
fn sha256_hex(text: &str) -> String {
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
    pub(crate) fn build(i: Inputs<'_>) -> Self {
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
                overdue_ticks: p.overdue_ticks,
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
}

/// Seconds as the command line writes them (250us, 1.5ms, 2s).
fn fmt_seconds(s: f64) -> String {
    humantime::format_duration(std::time::Duration::from_secs_f64(s.max(0.0))).to_string()
}
