//! A textbook PID law as a registered law (`controller.law = "pid"`, table
//! `[controller.pid]`): what a user compares the paper's law against. Per joint, with
//! q̃ = q − q_d,
//!
//! u = −Kp q̃ − Ki ∫q̃ dt − Kd v_f,
//!
//! where v_f is the measured q̇ through a first-order low-pass of time constant Tf (Tf = 0: no
//! filter). The derivative acts on the measurement, not on the error, so a step of the
//! reference moves only the P (and later the I) term: no derivative kick. The integrator is
//! forward Euler over Ts with conditional integration against the output limit u_limit of the
//! [`LawContext`]: while a joint's command is saturated, its integrator stops whenever
//! integrating would push the command further into the limit (it still unwinds). It uses no
//! model of the plant (`USES_KNOWN_MODEL = false`): the known model only gives m1 for the
//! gain-limit diagnostic, Kd against 2·m1/Ts (paper.md §4).
//!
//! ```
//! use fuzzyloop_control::pid::Pid;
//! use fuzzyloop_control::{ControlInput, ControlLaw, DesiredJoints, KnownInertia, LawContext,
//!     LawFamily};
//! use nalgebra::SVector;
//! let params = <Pid as LawFamily>::Params::default();
//! let ctx = LawContext {
//!     known: KnownInertia::new(SVector::from([0.0023])),
//!     u_limit: SVector::from([5.0]),
//!     period: 1e-3,
//! };
//! let mut law = Pid::build::<1, _>(&params, ctx).unwrap();
//! let out = law.update(&ControlInput {
//!     position: SVector::from([0.01]),
//!     velocity: SVector::from([0.0]),
//!     desired: DesiredJoints::zeros(),
//! }, true);
//! assert!(out.command[0] < 0.0); // ahead of the target: push back
//! ```

use crate::family::{ControlLaw, LawContext, LawFamily, LawWarning};
use crate::{ControlInput, ControlOutput, Diagnostics, KnownModel};
use alloc::vec::Vec;
use fuzzyloop_params::{ParamError, RULE_NON_NEGATIVE};
use nalgebra::SVector;

/// Largest Tf accepted [s]: a filter slower than this is no derivative any more (and keeps
/// Ts/(Tf + Ts) well away from rounding to 0).
const MAX_DERIVATIVE_FILTER: f64 = 1e3;

/// The PID's table `[controller.pid]`. Defaults: the baseline's PD part on the paper's motor
/// (Kp = K·Λ = 2, Kd = K = 0.1, paper.md §5) plus an integrator against the motor's Coulomb
/// friction (Ki = 10, its zero at Ki/Kp = 5 rad/s, below the PD's 29 rad/s), no filter.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct PidParams {
    /// Kp per joint [Nm/rad] (≥ 0).
    pub kp: Vec<f64>,
    /// Ki per joint [Nm/(rad·s)] (≥ 0): the integral of q̃, conditionally integrated against
    /// `controller.u_limit`.
    pub ki: Vec<f64>,
    /// Kd per joint [Nm·s/rad] (≥ 0), on the measured q̇ (not on the error): a reference step
    /// kicks no derivative.
    pub kd: Vec<f64>,
    /// Tf, time constant of the first-order filter on the measured q̇ [s] (≥ 0; 0 = no filter).
    #[cfg_attr(feature = "schema", schemars(range(min = 0.0, max = MAX_DERIVATIVE_FILTER)))]
    pub derivative_filter: f64,
    /// Hold the integrator while the plant reports that it did not apply the previous command
    /// (deadline miss, safe state): the error then says nothing about the command. No effect
    /// on a run without misses (and so none on `fuzzyloop sim`).
    pub freeze_integrator_on_miss: bool,
}

impl Default for PidParams {
    fn default() -> Self {
        let k = crate::defaults::K;
        Self {
            kp: alloc::vec![k * crate::defaults::LAMBDA],
            ki: alloc::vec![10.0],
            kd: alloc::vec![k],
            derivative_filter: 0.0,
            freeze_integrator_on_miss: true,
        }
    }
}

/// The gains of one law for n = N, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Gains<const N: usize> {
    kp: SVector<f64, N>,
    ki: SVector<f64, N>,
    kd: SVector<f64, N>,
}

/// One gain list: one value per joint, each finite and ≥ 0; errors name `kp[j]`, ….
fn gain<const N: usize>(key: &'static str, v: &[f64]) -> Result<SVector<f64, N>, ParamError> {
    let g = fuzzyloop_params::per_joint::<N>(key, v)?;
    for (j, x) in g.iter().enumerate() {
        if !(x.is_finite() && *x >= 0.0) {
            return Err(ParamError::new(
                alloc::format!("{key}[{j}]"),
                x,
                RULE_NON_NEGATIVE,
            ));
        }
    }
    Ok(SVector::from(g))
}

impl PidParams {
    fn gains<const N: usize>(&self) -> Result<Gains<N>, ParamError> {
        Ok(Gains {
            kp: gain::<N>("kp", &self.kp)?,
            ki: gain::<N>("ki", &self.ki)?,
            kd: gain::<N>("kd", &self.kd)?,
        })
    }

    fn check_filter(&self) -> Result<(), ParamError> {
        fuzzyloop_params::within(
            "derivative_filter",
            self.derivative_filter,
            0.0,
            MAX_DERIVATIVE_FILTER,
            "a time constant in seconds; 0 = no filter",
        )
    }
}

/// The PID law for n = N: gains, the integrator and the derivative filter's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidLaw<const N: usize> {
    gains: Gains<N>,
    u_limit: SVector<f64, N>,
    /// Ts/(Tf + Ts) of the backward-Euler low-pass (1 = no filter); in (0, 1] for any Tf ≥ 0,
    /// so the filter is stable whatever Tf.
    filter_alpha: f64,
    /// ∫q̃ dt up to the previous period [rad·s].
    integral: SVector<f64, N>,
    /// v_f of the previous period; None before the first (the filter starts at the first
    /// measured q̇, not at 0, so that a controller joining a moving plant sees no transient).
    filtered_velocity: Option<SVector<f64, N>>,
    freeze_on_miss: bool,
    period: f64,
    /// 2·m1/Ts of the known model (diagnostic only).
    gain_limit: f64,
}

impl<const N: usize> PidLaw<N> {
    /// ∫q̃ dt per joint [rad·s] (what the next period's I term multiplies by Ki).
    pub fn integral(&self) -> SVector<f64, N> {
        self.integral
    }
}

impl<const N: usize> ControlLaw<N> for PidLaw<N> {
    fn update(&mut self, input: &ControlInput<N>, adapt: bool) -> ControlOutput<N> {
        let g = &self.gains;
        let position_error = input.position - input.desired.position;
        // A non-finite q̇ must not stick in the filter state: keep the previous value.
        let v = match self.filtered_velocity {
            None => input.velocity,
            Some(prev) => prev + (input.velocity - prev) * self.filter_alpha,
        };
        let v = if v.iter().all(|x| x.is_finite()) {
            self.filtered_velocity = Some(v);
            v
        } else {
            self.filtered_velocity.unwrap_or_else(SVector::zeros)
        };
        let integral_term = -g.ki.component_mul(&self.integral);
        let unsaturated_command =
            -g.kp.component_mul(&position_error) + integral_term - g.kd.component_mul(&v);
        let mut command = unsaturated_command;
        let mut saturated = false;
        for j in 0..N {
            let u = unsaturated_command[j];
            // NaN only from a NaN input: 0 is the safe command (as the other laws).
            let c = if u.is_nan() { 0.0 } else { u };
            command[j] = c.clamp(-self.u_limit[j], self.u_limit[j]);
            saturated |= command[j] != u;
            // Conditional integration: the integrator's own push on u is −Ki·q̃; while the
            // joint is saturated, integrate only when that push points back inside.
            let step = self.period * position_error[j];
            let winds_up = command[j] != u && (-step) * u > 0.0;
            let next = self.integral[j] + step;
            if adapt && !winds_up && next.is_finite() {
                self.integral[j] = next;
            }
        }
        ControlOutput {
            command,
            diagnostics: Diagnostics {
                filtered_error: SVector::zeros(),
                position_error,
                weight_bound_estimate: 0.0,
                approximation_bound_estimate: 0.0,
                robust_weight_term: SVector::zeros(),
                robust_approximation_term: SVector::zeros(),
                // The integral action is what compensates friction and gravity here.
                compensation: integral_term,
                unsaturated_command,
                effective_gain: g.kd.max(),
                gain_limit: self.gain_limit,
                saturated,
            },
        }
    }

    fn freezes_adaptation_on_miss(&self) -> bool {
        self.freeze_on_miss
    }
}

/// The PID law: `controller.law = "pid"`.
#[derive(Debug, Clone, Copy)]
pub struct Pid;

impl LawFamily for Pid {
    const NAME: &'static str = "pid";
    const DESCRIPTION: &'static str =
        "PID for comparison: derivative on the measured velocity (optional low-pass), conditional-integration anti-windup, no plant model";
    const TITLE: &'static str = "PID law";
    const LOGS: &'static [&'static str] = &["compensation"];
    const USES_KNOWN_MODEL: bool = false;
    type Params = PidParams;
    type Law<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send + 'static> =
        PidLaw<N>;

    fn validate<const N: usize>(p: &PidParams) -> Result<(), ParamError> {
        p.gains::<N>()?;
        p.check_filter()
    }

    fn build<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send + 'static>(
        p: &PidParams,
        ctx: LawContext<N, K>,
    ) -> Result<PidLaw<N>, ParamError> {
        let gains = p.gains::<N>()?;
        p.check_filter()?;
        crate::validate_output_limit(&ctx.u_limit).map_err(crate::family::control_param_error)?;
        if !(ctx.period.is_finite() && ctx.period > 0.0) {
            let rule = fuzzyloop_params::RULE_POSITIVE;
            return Err(ParamError::absolute("timing.period", ctx.period, rule));
        }
        Ok(PidLaw {
            gains,
            u_limit: ctx.u_limit,
            filter_alpha: ctx.period / (p.derivative_filter + ctx.period),
            integral: SVector::zeros(),
            filtered_velocity: None,
            freeze_on_miss: p.freeze_integrator_on_miss,
            period: ctx.period,
            gain_limit: crate::discrete_gain_limit(ctx.known.inertia_lower_bound(), ctx.period),
        })
    }

    /// Kd above 2·m1/Ts makes the sampled loop chatter (paper.md §4), as K does for the
    /// other laws.
    fn warnings(p: &PidParams, _dof: usize, m1: f64, period: f64) -> Vec<LawWarning> {
        let kd = p.kd.iter().cloned().fold(0.0, f64::max);
        let limit = crate::discrete_gain_limit(m1, period);
        if kd > limit {
            alloc::vec![LawWarning {
                keys: alloc::vec!["kd".into()],
                run_keys: alloc::vec!["timing.period"],
                message: alloc::format!(
                    "Kd = {kd:.3} exceeds the discrete-time limit 2*m1/Ts = {limit:.3}: the loop will chatter; lower kd or shorten timing.period"
                ),
            }]
        } else {
            Vec::new()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DesiredJoints, KnownInertia};

    fn law(p: &PidParams, u_limit: f64) -> PidLaw<1> {
        Pid::build::<1, _>(
            p,
            LawContext {
                known: KnownInertia::new(SVector::from([0.0023])),
                u_limit: SVector::from([u_limit]),
                period: 1e-3,
            },
        )
        .unwrap()
    }

    fn input(q: f64, qdot: f64, qd: f64) -> ControlInput<1> {
        ControlInput {
            position: SVector::from([q]),
            velocity: SVector::from([qdot]),
            desired: DesiredJoints {
                position: SVector::from([qd]),
                ..DesiredJoints::zeros()
            },
        }
    }

    #[test]
    fn pid_arithmetic_and_filter() {
        let p = PidParams {
            kp: alloc::vec![2.0],
            ki: alloc::vec![10.0],
            kd: alloc::vec![0.1],
            derivative_filter: 9e-3,
            freeze_integrator_on_miss: true,
        };
        let mut l = law(&p, 5.0);
        // First period: the filter starts at q̇, the integral at 0.
        let o = l.update(&input(0.1, 1.0, 0.0), true);
        assert!((o.command[0] - (-0.2 - 0.1)).abs() < 1e-15);
        assert!((l.integral()[0] - 1e-4).abs() < 1e-18);
        // Second: v_f = 1 + (0 − 1)·0.1 = 0.9; I term −10·1e-4.
        let o = l.update(&input(0.1, 0.0, 0.0), true);
        assert!((o.command[0] - (-0.2 - 1e-3 - 0.09)).abs() < 1e-12, "{o:?}");
        assert!((o.diagnostics.compensation[0] + 1e-3).abs() < 1e-15);
    }

    #[test]
    fn validate_names_the_key() {
        let mut p = PidParams {
            kd: alloc::vec![-1.0],
            ..Default::default()
        };
        assert_eq!(Pid::validate::<1>(&p).unwrap_err().key(), "kd[0]");
        p.kd = alloc::vec![0.1, 0.1];
        assert_eq!(Pid::validate::<1>(&p).unwrap_err().key(), "kd");
        p.kd = alloc::vec![0.1];
        p.ki = alloc::vec![f64::NAN];
        assert_eq!(Pid::validate::<1>(&p).unwrap_err().key(), "ki[0]");
        p.ki = alloc::vec![1.0];
        p.derivative_filter = -1e-3;
        assert_eq!(
            Pid::validate::<1>(&p).unwrap_err().key(),
            "derivative_filter"
        );
        p.derivative_filter = 0.0;
        assert!(Pid::validate::<1>(&p).is_ok());
        // Over the gain limit: a warning naming kd.
        p.kd = alloc::vec![10.0];
        let w = Pid::warnings(&p, 1, 0.0023, 1e-3);
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].keys, ["kd"]);
    }
}
