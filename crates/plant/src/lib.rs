//! Plant models M(q) q̈ + C(q, q̇) q̇ + g(q) + F(q, q̇) = u (paper eq. 2.2), integrated with fixed
//! RK4 substeps under a zero-order-hold input.
//!
//! ```
//! use fuzzyloop_plant::{DcMotorLuGre, MotorParams, Plant};
//! use nalgebra::SVector;
//! let mut motor = DcMotorLuGre::new(MotorParams::default()).unwrap();
//! // 0.2 Nm is below the stiction level Fs = 0.34 Nm: the motor only creeps (pre-sliding).
//! for _ in 0..1000 {
//!     motor.step(&SVector::from([0.2]), 1e-3, 10);
//! }
//! assert!(motor.position()[0].abs() < 1e-2);
//! ```
#![no_std]

mod lugre;
mod rk4;

pub use lugre::{DcMotorLuGre, LuGre, MotorParams, PlantError};
pub use rk4::rk4_step;

use nalgebra::SVector;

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
    /// Advance by `dt` seconds with `u` held constant, in `substeps` RK4 steps.
    fn step(&mut self, u: &SVector<f64, N>, dt: f64, substeps: u32);
    /// m1 of m1·I ≤ M(q): sets the discrete-time gain limit 2·m1/Ts of paper.md §4.
    fn inertia_lower_bound(&self) -> f64;
}
