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
//!     GridFls::new(basis, SMatrix::<f64, 1, 2>::from_row_slice(&[0.1, -0.1])),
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
// Parameter tables (their Vec fields) are built when a config is checked, never in a period.
extern crate alloc;

mod baseline;
pub mod family;
mod law;
pub mod pid;
mod robust;
pub mod velocity;

pub use baseline::{Baseline, BaselineParams};
pub use family::{ControlLaw, LawContext, LawFamily, LawWarning};
pub use law::*;
pub use robust::bounds as robust_bounds;
pub use robust::{
    BoundsKind, Fls, FlsConfig, FlsInput, FlsStructure, Robust, RobustLaw, RobustParams, MAX_RULES,
};

/// The law's defaults of paper.md §5 (the Sec. V example), the one home of these numbers:
/// [`Gains::default`], [`EstimatorParams::default`] and [`BoundEstimation::known_defaults`]
/// are built from them, and so is the configuration's default controller.
pub mod defaults {
    use fuzzyloop_fls::Rule;

    /// Λ of s = q̃̇ + Λ q̃ (4.1) [1/s].
    pub const LAMBDA: f64 = 20.0;
    /// K of the −K s term (4.8) [Nm·s/rad].
    pub const K: f64 = 0.1;
    /// Symmetric output limit |u| ≤ U_LIMIT [Nm].
    pub const U_LIMIT: f64 = 5.0;
    /// Ts, the sampling period the law is designed for [s] (the paper's dSPACE 1103 at 1 kHz).
    pub const PERIOD: f64 = 1e-3;
    /// ρ_W ≥ ‖W* − W0‖ for known bounds (4.9) (≈ where ρ̂ settles in the paper run).
    pub const RHO_W: f64 = 0.5;
    /// ε_N ≥ ‖ε‖ for known bounds (4.10) (≈ where ε̂ settles in the paper run).
    pub const EPS_N: f64 = 0.5;
    /// The FLS rules on q̇ (5.6)–(5.8): "q̇ is P" and "q̇ is N", Gaussian centres ±0.05 rad/s,
    /// widths 0.05 rad/s.
    pub const FLS_RULES: [Rule<1>; 2] = [
        Rule {
            centre: [0.05],
            width: [0.05],
        },
        Rule {
            centre: [-0.05],
            width: [0.05],
        },
    ];
    /// Nominal weights W0 (4.7), one per rule of [`FLS_RULES`] [Nm]: ≈ 200 % off the "ideal"
    /// [Fs, −Fs] of F = Fs·sgn(q̇).
    pub const NOMINAL_WEIGHTS: [f64; 2] = [0.1, -0.1];
}
