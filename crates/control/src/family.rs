//! What makes a control law selectable by `controller.law`: the [`LawFamily`] trait (its name,
//! its parameter table `[controller.<NAME>]`, its construction for any n and known model) and
//! the [`ControlLaw`] step it builds. A law is one file of this crate plus one line of the
//! registry (`fuzzyloop_config::registry`); docs/extending.md walks through adding one.
//!
//! ```
//! use fuzzyloop_control::{ControlLaw, DesiredJoints, ControlInput, KnownInertia, LawContext,
//!     LawFamily, Robust};
//! use nalgebra::SVector;
//! let params = <Robust as LawFamily>::Params::default();
//! <Robust as LawFamily>::validate::<1>(&params).unwrap();
//! let ctx = LawContext {
//!     known: KnownInertia::new(SVector::from([0.0023])),
//!     u_limit: SVector::from([5.0]),
//!     period: 1e-3,
//! };
//! let mut law = Robust::build::<1, _>(&params, ctx).unwrap();
//! let out = law.update(&ControlInput {
//!     position: SVector::from([0.01]),
//!     velocity: SVector::from([0.0]),
//!     desired: DesiredJoints::zeros(),
//! }, true);
//! assert!(out.command[0] < 0.0);
//! ```

use crate::{ControlInput, ControlOutput, KnownModel};
use alloc::string::String;
use alloc::vec::Vec;
use fuzzyloop_params::ParamError;
use nalgebra::SVector;

/// What every law is built with, whatever its own parameters: the controller's known part of
/// f(x) (4.4) for the configured plant, the output limit and Ts.
#[derive(Debug, Clone, Copy)]
pub struct LawContext<const N: usize, K> {
    /// The known model (`controller.known_model`); a law may ignore it.
    pub known: K,
    /// `controller.u_limit` [Nm], checked.
    pub u_limit: SVector<f64, N>,
    /// Ts [s].
    pub period: f64,
}

/// One law, built for n = N: a pure, allocation-free step from (measured state, desired
/// state) to a command with its [`Diagnostics`](crate::Diagnostics). `Copy`, so the
/// controller holds it by value and keeps a copy for a restart.
pub trait ControlLaw<const N: usize>: Copy + core::fmt::Debug + Send {
    /// One period. `adapt` is false while the plant reports that it did not apply the
    /// previous command and [`freezes_adaptation_on_miss`](Self::freezes_adaptation_on_miss)
    /// (anti-windup); a law without adaptive state ignores it.
    fn update(&mut self, input: &ControlInput<N>, adapt: bool) -> ControlOutput<N>;

    /// (ρ̂, ε̂) of a law that estimates the bounds (4.21)–(4.22); (0, 0) otherwise (what the
    /// log's `rho_hat`, `eps_hat` columns carry).
    fn bound_estimates(&self) -> (f64, f64) {
        (0.0, 0.0)
    }

    /// Whether the engine should pass `adapt = false` on a period after a miss.
    fn freezes_adaptation_on_miss(&self) -> bool {
        false
    }
}

/// A configuration warning of a law's table: the keys it concerns (relative to
/// `[controller.<NAME>]`, and any run-level ones) and what is suspicious.
#[derive(Debug, Clone, PartialEq)]
pub struct LawWarning {
    /// The keys, relative to the law's table (`delta1`): every key that enters the suspicious
    /// quantity, since any of them may be the one just changed.
    pub keys: Vec<String>,
    /// Keys outside the law's table that enter it too, full (`timing.period`).
    pub run_keys: Vec<&'static str>,
    /// What to do about it.
    pub message: String,
}

/// A control law family: its name, parameter table and constructor for any n and known model.
pub trait LawFamily: 'static {
    /// The `controller.law` value, and the key of its table under `[controller]`.
    const NAME: &'static str;
    /// One line for docs and messages.
    const DESCRIPTION: &'static str;
    /// Its name in figure titles (`robust fuzzy law (4.8)`); absent: `NAME`. A constant of
    /// the law, so that no code outside the registry has to match on the list of laws.
    const TITLE: &'static str = Self::NAME;
    /// The [`Diagnostics`](crate::Diagnostics) it fills, by log column (`s`, `rho_hat`,
    /// `eps_hat`, …); the others are 0 in its rows.
    const LOGS: &'static [&'static str];
    /// Whether it adds the known part of f(x) (4.4) (`controller.known_model`).
    const USES_KNOWN_MODEL: bool;

    /// The table `[controller.<NAME>]` (serde: defaults for absent keys, unknown keys
    /// refused).
    type Params: core::fmt::Debug
        + Clone
        + PartialEq
        + Default
        + serde::Serialize
        + serde::de::DeserializeOwned
        + Send
        + Sync
        + 'static;

    /// The law for n = N with known model K.
    type Law<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send + 'static>: ControlLaw<N>;

    /// Check the table for a plant with N joints; an error's key is relative to the table.
    fn validate<const N: usize>(params: &Self::Params) -> Result<(), ParamError>;

    /// Build the law; errors as [`validate`](Self::validate).
    fn build<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send + 'static>(
        params: &Self::Params,
        ctx: LawContext<N, K>,
    ) -> Result<Self::Law<N, K>, ParamError>;

    /// Legal but suspicious settings, given m1 of the known model (the gain limit 2·m1/Ts,
    /// paper.md §4) and n.
    fn warnings(params: &Self::Params, dof: usize, m1: f64, period: f64) -> Vec<LawWarning> {
        let _ = (params, dof, m1, period);
        Vec::new()
    }
}

/// A [`ControlError`](crate::ControlError) as a [`ParamError`] under its key in a law's table
/// (`lambda[0]`, `gamma1`, `fls.nominal_weights[0][1]`); `period` and `u_limit` are keys of
/// other tables and come out absolute.
pub fn control_param_error(e: crate::ControlError) -> ParamError {
    use crate::ControlError;
    use alloc::format;
    use fuzzyloop_params::{RULE_FINITE, RULE_NON_NEGATIVE, RULE_POSITIVE};
    match e {
        ControlError::NotPositive {
            name: "period",
            value,
        } => ParamError::absolute("timing.period", value, RULE_POSITIVE),
        ControlError::NotPositive { name, value } => ParamError::new(name, value, RULE_POSITIVE),
        ControlError::Negative { name, value } => ParamError::new(name, value, RULE_NON_NEGATIVE),
        ControlError::JointNotPositive {
            name: name @ ("u_limit" | "known_inertia"),
            joint,
            value,
        } => ParamError::absolute(format!("controller.{name}[{joint}]"), value, RULE_POSITIVE),
        ControlError::JointNotPositive { name, joint, value } => {
            ParamError::new(format!("{name}[{joint}]"), value, RULE_POSITIVE)
        }
        ControlError::FlsInputs { inputs } => ParamError::new(
            "fls.input",
            inputs,
            "a per-joint FLS reads 1 (velocity) or 2 (position_velocity) inputs per joint",
        ),
        ControlError::NonFiniteWeight { joint, rule, value } => ParamError::new(
            format!("fls.nominal_weights[{joint}][{rule}]"),
            value,
            RULE_FINITE,
        ),
    }
}

/// Λ and K from a law's per-joint lists, checked; errors name `lambda[j]`, `k[j]`.
pub fn gains_from<const N: usize>(
    lambda: &[f64],
    k: &[f64],
) -> Result<crate::Gains<N>, ParamError> {
    let g = crate::Gains {
        lambda: SVector::from(fuzzyloop_params::per_joint::<N>("lambda", lambda)?),
        k: SVector::from(fuzzyloop_params::per_joint::<N>("k", k)?),
    };
    g.validate().map_err(control_param_error)?;
    Ok(g)
}
