//! Write your own controller for a fuzzyloop plant (docs/interop.md "Writing a controller").
//!
//! Implement [`Controller::on_state`] — x_k in, u_k out — and hand it to [`run`]: it joins the
//! instance as its controller (the role's lock, so fuzzyloop's own controller cannot run
//! beside it), waits for each state on the state event, checks its header (version, n), binds
//! to the first plant that publishes (samples of any other publisher are refused and counted
//! while the bound one is alive), answers non-finite states with u = 0 (`SAFE_ANSWER`) without
//! calling you, stamps the command's header, times and `publish_index`, sets
//! `COMMAND_FLAG_EXTERNAL_LAW`, publishes it, wakes the plant, and returns after the plant's
//! `END_OF_RUN` state. The command goes out on the same iceoryx2 streams fuzzyloop's own
//! controller uses, so the plant binds to it and checks it exactly as it does its own.
//!
//! ```no_run
//! use fuzzyloop_client::{run, Command, Controller, Options, State};
//! struct Zero;
//! impl Controller<1> for Zero {
//!     fn on_state(&mut self, _x: &State<1>) -> Command<1> {
//!         Command::torque([0.0])
//!     }
//! }
//! let stats = run(&Options::new("fuzzyloop"), &mut Zero).expect("the loop ran");
//! println!("{} commands", stats.commands);
//! ```

use fuzzyloop_ipc::{
    ControllerPorts, Instance, InstanceError, NodeError, PortsError, ReceiveError, Role, SendError,
};
use fuzzyloop_samples::{
    CommandSample, HeaderMismatch, SenderId, StateSample, COMMAND_FLAG_EXTERNAL_LAW,
    COMMAND_FLAG_SAFE_ANSWER, STATE_FLAG_END_OF_RUN,
};
use std::time::{Duration, Instant};

pub use fuzzyloop_config::{Config, ValidConfig};
pub use fuzzyloop_ipc::Peer;

mod reference;
pub use reference::{Desired, Reference, ReferenceError};

/// x_k as the plant measured it: what a controller may use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State<const N: usize> {
    /// Period index k (the plant's clock: t_k = t_0 + k·Ts).
    pub k: u64,
    /// Scheduled tick t_k, CLOCK_MONOTONIC [ns].
    pub t_tick_ns: u64,
    /// q_k [rad].
    pub position: [f64; N],
    /// q̇_k [rad/s] (0 with `STATE_FLAG_VELOCITY_NOT_SENT`).
    pub velocity: [f64; N],
    /// `STATE_FLAG_*` of the period that ended at t_k.
    pub flags: u32,
}

/// u_k and the reference it tracked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command<const N: usize> {
    /// u_k [N·m].
    pub u: [f64; N],
    /// q_d(t_k) the law tracked [rad]: the run's tracking error is q − this (0: none).
    pub desired_position: [f64; N],
    /// q̇_d(t_k) [rad/s].
    pub desired_velocity: [f64; N],
}

impl<const N: usize> Command<N> {
    /// u without a reference.
    pub fn torque(u: [f64; N]) -> Self {
        Self {
            u,
            desired_position: [0.0; N],
            desired_velocity: [0.0; N],
        }
    }
}

/// A law outside fuzzyloop.
pub trait Controller<const N: usize> {
    /// u_k for x_k. Called once per state, in period order; must return within the period
    /// (the plant's deadline is t_k + Ts, docs/interop.md "Timing").
    fn on_state(&mut self, x: &State<N>) -> Command<N>;
}

/// Where and how long to wait.
#[derive(Debug, Clone)]
pub struct Options {
    /// Instance name (`--instance` of `fuzzyloop run`).
    pub instance: String,
    /// `ipc.logger_buffer` of the run's config (the streams' buffer bound).
    pub logger_buffer: usize,
    /// How long to wait for the plant's first state.
    pub plant_timeout: Duration,
    /// Silence after which the bound plant counts as gone and another publisher may be taken.
    pub rebind_after: Duration,
}

impl Options {
    /// The defaults for `instance`: the default config's buffer, 30 s for the plant.
    pub fn new(instance: &str) -> Self {
        Self {
            instance: instance.into(),
            logger_buffer: ValidConfig::default().ipc.logger_buffer,
            plant_timeout: Duration::from_secs(30),
            rebind_after: Duration::from_millis(10),
        }
    }

    /// With the buffer and the rebind silence (`rt.watchdog_periods` periods) of `cfg`.
    pub fn with_config(mut self, cfg: &ValidConfig) -> Self {
        self.logger_buffer = cfg.ipc.logger_buffer;
        self.rebind_after = cfg
            .timing
            .period
            .checked_mul(cfg.rt.watchdog_periods.max(1))
            .unwrap_or(Duration::MAX);
        self
    }
}

/// The controller's real-time settings of the run's config for this process (best effort):
/// `rt.controller_priority` (SCHED_FIFO), `rt.controller_cpu`, `rt.lock_memory`,
/// `rt.cpu_dma_latency_us` — what fuzzyloop's own controller applies, so that yours runs
/// under the same conditions. What could not be applied is in the report's `warnings`.
pub fn apply_realtime(cfg: &ValidConfig) -> Result<fuzzyloop_rt::RtReport, fuzzyloop_rt::RtError> {
    fuzzyloop_rt::apply_rt(&fuzzyloop_rt::RtRequest {
        priority: cfg.rt.controller_priority,
        cpu: usize::try_from(cfg.rt.controller_cpu).ok(),
        lock_memory: cfg.rt.lock_memory,
        cpu_dma_latency_us: cfg.rt.cpu_dma_latency_us.us(),
        require: false,
    })
}

/// What went wrong; each says what to do.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The instance name or this user's domain is unusable.
    #[error(transparent)]
    Instance(#[from] InstanceError),
    /// Joining the instance failed: another controller runs, or the node cannot be made.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The instance's services refuse this peer (another n, another sample version...).
    #[error(transparent)]
    Ports(#[from] PortsError),
    /// A send on the loop's path failed.
    #[error(transparent)]
    Send(#[from] SendError),
    /// A receive on the loop's path failed.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// No plant published within [`Options::plant_timeout`].
    #[error("no plant published a state on instance {instance:?} within {secs:.1} s: start the plant (`fuzzyloop run --controller external --instance {instance}`) or check --instance")]
    NoPlant {
        /// Instance.
        instance: String,
        /// The timeout.
        secs: f64,
    },
    /// The bound plant stopped publishing without its END_OF_RUN state.
    #[error("the plant of instance {instance:?} went silent for {secs:.1} s without its end-of-run state")]
    PlantLost {
        /// Instance.
        instance: String,
        /// Silence.
        secs: f64,
    },
}

/// Counters of a [`run`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Commands published.
    pub commands: u64,
    /// States answered with u = 0 without calling the controller (not finite), or whose
    /// answer was not finite.
    pub safe_answers: u64,
    /// States refused for their header (another version or n).
    pub refused_header: u64,
    /// States refused for their publisher (not the bound plant).
    pub refused_foreign: u64,
    /// States refused as older than one already answered.
    pub refused_stale: u64,
    /// States dropped because a newer one was queued (the controller was behind).
    pub skipped: u64,
}

fn finite<const N: usize>(v: &[f64; N]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Why a state is not answered.
enum Refusal {
    Header,
    Foreign,
    Stale,
}

/// The binding rules of a controller: the first publisher, refusing others while it is alive.
struct Binding {
    bound: Option<(SenderId, Instant)>,
    next_k: u64,
    rebind_after: Duration,
}

impl Binding {
    fn check<const N: usize>(&mut self, s: &StateSample<N>, from: SenderId) -> Result<(), Refusal> {
        s.header
            .check::<N>()
            .map_err(|_: HeaderMismatch| Refusal::Header)?;
        match self.bound {
            // A seq of 0 is the same plant restarted on a new clock: taken.
            Some((b, _)) if b == from && s.header.seq < self.next_k && s.header.seq != 0 => {
                return Err(Refusal::Stale);
            }
            Some((b, _)) if b == from => {}
            Some((_, last)) if last.elapsed() < self.rebind_after => return Err(Refusal::Foreign),
            _ => {}
        }
        self.bound = Some((from, Instant::now()));
        self.next_k = s.header.seq + 1;
        Ok(())
    }
}

/// Run `ctrl` as the controller of `opts.instance` until the plant's END_OF_RUN state (then
/// `Ok`), a timeout, or an IPC error: [`Client::connect`] then [`Client::run`].
pub fn run<const N: usize, C: Controller<N>>(
    opts: &Options,
    ctrl: &mut C,
) -> Result<Stats, ClientError> {
    Client::<N>::connect(opts)?.run(ctrl)
}

/// A controller's place in an instance: its node (holding the controller role) and ports.
pub struct Client<const N: usize> {
    instance: Instance,
    ports: ControllerPorts<N>,
    // Dropped after the ports.
    _node: fuzzyloop_ipc::RoleNode,
    opts: Options,
}

impl<const N: usize> Client<N> {
    /// Join `opts.instance` as its controller: fails when another controller holds the role,
    /// or the instance's streams are of another n or sample version (the error names both).
    pub fn connect(opts: &Options) -> Result<Self, ClientError> {
        // Any build of the loop: a peer is bound by the wire contract, not by our commit.
        let instance = Instance::new(&opts.instance)?.any_build();
        // A peer never creates the loop's services (they carry the loop's n and version):
        // wait until `fuzzyloop run` (its logger and plant) has made them, then open them.
        let started = Instant::now();
        // The events too: the plant makes them, and a peer of another build that made one
        // first would be refused by the plant (it requires its own build of its services).
        use fuzzyloop_ipc::service::{COMMAND, COMMAND_EVENT, STATE, STATE_EVENT};
        let want = [STATE, COMMAND, STATE_EVENT, COMMAND_EVENT]
            .map(|w| format!("fuzzyloop/{}/{w}", opts.instance));
        while !want.iter().all(|w| instance.services().contains(w)) {
            if started.elapsed() > opts.plant_timeout {
                return Err(ClientError::NoPlant {
                    instance: opts.instance.clone(),
                    secs: opts.plant_timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let node = instance.node(Role::Controller)?;
        let ports = instance.controller_ports::<N>(&node, opts.logger_buffer)?;
        Ok(Self {
            instance,
            ports,
            _node: node,
            opts: opts.clone(),
        })
    }

    /// Answer every state with `ctrl` until the plant's END_OF_RUN state.
    pub fn run<C: Controller<N>>(&mut self, ctrl: &mut C) -> Result<Stats, ClientError> {
        serve(&self.instance, &self.ports, &self.opts, ctrl)
    }
}

fn serve<const N: usize, C: Controller<N>>(
    instance: &Instance,
    ports: &ControllerPorts<N>,
    opts: &Options,
    ctrl: &mut C,
) -> Result<Stats, ClientError> {
    let mut stats = Stats::default();
    let mut binding = Binding {
        bound: None,
        next_k: 0,
        rebind_after: opts.rebind_after,
    };
    let started = Instant::now();
    let mut last_state: Option<Instant> = None;
    let mut publish_index = 0u64;
    loop {
        ports.wait_state_event(Duration::from_millis(50));
        // The newest state only: older ones are past their deadline.
        let mut newest: Option<(StateSample<N>, SenderId, u64)> = None;
        let mut skipped = 0u32;
        while let Some((s, from)) = ports.try_receive_state()? {
            let t_recv = fuzzyloop_now_ns();
            match binding.check(&s, from) {
                Ok(()) => {
                    if newest.is_some() {
                        skipped += 1;
                    }
                    newest = Some((s, from, t_recv));
                }
                Err(Refusal::Header) => stats.refused_header += 1,
                Err(Refusal::Foreign) => stats.refused_foreign += 1,
                Err(Refusal::Stale) => stats.refused_stale += 1,
            }
        }
        let Some((s, _, t_recv)) = newest else {
            match last_state {
                None if started.elapsed() > opts.plant_timeout => {
                    return Err(ClientError::NoPlant {
                        instance: instance.name().into(),
                        secs: opts.plant_timeout.as_secs_f64(),
                    })
                }
                Some(t) if t.elapsed() > opts.plant_timeout => {
                    return Err(ClientError::PlantLost {
                        instance: instance.name().into(),
                        secs: t.elapsed().as_secs_f64(),
                    })
                }
                _ => continue,
            }
        };
        last_state = Some(Instant::now());
        stats.skipped += u64::from(skipped);
        let mut c = CommandSample::<N>::zeroed(s.header.seq);
        c.t_state_publish_ns = s.header.t_publish_ns;
        c.t_receive_ns = t_recv;
        c.skipped_states = skipped;
        c.publish_index = publish_index;
        c.flags = COMMAND_FLAG_EXTERNAL_LAW;
        if finite(&s.position) && finite(&s.velocity) {
            let x = State {
                k: s.header.seq,
                t_tick_ns: s.t_tick_ns,
                position: s.position,
                velocity: s.velocity,
                flags: s.flags,
            };
            let out = ctrl.on_state(&x);
            if finite(&out.u) && finite(&out.desired_position) && finite(&out.desired_velocity) {
                c.command = out.u;
                c.desired_position = out.desired_position;
                c.desired_velocity = out.desired_velocity;
            } else {
                // A NaN from the law would be refused by the plant: send the safe answer.
                c.flags |= COMMAND_FLAG_SAFE_ANSWER;
                stats.safe_answers += 1;
            }
        } else {
            c.flags |= COMMAND_FLAG_SAFE_ANSWER;
            stats.safe_answers += 1;
        }
        let t_pub = fuzzyloop_now_ns();
        c.compute_ns = t_pub.saturating_sub(t_recv);
        c.header.t_publish_ns = t_pub;
        ports.publish_command(c)?;
        publish_index += 1;
        stats.commands += 1;
        if s.flags & STATE_FLAG_END_OF_RUN != 0 {
            return Ok(stats);
        }
    }
}

/// CLOCK_MONOTONIC [ns], the clock of every timestamp in the samples.
fn fuzzyloop_now_ns() -> u64 {
    fuzzyloop_rt::now_ns()
}
