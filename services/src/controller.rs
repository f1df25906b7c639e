//! fuzzyloop-controller: the robust fuzzy law (or the baseline) as a process. A thin shell:
//! it waits for the state as the engine's `WaitStrategy` says (`rt.wait`: the event, or a
//! bounded poll from just before the next tick), hands the newest state to the engine's
//! `ControllerNode` (which checks it and runs trajectory + law) and publishes the answer.

use crate::common::{self as service, ServiceArgs};
use crate::step_trace::StepTrace;
use crate::summary::{self, ControllerLatency, ControllerSummary};
use anyhow::{Context, Result};
use clap::Parser;
use fuzzyloop_config::{PlantLoss, ValidConfig};
use fuzzyloop_engine::{Answer, ControllerNode, StateRefusal, StateWait, WaitStrategy};
use fuzzyloop_ipc::{ControllerPorts, Instance, Peer, Role};
use fuzzyloop_rt::{
    allocation_count, arm_pool, disarm_pool, now_ns, pool_allocation_count, LatencyHistogram,
};
use fuzzyloop_samples::StateSample;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "fuzzyloop-controller",
    version = fuzzyloop_ipc::BUILD_ID,
    about = "Robust fuzzy controller (Tang & Velez-Diaz 2003) of a fuzzyloop instance"
)]
struct Cli {
    #[command(flatten)]
    common: ServiceArgs,
    /// Exit after this long without any state once the plant has gone (s).
    #[arg(long, default_value_t = 0.5)]
    peer_grace: f64,
    /// Exit (status 4) when no plant has published a state this long after start (s); default:
    /// wait for one forever. `fuzzyloop run --plant external` sets it (--peer-timeout).
    #[arg(long)]
    plant_timeout: Option<f64>,
}

/// The `fuzzyloop-controller` process: `args` is its command line, program name first.
pub fn main(args: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    service::role_main::<Cli>(args)
}

/// The engine's view of the controller's state subscriber and clock, and what the spin
/// strategy readies before it polls: the command's sample and the node's warm-up.
struct StateLink<'a, const N: usize> {
    ports: &'a ControllerPorts<N>,
    node: &'a ControllerNode<N>,
    /// The last state answered, for the warm-up.
    last: Option<&'a StateSample<N>>,
}

impl<const N: usize> StateWait for StateLink<'_, N> {
    #[inline]
    fn now_ns(&mut self) -> u64 {
        now_ns()
    }
    #[inline]
    fn sleep_until_ns(&mut self, t_ns: u64) {
        fuzzyloop_rt::sleep_until_ns(t_ns)
    }
    #[inline]
    fn before_poll(&mut self) {
        // Loan the command's sample and warm the law now, while waiting, and not after the
        // state came.
        self.ports.preloan_command();
        // A controller woken after x_k came (its timer late by more than the lead) answers
        // at once: the rehearsal would only delay it.
        if let Some(last) = self.last.filter(|_| !self.ports.has_state()) {
            self.node.rehearse(last);
        }
    }
    #[inline]
    fn state_ready(&mut self) -> bool {
        self.ports.has_state()
    }
    #[inline]
    fn wait_state_event(&mut self, timeout_ns: u64) {
        self.ports
            .wait_state_event(Duration::from_nanos(timeout_ns));
    }
}

/// The controller's steps of the hand-over (`FUZZYLOOP_STEP_TRACE`): its wait returned (the
/// poll saw x_k, or the event woke it), x_k taken (`t_receive_ns`), the command about to be
/// published (`t_publish_ns`), published (the send and the notify).
const CONTROLLER_STEPS: usize = 4;
const CONTROLLER_STEP_NAMES: [&str; CONTROLLER_STEPS] =
    ["wait_done", "state_taken", "cmd_pub", "cmd_sent"];

impl service::RoleMain for Cli {
    const NAME: &'static str = "fuzzyloop-controller";
    fn service_args(&self) -> &ServiceArgs {
        &self.common
    }
    fn run_n<const N: usize>(&self, cfg: &ValidConfig) -> Result<()> {
        run_n::<N>(self, cfg)
    }
}

fn run_n<const N: usize>(cli: &Cli, cfg: &ValidConfig) -> Result<()> {
    let run_dir = cli.common.run_dir();
    let term = service::termination_flag()?;
    let instance = Instance::new(&cfg.ipc.instance)?;
    let node = instance.node(Role::Controller)?;
    let ports = instance.controller_ports::<N>(&node, cfg.ipc.logger_buffer)?;
    let mut ctrl = ControllerNode::<N>::from_config(cfg)?;
    let rt = service::apply_rt_logged(cfg.rt.controller_priority, cfg.rt.controller_cpu, &cfg.rt)?;
    tracing::info!(
        "controller of instance {:?} ({:?} law): {}",
        instance.name(),
        cfg.controller.law,
        rt.describe()
    );
    let notify = service::SdNotify::from_env();
    service::mark_ready(&run_dir, "controller", &notify)?;
    // Fed once per loop iteration (≥ 20 Hz, states or not): a hung controller stops feeding it
    // and systemd restarts it while the plant holds its safe state.
    let mut watchdog = service::WatchdogFeeder::new(&notify);

    let mut compute = LatencyHistogram::new();
    let mut wake = LatencyHistogram::new();
    let mut timer_wakeup = LatencyHistogram::new();
    let wait = WaitStrategy::from_config(cfg);
    let steps = StepTrace::<CONTROLLER_STEPS>::from_env(cli.common.periods(cfg));
    let period_ns = fuzzyloop_engine::period_ns(cfg);
    // t_{k+1} of the last state answered: where the spin strategy expects the next one.
    let mut next_tick: Option<u64> = None;
    let (mut spin_total, mut spin_hits, mut spin_fallbacks) = (0u64, 0u64, 0u64);
    let mut last_answered: Option<StateSample<N>> = None;
    let mut received = 0u64;
    let mut skipped_total = 0u64;
    let mut seen_plant = false;
    let mut last_state_at = std::time::Instant::now();
    let mut last_liveness_check = std::time::Instant::now();
    let mut plants_lost = 0u64;
    let mut plant_ended = false;
    let mut stop_error: Option<String> = None;
    let cpu_start = service::process_cpu_seconds();
    let started = std::time::Instant::now();
    arm_pool();
    // Counting starts after the first command: iceoryx2 allocates once when a peer's port
    // first connects (connection setup, not the steady-state loop body).
    let mut allocations_before = allocation_count();
    let mut pool_before = pool_allocation_count();
    let mut counting = false;

    while !term.requested() {
        watchdog.feed(now_ns());
        // read: newest state (older ones are stale: their deadline has passed).
        let w = wait.wait_for_state(
            &mut StateLink {
                ports: &ports,
                node: &ctrl,
                last: last_answered.as_ref(),
            },
            next_tick,
            50_000_000,
        );
        let t_ready = if steps.on() { now_ns() } else { 0 };
        spin_total += w.spin_ns;
        if w.spin_hit {
            spin_hits += 1;
        } else if wait.spins() && w.spin_ns >= wait.spin_ns {
            spin_fallbacks += 1;
        }
        if let Some(late) = w.timer_wakeup_ns {
            timer_wakeup.record(late as i64);
        }
        let mut newest: Option<(StateSample<N>, fuzzyloop_ipc::SenderId)> = None;
        let mut skipped = 0u32;
        while let Some(s) = ports.try_receive_state()? {
            if newest.is_some() {
                skipped = skipped.saturating_add(1);
            }
            newest = Some(s);
        }
        let Some((state, from)) = newest else {
            let silent = last_state_at.elapsed().as_secs_f64();
            if let Some(limit) = cli.plant_timeout.filter(|_| received == 0) {
                if started.elapsed().as_secs_f64() > limit {
                    disarm_pool();
                    return Err(service::ExitStatusError {
                        code: service::EXIT_NO_PEER,
                        message: format!(
                            "no plant published a state on instance {:?} within {limit} s (--plant-timeout); start your plant (docs/interop.md \"Writing a plant\") with the same instance",
                            instance.name()
                        ),
                    }
                    .into());
                }
            }
            if seen_plant && plant_ended && silent > cli.peer_grace {
                // The plant finished: its last state said so.
                match cfg.ipc.on_plant_loss {
                    PlantLoss::Exit => break,
                    PlantLoss::Wait => {
                        seen_plant = false;
                        plants_lost += 1;
                        tracing::info!("the plant finished; waiting for a new one (ipc.on_plant_loss = \"wait\")");
                    }
                }
            }
            // Silence: ask iceoryx2 whether the plant died (a SIGKILL leaves its ports
            // registered). Off the loop's path: no state is due while the plant is silent.
            if seen_plant
                && !plant_ended
                && last_state_at.elapsed() > cfg.ipc.peer_timeout
                && last_liveness_check.elapsed() > cfg.ipc.peer_timeout
            {
                last_liveness_check = std::time::Instant::now();
                // Dead, or already cleaned up by a peer (gone without its END_OF_RUN state).
                // The registry read allocates; it runs only while no state is due, so it is not
                // counted as the loop body's.
                let before = allocation_count();
                let peer = instance.peer(&node, Role::Plant);
                allocations_before += allocation_count() - before;
                if peer != Peer::Alive {
                    plants_lost += 1;
                    match cfg.ipc.on_plant_loss {
                        PlantLoss::Exit => {
                            stop_error = Some(format!(
                                "the plant of instance {:?} died (no state for {silent:.1} s and {}); exiting (ipc.on_plant_loss = \"exit\"): restart the whole instance",
                                instance.name(),
                                if peer == Peer::Dead { "iceoryx2 reports its process dead" } else { "its node is gone without an end-of-run state" }
                            ));
                            break;
                        }
                        PlantLoss::Wait => {
                            seen_plant = false;
                            tracing::warn!("the plant died (no state for {silent:.1} s); waiting for a new one, which gets a fresh controller (ipc.on_plant_loss = \"wait\")");
                        }
                    }
                }
            }
            continue;
        };
        let t_recv = now_ns();
        received += 1 + skipped as u64;
        if steps.on() {
            steps.mark_at(state.header.seq, 0, t_ready);
            steps.mark_at(state.header.seq, 1, t_recv);
        }
        skipped_total += skipped as u64;

        // update: checks, trajectory, law (bounded work whatever the sample holds).
        let answer = ctrl.on_state_from(&state, from, t_recv, skipped);
        // Only a sample the node took for its plant's (header, clock, publisher) says the
        // plant is alive or ending: a stray one can neither hide a dead plant nor fake its end.
        if !matches!(
            answer,
            Answer::Refused(
                StateRefusal::Header(_)
                    | StateRefusal::OffClock { .. }
                    | StateRefusal::Foreign { .. }
            )
        ) {
            seen_plant = true;
            last_state_at = std::time::Instant::now();
            plant_ended = state.flags & fuzzyloop_samples::STATE_FLAG_END_OF_RUN != 0;
        }
        let mut c = match answer {
            Answer::Command(c) => {
                wake.record(t_recv as i64 - state.header.t_publish_ns as i64);
                next_tick = Some(state.t_tick_ns.saturating_add(period_ns));
                last_answered = Some(state);
                c
            }
            Answer::Safe(c) => c,
            // Counted by the node; nothing to send.
            Answer::Refused(_) => continue,
        };

        // write
        let t_pub = now_ns();
        c.compute_ns = t_pub - t_recv;
        c.header.t_publish_ns = t_pub;
        ports.publish_command(c)?;
        if steps.on() {
            steps.mark_at(c.header.seq, 2, t_pub);
            steps.mark(c.header.seq, 3);
        }
        if !wait.spins() {
            // The event strategy has no sleep before the state comes: loan the next command's
            // sample now, off the response path (after the step trace's mark of the send).
            ports.preloan_command();
        }
        if w.spin_hit {
            // Off the response path: the state's wake-up was not needed, consume it.
            ports.drain_state_events();
        }
        compute.record((t_pub - t_recv) as i64);
        if !counting {
            counting = true;
            allocations_before = allocation_count();
            pool_before = pool_allocation_count();
        }
    }
    let loop_allocations = allocation_count() - allocations_before;
    let loop_pool_allocations = pool_allocation_count() - pool_before;
    disarm_pool();
    steps.finish("controller", CONTROLLER_STEP_NAMES);
    let wall = started.elapsed().as_secs_f64();
    let cpu = service::process_cpu_seconds() - cpu_start;
    let k = *ctrl.counters();
    let s = ControllerSummary {
        role: "controller".into(),
        instance: instance.name().into(),
        build: fuzzyloop_ipc::build_id().into(),
        dof: N,
        law: format!("{:?}", cfg.controller.law).to_lowercase(),
        states_received: received,
        states_skipped: skipped_total,
        commands_published: ctrl.published(),
        answered: k.answered,
        non_finite_states: k.non_finite_states,
        no_velocity_states: k.no_velocity_states,
        refused_header: k.header_refused,
        refused_stale: k.stale_refused,
        refused_off_clock: k.off_clock_refused,
        catching_up: k.catching_up,
        caught_up_periods: k.caught_up_periods,
        plant_restarts: k.plant_restarts,
        refused_foreign: k.foreign_refused,
        joins: k.joins,
        plants_lost,
        over_gain_limit_periods: k.over_gain_limit,
        adaptation_frozen_periods: k.adaptation_frozen,
        loop_allocations,
        loop_pool_allocations,
        wait: summary::WaitSummary::new(wait, spin_total, spin_hits, spin_fallbacks, wall),
        wall_time_s: wall,
        cpu_time_s: cpu,
        rt,
        latency_ns: ControllerLatency {
            compute: compute.percentiles(),
            state_to_wake: wake.percentiles(),
            timer_wakeup: timer_wakeup.percentiles(),
        },
        final_bounds: ctrl.core().law().bound_estimates(),
        error: stop_error.clone(),
    };
    let path = summary::write(&run_dir, "controller", &s).context("writing controller summary")?;
    let histograms = serde_json::json!({
        "unit": "ns",
        "compute": compute.buckets(),
        "timer_wakeup": timer_wakeup.buckets(),
    });
    summary::write(&run_dir, "controller-histograms", &histograms)
        .context("writing controller histograms")?;
    let refused = k.header_refused + k.stale_refused + k.off_clock_refused + k.foreign_refused;
    eprintln!(
        "controller: {received} states, {} commands, {skipped_total} skipped, {refused} refused, compute p50/p99/max {}/{}/{} ns, CPU {:.1} % of wall, loop allocations {loop_allocations} ({})",
        ctrl.published(),
        s.latency_ns.compute.p50,
        s.latency_ns.compute.p99,
        s.latency_ns.compute.max,
        100.0 * cpu / wall.max(1e-9),
        path.display()
    );
    if let Some(e) = stop_error {
        anyhow::bail!(e);
    }
    Ok(())
}
