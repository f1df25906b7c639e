//! The loop period of paper.md §5 split into the two tasks that the real-time processes run
//! — [`ControllerTask`] (trajectory + law) and [`PlantTask`] (emulated plant) — and the
//! offline simulator [`simulate`] that composes them in one thread. Because the processes
//! and the simulator run the very same task code in the same order, a hardware-in-the-loop
//! run without deadline misses reproduces `fuzzyloop sim` bit for bit.
//!
//! ```
//! use fuzzyloop_config::{Config, LawKind};
//! let mut cfg = Config::default();
//! cfg.timing.duration = 1.0;
//! let run = fuzzyloop_engine::simulate(&cfg, LawKind::Robust).unwrap();
//! assert_eq!(run.rows.len(), 1000);
//! assert!(run.summary.max_abs_command <= 5.0);
//! ```

mod log;
mod tasks;

pub use log::{csv_header, write_csv_row, LogRow, RunSummary};
pub use tasks::{
    ControllerStep, ControllerTask, Law, Measurement, PlantTask, MOTOR_DOF, RULE_CAPACITY,
};

use fuzzyloop_config::{Config, LawKind};

/// Why a task could not be built from a config.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The config breaks a rule.
    #[error(transparent)]
    Config(#[from] fuzzyloop_config::ConfigError),
    /// The plant model rejected its parameters.
    #[error("plant: {0}")]
    Plant(fuzzyloop_plant::PlantError),
    /// The law rejected its parameters.
    #[error("controller: {0}")]
    Control(fuzzyloop_control::ControlError),
    /// The FLS rejected its rules.
    #[error("controller.fls: {0}")]
    Fls(fuzzyloop_fls::FlsError),
    /// The trajectory filter rejected its parameters.
    #[error("trajectory: {0}")]
    Trajectory(fuzzyloop_trajectory::TrajectoryError),
}

/// A finished offline run.
#[derive(Debug, Clone)]
pub struct SimRun {
    /// One row per period k = 0 … T/Ts − 1.
    pub rows: Vec<LogRow>,
    /// Figures of merit.
    pub summary: RunSummary,
}

/// The offline simulator: the period of paper.md §5, k = 0 … T/Ts − 1, with `law` in place
/// of `controller.law`.
pub fn simulate(config: &Config, law: LawKind) -> Result<SimRun, BuildError> {
    let mut cfg = config.clone();
    cfg.controller.law = law;
    let mut controller = ControllerTask::from_config(&cfg)?;
    let mut plant = PlantTask::from_config(&cfg)?;
    let periods = cfg.periods();
    let mut rows = Vec::with_capacity(periods as usize);
    for k in 0..periods {
        let m = plant.measure();
        let step = controller.update(k, &m);
        rows.push(LogRow::new(k, cfg.timing.period, &m, &step));
        plant.advance(&step.output.command);
    }
    let summary = RunSummary::from_rows(&rows);
    Ok(SimRun { rows, summary })
}
