//! The controller side of one period (paper.md §5 steps 1–3, 5 and the filter half of 6):
//! [`ControllerCore`] is trajectory + law; [`ControllerNode`] puts the trust boundary in front
//! of it — every state sample is checked (header, period index against the plant's clock,
//! finiteness) before it can drive the law or a loop count — and turns the result into a
//! [`CommandSample`].

use crate::known::KnownPart;
use crate::BuildError;
use fuzzyloop_config::{LawKind, ValidConfig};
use fuzzyloop_control::velocity::VelocityEstimator;
use fuzzyloop_control::{
    ControlInput, ControlLaw, ControlOutput, DesiredJoints, LawContext, LawFamily,
};
use fuzzyloop_samples::{
    CommandSample, HeaderMismatch, SenderId, StateSample, COMMAND_FLAG_ADAPTATION_FROZEN,
    COMMAND_FLAG_OVER_GAIN_LIMIT, COMMAND_FLAG_SAFE_ANSWER, COMMAND_FLAG_SATURATED,
    STATE_FLAG_COMMAND_MISSED, STATE_FLAG_SAFE_STATE, STATE_FLAG_VELOCITY_NOT_SENT,
};
use fuzzyloop_trajectory::{Reference, TrajectoryFilter};
use nalgebra::SVector;

/// Compile-time rule capacity of the controller's FLS (= `fuzzyloop_control::MAX_RULES`).
pub const RULE_CAPACITY: usize = fuzzyloop_control::MAX_RULES;

macro_rules! laws {
    ($($table:ident : $var:ident => $fam:ty;)*) => {
        /// The configured law, one variant per registered law (generated from the registry,
        /// `fuzzyloop_config::control_laws!`), as an enum so that the task holds it by value
        /// (no allocation, no dynamic dispatch in the loop).
        #[derive(Debug, Clone, Copy)]
        // Held by value on purpose: boxing the large variant would put a heap pointer in the
        // loop.
        #[allow(clippy::large_enum_variant)]
        pub enum Law<const N: usize> {
            $(
                #[doc = concat!("`controller.law = \"", stringify!($table), "\"`.")]
                $var(<$fam as LawFamily>::Law<N, KnownPart<N>>),
            )*
        }

        impl<const N: usize> Law<N> {
            /// The law `cfg` selects, with the configured known model, for n = N.
            fn from_config(cfg: &ValidConfig, ctx: LawContext<N, KnownPart<N>>) -> Result<Self, BuildError> {
                let c = &cfg.controller;
                let table = |e: fuzzyloop_params::ParamError| {
                    BuildError::Param(e.within(&format!("controller.{}", c.law.name())))
                };
                Ok(match c.law {
                    $(
                        LawKind::$var => Self::$var(match &c.$table {
                            Some(p) => <$fam as LawFamily>::build::<N, KnownPart<N>>(p, ctx),
                            None => <$fam as LawFamily>::build::<N, KnownPart<N>>(&Default::default(), ctx),
                        }.map_err(table)?),
                    )*
                })
            }

            #[inline]
            fn update(&mut self, input: &ControlInput<N>, adapt: bool) -> ControlOutput<N> {
                match self {
                    $(Self::$var(l) => ControlLaw::update(l, input, adapt),)*
                }
            }

            /// (ρ̂, ε̂) of a law that estimates them; (0, 0) otherwise.
            pub fn bound_estimates(&self) -> (f64, f64) {
                match self {
                    $(Self::$var(l) => ControlLaw::bound_estimates(l),)*
                }
            }

            /// Whether the law freezes its adaptation on a period after a miss.
            pub fn freezes_adaptation_on_miss(&self) -> bool {
                match self {
                    $(Self::$var(l) => l.freezes_adaptation_on_miss(),)*
                }
            }
        }
    };
}

fuzzyloop_config::control_laws!(laws);

/// What the controller is given of x_k: the content of a state sample it trusts (measured
/// q_k; q̇_k measured or estimated from the measured positions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement<const N: usize> {
    /// q_k
    pub position: SVector<f64, N>,
    /// q̇_k
    pub velocity: SVector<f64, N>,
}

/// One controller period's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerStep<const N: usize> {
    /// q_d, q̇_d, q̈_d at t_k.
    pub desired: DesiredJoints<N>,
    /// u_k and diagnostics.
    pub output: ControlOutput<N>,
}

/// Trajectory and law. The trajectory is a function of the period index k, so a controller
/// that missed states catches up and stays on the plant's clock.
#[derive(Debug, Clone)]
pub struct ControllerCore<const N: usize> {
    law: Law<N>,
    filters: [TrajectoryFilter; N],
    references: [Reference; N],
    /// `controller.velocity`: None = use the q̇ the plant sends.
    velocity: Option<VelocityEstimator<N>>,
    period: f64,
    next_k: u64,
    /// After a [`join`](Self::join): (t_join, q − r at t_join per joint), blended out.
    join: Option<(f64, [f64; N])>,
}

/// Time constant with which a joining controller's reference offset q − r decays [s]: the
/// reference then moves at most |Δ|/τ faster than its own speed (a 1 s blend for an offset of
/// a fraction of a radian, against the paper reference's own 1.26 rad/s).
pub const JOIN_BLEND_S: f64 = 1.0;

impl<const N: usize> ControllerCore<N> {
    /// Build from a validated config whose plant has n = N (the config's builders check
    /// each parameter set; see `fuzzyloop_config`).
    pub fn from_config(cfg: &ValidConfig) -> Result<Self, BuildError> {
        crate::check_dof::<N>(cfg)?;
        let c = &cfg.controller;
        // The laws' discrete-time formulas take Ts in f64 seconds, derived once here.
        let ts = cfg.timing.period.as_secs_f64();
        let law = Law::from_config(
            cfg,
            LawContext {
                known: KnownPart::<N>::from_config(cfg)?,
                u_limit: c.output_limit::<N>()?,
                period: ts,
            },
        )?;
        let t = &cfg.trajectory;
        let poles = t.poles()?;
        let references = t.references::<N>()?;
        let mut filters =
            [TrajectoryFilter::new(poles.a, poles.b, ts).map_err(BuildError::Trajectory)?; N];
        // The trajectory starts where the plant starts, at rest.
        for (j, f) in filters.iter_mut().enumerate() {
            *f = f.with_initial_state(cfg.plant.initial_position[j], 0.0);
        }
        let velocity = c
            .velocity_estimation()?
            .map(|e| VelocityEstimator::new(e, ts))
            .transpose()
            .map_err(BuildError::Velocity)?;
        Ok(Self {
            law,
            filters,
            references,
            velocity,
            period: ts,
            next_k: 0,
            join: None,
        })
    }

    /// q̇_k for the measured q_k of period k: the configured estimator's, or None when the
    /// controller uses the plant's measured q̇. Call once per answered state, in order.
    pub fn estimate_velocity(&mut self, k: u64, q: &[f64; N]) -> Option<[f64; N]> {
        self.velocity.as_mut().map(|e| e.update(k, q))
    }

    /// The law (for inspection).
    pub fn law(&self) -> &Law<N> {
        &self.law
    }

    /// The next period index the trajectory is at.
    pub fn next_k(&self) -> u64 {
        self.next_k
    }

    fn sample_desired(&mut self, k: u64) -> DesiredJoints<N> {
        let t = k as f64 * self.period;
        let mut d = DesiredJoints::zeros();
        for j in 0..N {
            let mut r = self.references[j].at(t);
            if let Some((t_join, offset)) = &self.join {
                r += offset[j] * (-(t - t_join).max(0.0) / JOIN_BLEND_S).exp();
            }
            let s = self.filters[j].sample(r);
            d.position[j] = s.position;
            d.velocity[j] = s.velocity;
            d.acceleration[j] = s.acceleration;
        }
        d
    }

    /// Join a plant that is already at period k (this controller started, or restarted, while
    /// the plant ran): the trajectory filters start from the measured state, q_d = q and
    /// q̇_d = q̇ at k, and the reference they filter starts at q too, its offset q − r
    /// decaying with [`JOIN_BLEND_S`] — a bumpless start instead of a step of the whole
    /// tracking error into the law (which, after the plant's safe state, drove q̇ to 10 rad/s).
    pub fn join(&mut self, k: u64, m: &Measurement<N>) {
        let t = k as f64 * self.period;
        let mut offset = [0.0; N];
        for (j, f) in self.filters.iter_mut().enumerate() {
            *f = f.with_initial_state(m.position[j], m.velocity[j]);
            offset[j] = m.position[j] - self.references[j].at(t);
        }
        self.join = Some((t, offset));
        self.next_k = k;
    }

    /// Advance the trajectory by at most `budget` periods towards k (states were lost);
    /// returns true when it is at k.
    #[inline]
    pub fn catch_up(&mut self, k: u64, budget: u64) -> bool {
        // Every period without a lost state: nothing to advance, no call.
        if self.next_k >= k {
            return true;
        }
        self.advance_to(k, budget)
    }

    /// [`catch_up`](Self::catch_up) when the trajectory is behind k.
    #[inline(never)]
    fn advance_to(&mut self, k: u64, budget: u64) -> bool {
        let mut left = budget;
        while self.next_k < k && left > 0 {
            let j = self.next_k;
            self.sample_desired(j);
            self.filters.iter_mut().for_each(TrajectoryFilter::advance);
            self.next_k += 1;
            left -= 1;
        }
        self.next_k >= k
    }

    /// Period k (= `next_k()` after [`catch_up`](Self::catch_up)): u_k from x_k, with the
    /// bound estimators frozen when `adapt` is false (see `RobustFuzzyLaw::update_with`).
    pub fn update(&mut self, k: u64, m: &Measurement<N>, adapt: bool) -> ControllerStep<N> {
        debug_assert_eq!(self.next_k, k, "catch_up first");
        let desired = self.sample_desired(k);
        let output = self.law.update(
            &ControlInput {
                position: m.position,
                velocity: m.velocity,
                desired,
            },
            adapt,
        );
        self.filters.iter_mut().for_each(TrajectoryFilter::advance);
        self.next_k = k + 1;
        ControllerStep { desired, output }
    }
}

/// Why the controller did not answer a state sample. Every refusal is counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateRefusal {
    /// Another sample layout or version: never acted on.
    Header(HeaderMismatch),
    /// A period index at or before one already answered (a replay or a second publisher).
    Stale {
        /// The sample's seq.
        seq: u64,
        /// The first period not yet answered.
        expected: u64,
    },
    /// seq and t_tick do not fit the plant's clock (t_tick = t0 + seq·Ts), or the tick is in
    /// the future: the sample cannot be the plant's x_seq.
    OffClock {
        /// The sample's seq.
        seq: u64,
    },
    /// From another publisher than the plant the controller is bound to, while that plant is
    /// alive.
    Foreign {
        /// The sample's publisher.
        sender: SenderId,
    },
    /// The state is this many periods ahead; the trajectory is advanced by at most
    /// `controller.max_catch_up` periods per sample, and this one is still behind it.
    CatchingUp {
        /// Periods still to go.
        behind: u64,
    },
}

/// What the controller does with one state sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Answer<const N: usize> {
    /// The law ran; publish this command. It carries all of the period's result a process
    /// uses (u_k, q_d, q̇_d, s, the law's terms and estimates, the flags); the whole
    /// [`ControllerStep`] is [`ControllerCore::update`]'s. Not carried here: a second copy of
    /// those values would be written and moved every period (issue 25 item 6).
    Command(CommandSample<N>),
    /// The state was not finite: u = 0 without running the law (flagged, counted).
    Safe(CommandSample<N>),
    /// No command (counted).
    Refused(StateRefusal),
}

/// Counters of the controller node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerCounters {
    /// Commands from the law.
    pub answered: u64,
    /// u = 0 answers to non-finite states.
    pub non_finite_states: u64,
    /// Refused: wrong header.
    pub header_refused: u64,
    /// Refused: stale period index.
    pub stale_refused: u64,
    /// Refused: off the plant's clock.
    pub off_clock_refused: u64,
    /// States left unanswered while catching up.
    pub catching_up: u64,
    /// Periods the trajectory was advanced without a state (lost or skipped states).
    pub caught_up_periods: u64,
    /// Periods with adaptation frozen (anti-windup).
    pub adaptation_frozen: u64,
    /// Periods over the discrete-time gain limit.
    pub over_gain_limit: u64,
    /// New plant runs seen (seq 0 on a new clock, or a new state publisher after the bound
    /// one fell silent): the controller restarted with them.
    pub plant_restarts: u64,
    /// Refused: from another publisher than the bound plant while it is alive.
    pub foreign_refused: u64,
    /// Times the controller joined a plant already running (bumpless start, see
    /// [`ControllerCore::join`]).
    pub joins: u64,
    /// States without a velocity (`STATE_FLAG_VELOCITY_NOT_SENT`) while configured to use the
    /// measured one: answered with u = 0 (flagged SAFE_ANSWER).
    pub no_velocity_states: u64,
}

/// The sample's measured q and q̇ are all finite (what the law may be given).
fn measurement_is_finite<const N: usize>(s: &StateSample<N>) -> bool {
    s.position
        .iter()
        .chain(s.velocity.iter())
        .all(|v| v.is_finite())
}

/// The controller as a node of the loop: trust boundary + [`ControllerCore`].
#[derive(Debug, Clone)]
pub struct ControllerNode<const N: usize> {
    core: ControllerCore<N>,
    fresh: ControllerCore<N>,
    period_ns: u64,
    max_catch_up: u64,
    freeze_on_miss: bool,
    /// t0 of the plant's clock (t_tick of seq 0), once seen.
    clock_origin: Option<u64>,
    /// The plant's state publisher, once seen, and when its last sample was taken [ns].
    bound: Option<(SenderId, u64)>,
    /// Silence after which another state publisher is taken for a restarted plant [ns].
    silence_ns: u64,
    published: u64,
    counters: ControllerCounters,
}

impl<const N: usize> ControllerNode<N> {
    /// Build from a validated config whose plant has n = N.
    pub fn from_config(cfg: &ValidConfig) -> Result<Self, BuildError> {
        let core = ControllerCore::from_config(cfg)?;
        let freeze_on_miss = core.law().freezes_adaptation_on_miss();
        Ok(Self {
            fresh: core.clone(),
            core,
            period_ns: crate::period_ns(cfg),
            max_catch_up: cfg.controller.max_catch_up.max(1) as u64,
            freeze_on_miss,
            clock_origin: None,
            bound: None,
            silence_ns: crate::period_ns(cfg).saturating_mul(cfg.rt.watchdog_periods.max(1) as u64),
            published: 0,
            counters: ControllerCounters::default(),
        })
    }

    /// Counters so far.
    pub fn counters(&self) -> &ControllerCounters {
        &self.counters
    }

    /// The trajectory and law (for inspection).
    pub fn core(&self) -> &ControllerCore<N> {
        &self.core
    }

    /// The spin strategy's warm-up (issue 25 item 2, docs/latency.md): run the trajectory and
    /// the law for the next period on a copy of them, with the measurement of `last` (the
    /// last state answered), and drop the result. After the controller's 1 ms sleep its code
    /// and data are cold; run while it waits `rt.spin_lead` for x_k, this brings them into the
    /// caches, so that x_k finds them warm. Nothing of this node changes. A non-finite `last`
    /// is skipped (it never reaches the law).
    pub fn rehearse(&self, last: &StateSample<N>) {
        if !measurement_is_finite(last) {
            return;
        }
        let mut core = self.core.clone();
        let k = core.next_k();
        let m = Measurement {
            position: SVector::from(last.position),
            velocity: SVector::from(last.velocity),
        };
        core::hint::black_box(core.update(k, &m, true));
    }

    /// Commands handed out so far (each carries its own `publish_index`).
    pub fn published(&self) -> u64 {
        self.published
    }

    /// [`on_state`](Self::on_state) for a sample from publisher `sender`. The controller binds
    /// to the first plant; another publisher is refused (counted) while the bound one is
    /// alive, and taken for a restarted plant (a fresh controller run) once the bound one has
    /// been silent for `rt.watchdog_periods` periods.
    pub fn on_state_from(
        &mut self,
        s: &StateSample<N>,
        sender: SenderId,
        t_recv: u64,
        skipped: u32,
    ) -> Answer<N> {
        match self.bound {
            Some((b, _)) if b == sender => {}
            Some((_, last)) if t_recv.saturating_sub(last) < self.silence_ns => {
                self.counters.foreign_refused += 1;
                return Answer::Refused(StateRefusal::Foreign { sender });
            }
            Some(_) => {
                // A restarted plant only if its sample could be a plant's x_seq: checked
                // before anything of the old run is dropped (a stray sample resets nothing).
                if let Err(m) = s.header.check::<N>() {
                    self.counters.header_refused += 1;
                    return Answer::Refused(StateRefusal::Header(m));
                }
                let seq = s.header.seq;
                let fits = seq
                    .checked_mul(self.period_ns)
                    .is_some_and(|d| d <= s.t_tick_ns && s.t_tick_ns <= t_recv);
                if !fits {
                    self.counters.off_clock_refused += 1;
                    return Answer::Refused(StateRefusal::OffClock { seq });
                }
                self.counters.plant_restarts += 1;
                self.core = self.fresh.clone();
                self.clock_origin = None;
            }
            None => {}
        }
        let answer = self.on_state(s, t_recv, skipped);
        if !matches!(
            answer,
            Answer::Refused(StateRefusal::Header(_) | StateRefusal::OffClock { .. })
        ) {
            self.bound = Some((sender, t_recv));
        }
        answer
    }

    /// Check `s` and answer it. `t_recv` is when the sample was in hand [ns]; `skipped` how
    /// many older states were dropped unread before it (reported in the command). Bounded
    /// work whatever the sample holds: at most `controller.max_catch_up` trajectory periods.
    pub fn on_state(&mut self, s: &StateSample<N>, t_recv: u64, skipped: u32) -> Answer<N> {
        if let Err(m) = s.header.check::<N>() {
            self.counters.header_refused += 1;
            return Answer::Refused(StateRefusal::Header(m));
        }
        let seq = s.header.seq;
        // The plant ticks at t0 + k·Ts exactly: a sample must fit that clock and not be from
        // the future. A seq of 0 on a new clock is a new plant run.
        let origin = s
            .t_tick_ns
            .checked_sub(seq.saturating_mul(self.period_ns))
            .filter(|_| seq.checked_mul(self.period_ns).is_some());
        let Some(o) = origin.filter(|_| s.t_tick_ns <= t_recv) else {
            self.counters.off_clock_refused += 1;
            return Answer::Refused(StateRefusal::OffClock { seq });
        };
        let finite = measurement_is_finite(s);
        match self.clock_origin {
            None => {
                self.clock_origin = Some(o);
                if seq > 0 && finite {
                    // Joining a running plant: start the trajectory where the plant is.
                    self.counters.joins += 1;
                    self.core.join(
                        seq,
                        &Measurement {
                            position: SVector::from(s.position),
                            velocity: SVector::from(s.velocity),
                        },
                    );
                }
            }
            Some(known) if known == o => {}
            Some(_) if seq == 0 => {
                // A restarted plant: its run starts from scratch, so does ours.
                self.counters.plant_restarts += 1;
                self.core = self.fresh.clone();
                self.clock_origin = Some(o);
            }
            Some(_) => {
                self.counters.off_clock_refused += 1;
                return Answer::Refused(StateRefusal::OffClock { seq });
            }
        }
        let expected = self.core.next_k();
        if seq < expected {
            self.counters.stale_refused += 1;
            return Answer::Refused(StateRefusal::Stale { seq, expected });
        }
        let before = self.core.next_k();
        let caught_up = self.core.catch_up(seq, self.max_catch_up);
        self.counters.caught_up_periods += self.core.next_k() - before;
        if !caught_up {
            self.counters.catching_up += 1;
            return Answer::Refused(StateRefusal::CatchingUp {
                behind: seq - self.core.next_k(),
            });
        }
        let mut c = CommandSample::<N>::zeroed(seq);
        c.t_state_publish_ns = s.header.t_publish_ns;
        c.t_receive_ns = t_recv;
        c.skipped_states = skipped;
        c.publish_index = self.published;
        self.published += 1;
        if !finite {
            // u = 0 is the safe answer; the period is consumed so the trajectory stays on the
            // plant's clock.
            self.core.catch_up(seq + 1, 1);
            self.counters.non_finite_states += 1;
            c.flags = COMMAND_FLAG_SAFE_ANSWER;
            return Answer::Safe(c);
        }
        // Only the measurement: never the sample's emulator-only truth fields.
        let velocity = match self.core.estimate_velocity(seq, &s.position) {
            Some(v) => v,
            None if s.flags & STATE_FLAG_VELOCITY_NOT_SENT == 0 => s.velocity,
            None => {
                // No q̇ and no estimator (a config check prevents this for one config; a
                // plant of another config can still send it): the safe answer.
                self.core.catch_up(seq + 1, 1);
                self.counters.no_velocity_states += 1;
                c.flags = COMMAND_FLAG_SAFE_ANSWER;
                return Answer::Safe(c);
            }
        };
        let m = Measurement {
            position: SVector::from(s.position),
            velocity: SVector::from(velocity),
        };
        // Anti-windup: no adaptation on a state produced without our previous command.
        let missed = s.flags & (STATE_FLAG_COMMAND_MISSED | STATE_FLAG_SAFE_STATE) != 0;
        let adapt = !(missed && self.freeze_on_miss);
        let step = self.core.update(seq, &m, adapt);
        let d = &step.output.diagnostics;
        c.command = step.output.command.into();
        c.desired_position = step.desired.position.into();
        c.desired_velocity = step.desired.velocity.into();
        c.filtered_error = d.filtered_error.into();
        c.compensation = d.compensation.into();
        c.robust_weight_term = d.robust_weight_term.into();
        c.robust_approximation_term = d.robust_approximation_term.into();
        c.weight_bound_estimate = d.weight_bound_estimate;
        c.approximation_bound_estimate = d.approximation_bound_estimate;
        c.effective_gain = d.effective_gain;
        c.gain_limit = d.gain_limit;
        c.flags = if d.saturated {
            COMMAND_FLAG_SATURATED
        } else {
            0
        } | if d.over_gain_limit() {
            COMMAND_FLAG_OVER_GAIN_LIMIT
        } else {
            0
        } | if adapt {
            0
        } else {
            COMMAND_FLAG_ADAPTATION_FROZEN
        };
        self.counters.answered += 1;
        self.counters.adaptation_frozen += u64::from(!adapt);
        self.counters.over_gain_limit += u64::from(d.over_gain_limit());
        Answer::Command(c)
    }
}
