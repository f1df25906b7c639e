//! Plant models M(q) q̈ + C(q, q̇) q̇ + g(q) + F(q, q̇) = u (paper eq. 2.2), integrated with fixed
//! RK4 substeps under a zero-order-hold input: the Sec. V DC motor with LuGre friction
//! ([`DcMotorLuGre`], n = 1) and a 2-link planar arm ([`TwoLinkArm`], n = 2, docs/arm.md) whose
//! closed-form M, C, g live in [`ArmDynamics`], and a synthetic 6-joint chain ([`SerialChain`],
//! n = 6, constant coupled M) for running and measuring the loop at larger n.
//!
//! ```
//! use fuzzyloop_plant::{DcMotorLuGre, MotorParams, Plant, StepReport};
//! use nalgebra::SVector;
//! let mut motor = DcMotorLuGre::new(MotorParams::default()).unwrap();
//! // 0.2 Nm is below the stiction level Fs = 0.34 Nm: the motor only creeps (pre-sliding).
//! for _ in 0..1000 {
//!     let report = motor.step(&SVector::from([0.2]), 1e-3, 10, 1000);
//!     assert_eq!(report, StepReport { substeps: 10, budget_hit: false, fault: false });
//! }
//! assert!(motor.position()[0].abs() < 1e-2);
//! ```
#![no_std]
// Parameter tables (their Vec fields) are built when a config is checked, never in a period.
extern crate alloc;

mod arm;
mod chain;
pub mod hil;
mod lugre;
pub mod model;
pub mod pendulum;
mod rk4;

pub use arm::{
    ArmConfig, ArmDynamics, ArmParams, FrictionKind, JointFriction, JointFrictionConfig,
    NominalArm, TwoLinkArm,
};
pub use chain::{ChainConfig, ChainDynamics, ChainParams, NominalChain, SerialChain, CHAIN_DOF};
pub use lugre::bounds;
pub use lugre::{
    validate_drive_limit, DcMotorLuGre, LuGre, LuGreRates, LuGreTerms, MotorParams, PlantError,
    DEFAULT_DRIVE_LIMIT, STRIBECK_ZERO_RATIO,
};
pub use model::{InitialState, NominalSpec, PlantModel};
pub use rk4::rk4_step;

use nalgebra::SVector;

/// RK4 substeps per period of the emulator at the paper's Ts = 1 ms (paper.md §5).
pub const DEFAULT_SUBSTEPS: u32 = 10;
/// Most RK4 substeps of one period ([`Plant::step`]'s `max_substeps`): bounds the work of a
/// real-time period whatever the state or command (the stiffness-driven count is capped here).
pub const DEFAULT_MAX_SUBSTEPS: u32 = 1000;

/// What one [`Plant::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepReport {
    /// RK4 substeps integrated (0 when the step was refused before integrating).
    pub substeps: u32,
    /// The count the dynamics needed was above `max_substeps`: capped (the step is less
    /// accurate, possibly refused as a fault).
    pub budget_hit: bool,
    /// The step was refused (non-finite u, stiffness estimate or result): the state is the
    /// one from before the step.
    pub fault: bool,
}

/// An n-DOF mechanical plant as the emulator and the simulator drive it: read the measured
/// state, step under a held input. The interface of a hardware stand-in (ros2_control's
/// "hardware interface" side).
pub trait Plant<const N: usize> {
    /// Joint positions q.
    fn position(&self) -> SVector<f64, N>;
    /// Joint velocities q̇.
    fn velocity(&self) -> SVector<f64, N>;
    /// Friction torque F(q, q̇) at the current state (for logging; eq. 5.4 for the motor).
    fn friction(&self) -> SVector<f64, N>;
    /// Advance by `dt` seconds with `u` held constant, in `substeps` RK4 steps (a model may
    /// take more where its dynamics demand it, never more than `max_substeps`). Bounded work
    /// whatever `u` and the state hold: a non-finite `u`, or a step whose result would not be
    /// finite, leaves the state as it was and reports a fault, so the state stays finite.
    fn step(
        &mut self,
        u: &SVector<f64, N>,
        dt: f64,
        substeps: u32,
        max_substeps: u32,
    ) -> StepReport;
    /// m1 of m1·I ≤ M(q): sets the discrete-time gain limit 2·m1/Ts of paper.md §4.
    fn inertia_lower_bound(&self) -> f64;
}
