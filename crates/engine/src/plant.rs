//! The plant side of one period (paper.md §5 step 6, plant half, and the loop's safety
//! policy): the [`Arbiter`] decides which u is commanded over [t_{k−1}, t_k) — the command the
//! controller sent for period k−1 if it passed every check, else the last valid one held, else
//! u = 0 after `rt.watchdog_periods` misses — and hands it to the drive
//! (`fuzzyloop_plant::hil::Drive`: transport delay, the drive's own torque limit, slew rate,
//! current lag), whose torque [`PlantNode`] applies to the model within a substep budget; the
//! sensor (`fuzzyloop_plant::hil::Sensor`: encoder, noise, tachometer) then measures x_k.
//!
//! This is the one place the period's order and its miss policy are written; the offline
//! simulator, the plant process, the stall test and the benches all run it.

use crate::model::{build_plant, DynPlant};
use crate::BuildError;
use fuzzyloop_config::ValidConfig;
use fuzzyloop_plant::hil::{Drive, Sensor};
use fuzzyloop_plant::StepReport;
use fuzzyloop_samples::{
    CommandSample, HeaderMismatch, SenderId, StateSample, STATE_FLAG_COMMAND_MISSED,
    STATE_FLAG_COMMAND_REFUSED, STATE_FLAG_DRIVE_LIMITED, STATE_FLAG_FOREIGN_COMMAND,
    STATE_FLAG_PLANT_FAULT, STATE_FLAG_SAFE_STATE, STATE_FLAG_SENSOR_MODEL,
    STATE_FLAG_SUBSTEP_BUDGET, STATE_FLAG_VELOCITY_NOT_SENT,
};
use nalgebra::SVector;

/// What the arbiter made of one offered command sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Offer {
    /// The command for the awaited period: it will be applied.
    Accepted,
    /// For another period (late, early or a duplicate): ignored, counted.
    OtherPeriod {
        /// Its seq.
        seq: u64,
    },
    /// The awaited period's command, but published after its deadline: ignored, counted as
    /// late (the period is a miss).
    Late,
    /// Refused, counted: never applied.
    Refused(CommandRefusal),
}

/// Why a command sample was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandRefusal {
    /// Another sample layout or version.
    Header(HeaderMismatch),
    /// A command value is NaN or infinite.
    NonFinite,
    /// From another publisher than the controller the plant is bound to.
    ForeignSender(SenderId),
}

/// The arbiter's decision for one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied<const N: usize> {
    /// u the drive applied over the period [Nm]: the decided command after the drive's delay,
    /// limit, slew rate and current lag (with all of these off but the limit: the command
    /// clamped at `plant.drive_limit`).
    pub u: [f64; N],
    /// STATE_FLAG_* bits of the decision.
    pub flags: u32,
}

/// Counters of the arbiter.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ArbiterCounters {
    /// Periods without a valid command for them (deadline misses).
    pub misses: u64,
    /// Longest run of consecutive misses.
    pub max_consecutive_misses: u64,
    /// Times the watchdog put the plant in the safe state (u = 0).
    pub safe_state_entries: u64,
    /// Periods spent in the safe state.
    pub safe_state_periods: u64,
    /// Samples for another period than the awaited one (late or duplicate).
    pub other_period: u64,
    /// Samples refused for their header.
    pub refused_header: u64,
    /// Samples refused for a non-finite value.
    pub refused_non_finite: u64,
    /// Samples for the awaited period published after its deadline.
    pub late: u64,
    /// Periods the drive clamped u at `plant.drive_limit`.
    pub drive_limited: u64,
    /// Samples refused for their sender (not the bound controller).
    pub refused_sender: u64,
    /// Times the plant bound itself to a new controller (the first one, and each one that
    /// took over while the plant was in the safe state: a restarted controller).
    pub controller_binds: u64,
}

impl ArbiterCounters {
    /// All refused command samples.
    pub fn refused(&self) -> u64 {
        self.refused_header + self.refused_non_finite + self.refused_sender
    }
}

/// Hold-last, watchdog, safe state, every check on a command sample, and the drive that
/// turns the decision into torque (delay, limit, slew, lag).
#[derive(Debug, Clone)]
pub struct Arbiter<const N: usize> {
    watchdog: u64,
    drive: Drive<N>,
    held: [f64; N],
    pending: Option<[f64; N]>,
    refused_since_decision: bool,
    foreign_since_decision: bool,
    non_finite_since_decision: bool,
    bound: Option<SenderId>,
    consecutive: u64,
    in_safe_state: bool,
    counters: ArbiterCounters,
}

impl<const N: usize> Arbiter<N> {
    /// An arbiter that applies u = 0 after `watchdog_periods` consecutive misses and clamps
    /// at `drive_limit` [Nm], with an otherwise ideal drive.
    pub fn new(watchdog_periods: u32, drive_limit: [f64; N]) -> Self {
        Self::with_drive(watchdog_periods, Drive::limit_only(drive_limit))
    }

    /// The same with the drive model `drive`.
    pub fn with_drive(watchdog_periods: u32, drive: Drive<N>) -> Self {
        Self {
            watchdog: watchdog_periods.max(1) as u64,
            drive,
            held: [0.0; N],
            pending: None,
            refused_since_decision: false,
            foreign_since_decision: false,
            non_finite_since_decision: false,
            bound: None,
            consecutive: 0,
            in_safe_state: false,
            counters: ArbiterCounters::default(),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> &ArbiterCounters {
        &self.counters
    }

    /// True while the watchdog holds u = 0.
    pub fn in_safe_state(&self) -> bool {
        self.in_safe_state
    }

    /// True once the command for the awaited period is in.
    pub fn has_pending(&self) -> bool {
        self.pending.is_some()
    }

    /// The controller the plant takes commands from, once bound.
    pub fn bound_sender(&self) -> Option<SenderId> {
        self.bound
    }

    /// [`offer`](Self::offer) a sample from publisher `sender`. The plant binds to the first
    /// sender and refuses every other one (counted, flagged `FOREIGN_COMMAND`) — unless it is
    /// in the safe state, i.e. the bound controller has been silent for `rt.watchdog_periods`:
    /// then the new sender is a restarted controller and the plant binds to it. (iceoryx2
    /// admits one command publisher at a time, so two live senders mean a foreign program.)
    pub fn offer_from(
        &mut self,
        c: &CommandSample<N>,
        sender: SenderId,
        awaited: u64,
        deadline_ns: u64,
    ) -> Offer {
        match self.bound {
            Some(b) if b == sender => self.offer(c, awaited, deadline_ns),
            Some(_) if !self.in_safe_state => {
                self.counters.refused_sender += 1;
                self.refused_since_decision = true;
                self.foreign_since_decision = true;
                Offer::Refused(CommandRefusal::ForeignSender(sender))
            }
            // Unbound, or the bound controller silent into the safe state: a sender is bound
            // only by a command that passes every check (a stray sample binds nothing).
            _ => {
                let offer = self.offer(c, awaited, deadline_ns);
                if offer == Offer::Accepted {
                    self.bound = Some(sender);
                    self.counters.controller_binds += 1;
                }
                offer
            }
        }
    }

    /// Offer a received sample while waiting for the command of period `awaited`, whose
    /// deadline is `deadline_ns` (its t_publish_ns must not be later). Nothing the sample
    /// holds can make this loop or allocate.
    pub fn offer(&mut self, c: &CommandSample<N>, awaited: u64, deadline_ns: u64) -> Offer {
        if let Err(m) = c.header.check::<N>() {
            self.counters.refused_header += 1;
            self.refused_since_decision = true;
            return Offer::Refused(CommandRefusal::Header(m));
        }
        if c.header.seq != awaited || self.pending.is_some() {
            self.counters.other_period += 1;
            return Offer::OtherPeriod { seq: c.header.seq };
        }
        if !c.command.iter().all(|v| v.is_finite()) {
            self.counters.refused_non_finite += 1;
            self.refused_since_decision = true;
            self.non_finite_since_decision = true;
            return Offer::Refused(CommandRefusal::NonFinite);
        }
        if c.header.t_publish_ns > deadline_ns {
            self.counters.late += 1;
            return Offer::Late;
        }
        self.pending = Some(c.command);
        Offer::Accepted
    }

    /// Decide u for the period that just ended: the accepted command, else hold the last
    /// one (a miss), else u = 0 once `watchdog_periods` misses are consecutive; then the
    /// drive turns it into the torque applied (delayed, clamped and flagged, slewed, lagged).
    pub fn decide(&mut self) -> Applied<N> {
        let mut flags = 0;
        if core::mem::take(&mut self.refused_since_decision) {
            flags |= STATE_FLAG_COMMAND_REFUSED;
        }
        if core::mem::take(&mut self.foreign_since_decision) {
            flags |= STATE_FLAG_FOREIGN_COMMAND;
        }
        let non_finite = core::mem::take(&mut self.non_finite_since_decision);
        match self.pending.take() {
            Some(u) => {
                self.held = u;
                self.consecutive = 0;
                self.in_safe_state = false;
            }
            None => {
                let c = &mut self.counters;
                c.misses += 1;
                self.consecutive += 1;
                c.max_consecutive_misses = c.max_consecutive_misses.max(self.consecutive);
                flags |= STATE_FLAG_COMMAND_MISSED;
                if non_finite {
                    // The drive refuses a non-finite command as a real drive faults on one:
                    // u = 0 from this period on (not the last command held, as on a plain
                    // miss), until a valid command comes.
                    self.held = [0.0; N];
                }
                if self.consecutive >= self.watchdog {
                    if !self.in_safe_state {
                        c.safe_state_entries += 1;
                    }
                    self.in_safe_state = true;
                    self.held = [0.0; N];
                }
            }
        }
        if self.in_safe_state {
            flags |= STATE_FLAG_SAFE_STATE;
            self.counters.safe_state_periods += 1;
        }
        let out = self.drive.step(self.held);
        if out.limited {
            flags |= STATE_FLAG_DRIVE_LIMITED;
            self.counters.drive_limited += 1;
        }
        Applied { u: out.u, flags }
    }
}

/// Counters of the plant model's integration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ModelCounters {
    /// Periods integrated.
    pub periods: u64,
    /// Periods whose substep count hit `timing.max_substeps`.
    pub budget_hit: u64,
    /// Periods whose step was refused (non-finite result; state kept).
    pub faults: u64,
    /// Most substeps one period took.
    pub max_substeps: u32,
}

/// The plant as a node of the loop: arbiter (with the drive) + model + sensor.
pub struct PlantNode<const N: usize> {
    model: DynPlant<N>,
    arbiter: Arbiter<N>,
    sensor: Sensor,
    period: f64,
    substeps: u32,
    max_substeps: u32,
    counters: ModelCounters,
    /// How the period waits for command k (`rt.wait`).
    pub(crate) wait: crate::WaitStrategy,
    /// Periods of the current [`run`](Self::run) (its last state carries END_OF_RUN).
    pub(crate) planned_periods: u64,
    /// The last period waited for a command until its deadline, the next tick: when that
    /// wait returned (the next period's wake-up; it slept for its tick in the wait).
    pub(crate) woke_at_deadline: Option<u64>,
}

impl<const N: usize> PlantNode<N> {
    /// Build from a validated config whose plant has n = N.
    pub fn from_config(cfg: &ValidConfig) -> Result<Self, BuildError> {
        crate::check_dof::<N>(cfg)?;
        let drive_limit = cfg.plant.drive_limit::<N>()?;
        // The models integrate with a step in f64 seconds: Ts as f64, derived once here.
        let ts = cfg.timing.period.as_secs_f64();
        let drive =
            Drive::new(cfg.plant.drive_params()?, drive_limit, ts).map_err(BuildError::Hil)?;
        Ok(Self {
            model: build_plant::<N>(cfg)?,
            arbiter: Arbiter::with_drive(cfg.rt.watchdog_periods, drive),
            sensor: Sensor::new(cfg.plant.sensor_params()?).map_err(BuildError::Hil)?,
            period: ts,
            substeps: cfg.timing.substeps,
            max_substeps: cfg.timing.max_substeps,
            counters: ModelCounters::default(),
            wait: crate::WaitStrategy::from_config(cfg),
            planned_periods: u64::MAX,
            woke_at_deadline: None,
        })
    }

    /// The wait strategy of its period.
    pub fn wait_strategy(&self) -> crate::WaitStrategy {
        self.wait
    }

    /// The arbiter (offer commands to it while waiting).
    pub fn arbiter(&mut self) -> &mut Arbiter<N> {
        &mut self.arbiter
    }

    /// The arbiter's counters.
    pub fn arbiter_counters(&self) -> &ArbiterCounters {
        self.arbiter.counters()
    }

    /// The integrator's counters.
    pub fn model_counters(&self) -> &ModelCounters {
        &self.counters
    }

    /// True while the watchdog holds u = 0.
    pub fn in_safe_state(&self) -> bool {
        self.arbiter.in_safe_state()
    }

    /// Close the period that ends now: decide u, advance x_{k−1} → x_k under it. Returns the
    /// applied decision with the integrator's flags added.
    pub fn advance(&mut self) -> Applied<N> {
        let mut applied = self.arbiter.decide();
        let r: StepReport = self.model.step(
            &SVector::from(applied.u),
            self.period,
            self.substeps,
            self.max_substeps,
        );
        let c = &mut self.counters;
        c.periods += 1;
        c.max_substeps = c.max_substeps.max(r.substeps);
        if r.budget_hit {
            c.budget_hit += 1;
            applied.flags |= STATE_FLAG_SUBSTEP_BUDGET;
        }
        if r.fault {
            c.faults += 1;
            applied.flags |= STATE_FLAG_PLANT_FAULT;
        }
        applied
    }

    /// x_k as a state sample of period `k` (timestamps and header time left to the caller):
    /// the sensor's measurement for the controller, the model's truth for the log. Call once
    /// per period: each call draws the sensor's noise.
    pub fn measure(&mut self, k: u64, applied: &Applied<N>) -> StateSample<N> {
        let mut s = StateSample::<N>::zeroed(k);
        s.true_position = self.model.position().into();
        s.true_velocity = self.model.velocity().into();
        let m = self.sensor.measure(&s.true_position, &s.true_velocity);
        s.position = m.position;
        s.flags = applied.flags;
        match m.velocity {
            Some(v) => s.velocity = v,
            None => s.flags |= STATE_FLAG_VELOCITY_NOT_SENT,
        }
        if self.sensor.params().is_active() {
            s.flags |= STATE_FLAG_SENSOR_MODEL;
        }
        s.friction = self.model.friction().into();
        s.applied_command = applied.u;
        s.misses_total = self.arbiter.counters().misses;
        s
    }
}
