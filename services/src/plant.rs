//! fuzzyloop-plant: the plant emulator and clock master of the loop. A thin shell: the
//! period (arbitrate the command → advance → measure → publish → wait) is the engine's
//! `PlantNode::run`; this file connects it to iceoryx2 and CLOCK_MONOTONIC, records the
//! latencies, publishes live status and writes the summary.

use crate::common::{self as service, ServiceArgs};
use crate::step_trace::StepTrace;
use crate::summary::{self, PlantLatency, PlantSummary};
use anyhow::{bail, Context, Result};
use clap::Parser;
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{PeriodReport, PlantLink, PlantNode};
use fuzzyloop_ipc::{Instance, LoopIoError, PlantPorts, Role};
use fuzzyloop_rt::{
    allocation_count, arm_pool, disarm_pool, now_ns, pool_allocation_count, sleep_until_ns,
    LatencyHistogram,
};
use fuzzyloop_samples::{CommandSample, LoopStatus, SampleHeader, SenderId, StateSample};
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "fuzzyloop-plant",
    version = fuzzyloop_ipc::BUILD_ID,
    about = "Plant emulator and clock master of a fuzzyloop instance"
)]
struct Cli {
    #[command(flatten)]
    common: ServiceArgs,
}

/// The `fuzzyloop-plant` process: `args` is its command line, program name first.
pub fn main(args: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    service::role_main::<Cli>(args)
}

impl service::RoleMain for Cli {
    const NAME: &'static str = "fuzzyloop-plant";
    fn service_args(&self) -> &ServiceArgs {
        &self.common
    }
    fn run_n<const N: usize>(&self, cfg: &ValidConfig) -> Result<()> {
        run_n::<N>(self, cfg)
    }
}

/// The engine's view of the plant's iceoryx2 ports and clock.
struct IpcLink<'a, const N: usize> {
    ports: &'a PlantPorts<N>,
    steps: &'a StepTrace<PLANT_STEPS>,
}

/// The plant's steps of the hand-over (`FUZZYLOOP_STEP_TRACE`): x_k about to be published,
/// published (the send, and the notify when it wakes the controller), command k first seen,
/// command k accepted (the end of the response).
const PLANT_STEPS: usize = 4;
const PLANT_STEP_NAMES: [&str; PLANT_STEPS] =
    ["state_pub", "state_sent", "cmd_seen", "cmd_accepted"];

impl<const N: usize> PlantLink<N> for IpcLink<'_, N> {
    type Error = LoopIoError;
    #[inline]
    fn now_ns(&mut self) -> u64 {
        now_ns()
    }
    #[inline]
    fn sleep_until_ns(&mut self, t_ns: u64) {
        // Off the hand-over: the sample x_k will be published in.
        self.ports.preloan_state();
        sleep_until_ns(t_ns)
    }
    #[inline]
    fn publish_state(&mut self, s: &StateSample<N>, wake: bool) -> Result<(), LoopIoError> {
        if self.steps.on() {
            self.steps.mark_at(s.header.seq, 0, s.header.t_publish_ns);
        }
        if wake {
            self.ports.publish_state(*s)
        } else {
            self.ports.publish_state_quietly(*s)
        }?;
        self.steps.mark(s.header.seq, 1);
        Ok(())
    }
    #[inline]
    fn wake_controller(&mut self) -> Result<(), LoopIoError> {
        Ok(self.ports.notify_state()?)
    }
    #[inline]
    fn try_receive_command(&mut self) -> Result<Option<(CommandSample<N>, SenderId)>, LoopIoError> {
        let c = self.ports.try_receive_command()?;
        if let Some((c, _)) = &c {
            self.steps.mark(c.header.seq, 2);
        }
        Ok(c)
    }
    #[inline]
    fn wait_command(&mut self, timeout_ns: u64) {
        self.ports
            .wait_command_event(Duration::from_nanos(timeout_ns));
    }
    #[inline]
    fn consume_wakeups(&mut self) {
        self.ports.drain_command_events();
    }
}

fn wait_for_controller<const N: usize>(
    ports: &PlantPorts<N>,
    instance: &Instance,
    cfg: &ValidConfig,
    term: &fuzzyloop_rt::Termination,
) -> Result<()> {
    let wait_start = std::time::Instant::now();
    while ports.command_publishers() == 0 {
        if term.requested() {
            bail!("terminated while waiting for the controller");
        }
        if wait_start.elapsed() > cfg.rt.connect_timeout {
            return Err(service::ExitStatusError {
                code: service::EXIT_NO_PEER,
                message: format!(
                    "no controller connected to instance {:?} within {} s (rt.connect_timeout); start fuzzyloop-controller, or your own controller (docs/interop.md \"Writing a controller\"), with the same --instance",
                    instance.name(),
                    fuzzyloop_config::to_seconds(cfg.rt.connect_timeout)
                ),
            }
            .into());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

fn run_n<const N: usize>(cli: &Cli, cfg: &ValidConfig) -> Result<()> {
    let run_dir = cli.common.run_dir();
    let term = service::termination_flag()?;
    let instance = Instance::new(&cfg.ipc.instance)?;
    let node = instance.node(Role::Plant)?;
    let ports = instance.plant_ports::<N>(&node, cfg.ipc.logger_buffer)?;
    let mut plant = PlantNode::<N>::from_config(cfg)?;

    let rt = service::apply_rt_logged(cfg.rt.plant_priority, cfg.rt.plant_cpu, &cfg.rt)?;
    tracing::info!("plant of instance {:?}: {}", instance.name(), rt.describe());
    wait_for_controller(&ports, &instance, cfg, &term)?;
    // A controller that came after our ports (an external one) is connected here, not by the
    // first send inside the loop.
    ports.connect_peers();
    let notify = service::SdNotify::from_env();
    service::mark_ready(&run_dir, "plant", &notify)?;
    let mut sd_watchdog = service::WatchdogFeeder::new(&notify);

    let periods = cli.common.periods(cfg);
    let period_ns = fuzzyloop_engine::period_ns(cfg);
    let status_every = (0.25 / cfg.timing.period.as_secs_f64()).max(1.0) as u64;

    let mut wakeup = LatencyHistogram::new();
    let mut response = LatencyHistogram::new();
    let mut compute = LatencyHistogram::new();
    let mut interval = LatencyHistogram::new();
    // Live status: counters and coarse histograms only, so that nothing is computed here.
    let mut status = LoopStatus::new::<N>(if cli.common.forever { 0 } else { periods });
    let mut last_wake = 0u64;
    let (mut spin_total, mut spin_hits, mut spin_fallbacks) = (0u64, 0u64, 0u64);
    let (mut overrun_periods, mut overrun_max, mut overrun_max_k) = (0u64, 0u64, 0u64);
    let mut wakeup_flood_periods = 0u64;
    let mut overdue_ticks = 0u64;
    let wait = plant.wait_strategy();
    let cpu_start = service::process_cpu_seconds();
    let steps = StepTrace::<PLANT_STEPS>::from_env(periods);
    let mut link = IpcLink {
        ports: &ports,
        steps: &steps,
    };
    let stop = || term.requested();

    arm_pool();
    let allocations_before = allocation_count();
    let pool_before = pool_allocation_count();
    let t0 = now_ns() + 2 * period_ns;
    let started = std::time::Instant::now();
    let ticks = plant.run(
        &mut link,
        t0,
        period_ns,
        periods,
        &stop,
        |r: &PeriodReport, node: &PlantNode<N>| {
            // Only a tick the plant slept for has a wake-up; one it ran late without sleeping
            // (after a stall) is counted apart (docs/latency.md, "overdue ticks").
            if r.overdue {
                overdue_ticks += 1;
            } else {
                let wake = r.t_wake.saturating_sub(r.t_tick);
                wakeup.record(wake as i64);
                status.wakeup.record(wake);
            }
            sd_watchdog.feed(r.t_wake);
            if r.k > 0 {
                interval.record(r.t_wake as i64 - last_wake as i64);
            }
            last_wake = r.t_wake;
            // The tail's evidence: was the plant itself still busy at t_{k+1} (its own code or
            // a system call, after command k came in time), or asleep and woken late (the OS,
            // the hypervisor)? Measured at the end of this period's bookkeeping; a period
            // without its command ends in a timed wait, whose lateness is the OS's.
            let overrun = now_ns().saturating_sub(r.t_tick + period_ns);
            if overrun > 0 && r.response_ns.is_some() {
                overrun_periods += 1;
                if overrun > overrun_max {
                    (overrun_max, overrun_max_k) = (overrun, r.k);
                }
            }
            compute.record(r.t_publish.saturating_sub(r.t_wake) as i64);
            wakeup_flood_periods += r.wakeups_bounded as u64;
            spin_total += r.spin_ns;
            if r.spin_hit {
                spin_hits += 1;
            } else if wait.spins() && r.spin_ns >= wait.spin_ns {
                spin_fallbacks += 1;
            }
            if let Some(resp) = r.response_ns {
                steps.mark_at(r.k, 3, r.t_publish + resp);
            }
            for resp in [r.late_response_ns, r.response_ns].into_iter().flatten() {
                response.record(resp as i64);
                status.response.record(resp);
            }
            if r.k.is_multiple_of(status_every) {
                let a = node.arbiter_counters();
                status.header = SampleHeader::new::<N>(r.k / status_every + 1);
                status.ticks = r.k + 1;
                status.misses = a.misses;
                status.safe_state = node.in_safe_state() as u64;
                status.safe_state_entries = a.safe_state_entries;
                status.refused_commands = a.refused();
                status.drive_limited_periods = a.drive_limited;
                status.substep_budget_periods = node.model_counters().budget_hit;
                status.header.t_publish_ns = now_ns();
                ports.publish_status(status)?;
            }
            Ok(())
        },
    )?;
    let loop_allocations = allocation_count() - allocations_before;
    let loop_pool_allocations = pool_allocation_count() - pool_before;
    disarm_pool();
    steps.finish("plant", PLANT_STEP_NAMES);
    let wall = started.elapsed().as_secs_f64();
    let cpu = service::process_cpu_seconds() - cpu_start;

    let a = *plant.arbiter_counters();
    let m = *plant.model_counters();
    let last = plant.measure(
        ticks,
        &fuzzyloop_engine::Applied {
            u: [0.0; N],
            flags: 0,
        },
    );
    let s = PlantSummary {
        role: "plant".into(),
        instance: instance.name().into(),
        build: fuzzyloop_ipc::build_id().into(),
        dof: N,
        ticks,
        planned_ticks: periods,
        terminated_early: ticks < periods,
        ended_by: service::termination_origin(&term),
        wakeup_flood_periods,
        states_published: ticks,
        deadline_misses: a.misses,
        max_consecutive_misses: a.max_consecutive_misses,
        safe_state_entries: a.safe_state_entries,
        safe_state_periods: a.safe_state_periods,
        late_commands: a.late,
        other_period_commands: a.other_period,
        refused_header_commands: a.refused_header,
        refused_non_finite_commands: a.refused_non_finite,
        refused_sender_commands: a.refused_sender,
        controller_binds: a.controller_binds,
        drive_limited_periods: a.drive_limited,
        substep_budget_periods: m.budget_hit,
        plant_faults: m.faults,
        max_substeps_used: m.max_substeps,
        loop_allocations,
        loop_pool_allocations,
        wall_time_s: wall,
        period_ns,
        cpu_time_s: cpu,
        overdue_ticks,
        self_overrun: summary::Overrun {
            periods: overrun_periods,
            max_ns: overrun_max,
            max_at_period: overrun_max_k,
        },
        wait: summary::WaitSummary::new(wait, spin_total, spin_hits, spin_fallbacks, wall),
        rt,
        latency_ns: PlantLatency {
            wakeup: wakeup.percentiles(),
            response: response.percentiles(),
            plant_compute: compute.percentiles(),
            period_interval: interval.percentiles(),
        },
        final_position: last.true_position.to_vec(),
        final_velocity: last.true_velocity.to_vec(),
    };
    let path = summary::write(&run_dir, "plant", &s).context("writing plant summary")?;
    let histograms = serde_json::json!({
        "unit": "ns",
        "wakeup": wakeup.buckets(),
        "response": response.buckets(),
        "plant_compute": compute.buckets(),
        "period_interval": interval.buckets(),
    });
    summary::write(&run_dir, "plant-histograms", &histograms)
        .context("writing plant histograms")?;
    eprintln!(
        "plant: {} ticks, {} deadline misses, {} safe-state entries, {} commands refused, response p50/p99/max {}/{}/{} us, wake-up p99 {} us ({} ticks ran late without sleeping), loop allocations {} ({})",
        ticks,
        a.misses,
        a.safe_state_entries,
        a.refused(),
        s.latency_ns.response.p50 / 1000,
        s.latency_ns.response.p99 / 1000,
        s.latency_ns.response.max / 1000,
        s.latency_ns.wakeup.p99 / 1000,
        overdue_ticks,
        loop_allocations,
        path.display()
    );
    Ok(())
}
