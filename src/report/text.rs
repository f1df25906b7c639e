//! The text rendering of a [`RunReport`] (`fuzzyloop run` without `--json`).

use super::*;
use fuzzyloop_rt::Percentiles;
use std::fmt::Write as _;

impl RunReport {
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
                "p50 {} us  p99 {} us  max {} us  ({} ticks slept for; {} ran late without sleeping)",
                us(w, w.p50),
                us(w, w.p99),
                us(w, w.max),
                w.count,
                d.overdue_ticks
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
                "{}, {} CPUs, {} {}{}, build {}",
                self.machine.hostname,
                self.machine.cpus,
                self.machine.kernel,
                self.machine.arch,
                self.machine
                    .preempt_mode
                    .as_ref()
                    .map(|m| format!(", preempt={m}"))
                    .unwrap_or_default(),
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
