//! The robust fuzzy control law of Tang & Vélez-Díaz (2003), Sec. IV, for an n-DOF
//! Euler–Lagrange plant, and the baseline law of eq. (5.5).
//!
//! A law is a pure update from (measured state, desired state) to a command, with a
//! [`Diagnostics`] record per step: nothing here allocates, blocks or knows about IPC.
//!
//! ```
//! use fuzzyloop_control::*;
//! use fuzzyloop_fls::{FuzzyBasis, Rule};
//! use nalgebra::{SMatrix, SVector};
//! let basis = FuzzyBasis::<1, 2>::new(&[
//!     Rule::new([0.05], [0.05]).unwrap(),
//!     Rule::new([-0.05], [0.05]).unwrap(),
//! ]).unwrap();
//! let mut law = RobustFuzzyLaw::new(
//!     Gains::uniform(20.0, 0.1),
//!     basis,
//!     SMatrix::<f64, 1, 2>::from_row_slice(&[0.1, -0.1]),
//!     BoundEstimation::Adaptive(EstimatorParams::paper_defaults()),
//!     KnownInertia::new(SVector::from([0.0023])),
//!     SVector::from([5.0]),
//!     1e-3,
//! ).unwrap();
//! let out = law.update(&ControlInput {
//!     position: SVector::from([0.01]),
//!     velocity: SVector::from([0.0]),
//!     desired: DesiredJoints::zeros(),
//! });
//! assert!(out.command[0] < 0.0); // ahead of the target: push back
//! assert_eq!(out.diagnostics.weight_bound_estimate, 0.0); // ρ̂_k used in this step
//! assert!(law.bound_estimates().0 > 0.0); // ρ̂_{k+1} grew (4.21)
//! ```
#![no_std]

mod law;

pub use law::*;
