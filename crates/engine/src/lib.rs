//! The period of paper.md §5 and the loop's safety policy, written once and run by the
//! offline simulator, the three processes, the tests and the benches alike:
//!
//! - [`PlantNode`] (plant side): its [`Arbiter`] checks every command sample (header, period,
//!   finiteness), holds the last valid command on a miss, applies u = 0 after
//!   `rt.watchdog_periods` misses and clamps at the drive's own limit; the model then advances
//!   within `timing.max_substeps`. [`PlantNode::run`] is the period's order (sleep → arbitrate
//!   → advance → publish → wait), over any [`PlantLink`].
//! - [`ControllerNode`] (controller side): checks every state sample (header, the plant's
//!   clock, staleness, finiteness, bounded catch-up), then trajectory + law.
//! - [`Loopback`] joins them on a virtual clock for [`simulate_loop`]; the plant process joins
//!   them over iceoryx2. A run without misses is therefore bit-identical in both.
//!
//! Generic in n: [`with_dof`] runs code instantiated for the configured n; [`build_plant`] is
//! the one registry of plant models.
//!
//! ```
//! use fuzzyloop_config::{LawKind, ValidConfig};
//! use fuzzyloop_engine::{simulate_loop, MissSchedule};
//! let (cfg, _warnings) = ValidConfig::default()
//!     .modified(|c| c.timing.duration = std::time::Duration::from_secs(1))
//!     .unwrap();
//! let run = simulate_loop::<1>(&cfg, LawKind::Robust, &MissSchedule::none()).unwrap();
//! assert_eq!(run.rows.len(), 1000);
//! assert!(run.summary.max_abs_command <= 5.0);
//! // A lost command is a miss, handled by the plant's own policy.
//! let stalled = simulate_loop::<1>(&cfg, LawKind::Robust, &MissSchedule::stall(500, 20)).unwrap();
//! assert_eq!(stalled.arbiter.misses, 20);
//! assert_eq!(stalled.arbiter.safe_state_entries, 1);
//! ```

mod controller;
mod known;
pub mod log;
mod loopback;
mod model;
pub mod nonfinite;
mod period;
mod plant;
pub mod response;
pub mod safe_file;
mod wait;

pub use controller::{
    Answer, ControllerCore, ControllerCounters, ControllerNode, ControllerStep, Law, Measurement,
    StateRefusal, RULE_CAPACITY,
};
pub use fuzzyloop_control::Fls;
pub use fuzzyloop_plant::{NominalArm, NominalChain};
pub use known::KnownPart;
pub use log::{
    log_header, log_header_with, log_segment_name, log_segment_number, log_segments, read_log,
    read_run_log, write_log_row, LogReadError, LogRow, MeasuredColumns, RunSummary,
};
pub use loopback::{Loopback, MissSchedule, LOOPBACK_SENDER, VIRTUAL_T0_NS};
pub(crate) use model::check_dof;
pub use model::{build_plant, with_dof, DofVisitor, DynPlant, SUPPORTED_DOF};
pub use period::{PeriodReport, PlantLink, MAX_WAKEUPS_PER_PERIOD};
pub use plant::{
    Applied, Arbiter, ArbiterCounters, CommandRefusal, ModelCounters, Offer, PlantNode,
};
pub use wait::{StateWait, WaitOutcome, WaitStrategy};

use fuzzyloop_config::{LawKind, ValidConfig};

/// Why a task could not be built from a config.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The config breaks a rule.
    #[error(transparent)]
    Config(#[from] fuzzyloop_config::ConfigError),
    /// A model's or a law's table breaks a rule (the key is the full key).
    #[error("invalid config: `{}` = {}: {}", .0.key(), .0.value(), .0.rule())]
    Param(fuzzyloop_params::ParamError),
    /// The plant model rejected its parameters.
    #[error("plant: {0}")]
    Plant(fuzzyloop_plant::PlantError),
    /// The law rejected its parameters.
    #[error("controller: {0}")]
    Control(fuzzyloop_control::ControlError),
    /// The sensor or drive model rejected its parameters.
    #[error("plant sensor/drive: {0}")]
    Hil(fuzzyloop_plant::hil::HilError),
    /// The velocity estimator rejected its parameters.
    #[error("controller.velocity: {0}")]
    Velocity(fuzzyloop_control::velocity::EstimatorError),
    /// The FLS rejected its rules.
    #[error("controller.fls: {0}")]
    Fls(fuzzyloop_fls::FlsError),
    /// The trajectory filter rejected its parameters.
    #[error("trajectory: {0}")]
    Trajectory(fuzzyloop_trajectory::TrajectoryError),
    /// The config's plant has another n than this code was instantiated for.
    #[error("the configured plant has n = {configured} degrees of freedom, this code was built for n = {built}")]
    DofMismatch {
        /// n of `plant.model`.
        configured: usize,
        /// n of the code.
        built: usize,
    },
    /// No build of the loop for this n.
    #[error("n = {dof} degrees of freedom is not supported by this build (supported: {SUPPORTED_DOF:?})")]
    UnsupportedDof {
        /// The n asked for.
        dof: usize,
    },
}

/// Ts in whole ns, as the plant's clock ticks (t_k = t0 + k·Ts).
pub fn period_ns(cfg: &ValidConfig) -> u64 {
    span_ns(cfg.timing.period)
}

/// A span of the config in whole ns, for the loop's u64 clock arithmetic (`now_ns`, t_k):
/// converted once, outside the loop. Saturates at `u64::MAX` ns (584 years; the config's
/// bounds keep every span far below).
pub fn span_ns(d: core::time::Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// A finished offline run of the loop, for n = N.
#[derive(Debug, Clone)]
pub struct LoopRun<const N: usize> {
    /// One row per period k = 0 … T/Ts − 1 (without the commands the schedule lost).
    pub rows: Vec<LogRow<N>>,
    /// Figures of merit.
    pub summary: RunSummary,
    /// The plant's arbiter counters (misses, safe state, …).
    pub arbiter: ArbiterCounters,
    /// The controller's counters.
    pub controller: ControllerCounters,
    /// The final bound estimates (ρ̂, ε̂).
    pub final_bounds: (f64, f64),
}

/// The offline loop: the plant and controller nodes of the processes, joined by
/// [`Loopback`] on a virtual clock, `law` in place of `controller.law`, commands lost where
/// `schedule` says. Without losses this is the paper run of paper.md §5.
pub fn simulate_loop<const N: usize>(
    config: &ValidConfig,
    law: LawKind,
    schedule: &MissSchedule,
) -> Result<LoopRun<N>, BuildError> {
    let cfg = config.with_law(law)?;
    let mut controller = ControllerNode::<N>::from_config(&cfg)?;
    let mut plant = PlantNode::<N>::from_config(&cfg)?;
    let periods = cfg.periods();
    let pns = period_ns(&cfg);
    let mut link = Loopback::new(
        &mut controller,
        schedule,
        cfg.timing.period.as_secs_f64(),
        periods as usize,
    );
    let Ok(_) = plant.run(&mut link, VIRTUAL_T0_NS, pns, periods, &|| false, |_, _| {
        Ok(())
    });
    let rows = core::mem::take(&mut link.rows);
    let summary = RunSummary::from_rows(&rows);
    Ok(LoopRun {
        rows,
        summary,
        arbiter: *plant.arbiter_counters(),
        controller: *controller.counters(),
        final_bounds: controller.core().law().bound_estimates(),
    })
}
