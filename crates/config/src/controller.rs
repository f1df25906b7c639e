//! `[controller]`: the law and what every law shares (output limit, the known model of the
//! plant, the trust-boundary budget, the velocity source). Each law's own parameters are its
//! table `[controller.<law>]`, owned by the law's file in the control crate and listed once in
//! the [registry](crate::registry).

use crate::error::{invalid, joints, param_error, ConfigError};
use fuzzyloop_control::velocity::{VelocityEstimation, DEFAULT_ALPHA, DEFAULT_BETA};
use fuzzyloop_control::{validate_output_limit, ControlError, LawFamily};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// The controller's known part of f(x) (4.4).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum KnownModelKind {
    /// The plant model's structure with the controller's parameters (motor:
    /// `controller.known_inertia`; arm and chain: the plant's scaled by 1 +
    /// `controller.model_error`).
    #[default]
    Nominal,
    /// No known part (0): m1 for the gain limit from `controller.inertia_lower_bound`.
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum VelocityEstimatorKind {
    /// The q̇ the plant sends (its tachometer, or the exact q̇ without a sensor model).
    Measured,
    /// (q_k − q_{k−1})/Ts from the measured positions.
    FiniteDifference,
    /// The alpha-beta filter on the measured positions (`alpha`, `beta`).
    AlphaBeta,
}

/// The controller's velocity source (`fuzzyloop_control::velocity`; default: measured).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct VelocityConfig {
    /// measured | finite_difference | alpha_beta.
    pub estimator: VelocityEstimatorKind,
    /// α of the alpha-beta filter [1] (0 < α < 2).
    pub alpha: f64,
    /// β of the alpha-beta filter [1] (0 < β < 4 − 2α).
    pub beta: f64,
}

impl Default for VelocityConfig {
    fn default() -> Self {
        Self {
            estimator: VelocityEstimatorKind::Measured,
            alpha: DEFAULT_ALPHA,
            beta: DEFAULT_BETA,
        }
    }
}

/// Code generic in the law: `visit::<F>(params)` is called with the selected law's family and
/// its table (see [`ControllerConfig::visit_law`]).
pub trait LawVisitor {
    /// What the visit returns.
    type Output;
    /// Run for law family `F` with its table `params`.
    fn visit<F: LawFamily>(self, params: &F::Params) -> Self::Output;
}

macro_rules! config_laws {
    ($($table:ident : $var:ident => $fam:ty;)*) => {
        $(
            const _: () = assert!(
                crate::registry::same_str(stringify!($table), <$fam as LawFamily>::NAME),
                "a registry line's table key must be the law's NAME"
            );
        )*

        /// Which law (`controller.law`), one variant per line of the registry.
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum LawKind {
            $(
                #[doc = concat!("`", stringify!($table), "`: see the law's `DESCRIPTION`.")]
                $var,
            )*
        }

        impl LawKind {
            /// Every registered law, in registry order.
            pub const ALL: &'static [LawKind] = &[$(LawKind::$var),*];

            /// Its `controller.law` value (and table key).
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$var => <$fam as LawFamily>::NAME,)*
                }
            }

            /// One line on what it is.
            pub fn description(self) -> &'static str {
                match self {
                    $(Self::$var => <$fam as LawFamily>::DESCRIPTION,)*
                }
            }

            /// Its name in figure titles (the law's `TITLE`).
            pub fn title(self) -> &'static str {
                match self {
                    $(Self::$var => <$fam as LawFamily>::TITLE,)*
                }
            }

            /// Whether it adds the known part of f(x) (4.4).
            pub fn uses_known_model(self) -> bool {
                match self {
                    $(Self::$var => <$fam as LawFamily>::USES_KNOWN_MODEL,)*
                }
            }

            /// The law called `name`.
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|l| l.name() == name)
            }
        }

        /// The controller (paper.md §5 defaults).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[derive(schemars::JsonSchema)]
        #[serde(deny_unknown_fields, default)]
        pub struct ControllerConfig {
            /// The law (`robust`, `baseline`, …: `fuzzyloop config keys controller`).
            pub law: LawKind,
            /// Symmetric output limit per joint [Nm].
            pub u_limit: Vec<f64>,
            /// The inertia the controller believes (known part J q̈_r) [kg·m²]; empty = the
            /// plant's. Motor only.
            pub known_inertia: Vec<f64>,
            /// nominal | none: whether the law adds a known part of f(x) (4.4) — the motor's
            /// M q̈_r, the arm's M̂ q̈_r + Ĉ q̇_r + ĝ — or none at all (0; the FLS and the
            /// robust terms carry everything).
            pub known_model: KnownModelKind,
            /// `known_model = "none"` only: m1 of m1·I ≤ M(q) [kg·m²] for the discrete-time
            /// gain limit 2·m1/Ts (paper.md §4), finite and > 0; absent = the configured plant
            /// model's own m1. Not printed when absent.
            #[serde(skip_serializing_if = "Option::is_none")]
            pub inertia_lower_bound: Option<f64>,
            /// Models other than the motor: the fraction e [1] by which the controller's nominal
            /// model is off — the plant's with every mass and inertia times (1 + e); absent =
            /// 0 (exact model). Finite and > −1.
            #[serde(skip_serializing_if = "Option::is_none")]
            pub model_error: Option<f64>,
            /// Most periods the controller advances its trajectory to catch up for one
            /// received state (states were lost, or a sequence number jumped ahead); bounds
            /// the work of a real-time period whatever a sample says (default 1000).
            pub max_catch_up: u32,
            /// Where the law's q̇ comes from (`[controller.velocity]`).
            pub velocity: VelocityConfig,
            $(
                #[doc = concat!("`[controller.", stringify!($table), "]`: the parameters of `controller.law = \"", stringify!($table), "\"`; absent = its defaults (filled in for the selected law when the file is loaded). The tables of other laws may be given (`sim --controller both`, `replay --controller`).")]
                #[serde(skip_serializing_if = "Option::is_none")]
                pub $table: Option<<$fam as LawFamily>::Params>,
            )*
        }

        impl Default for ControllerConfig {
            fn default() -> Self {
                Self {
                    law: LawKind::ALL[0],
                    u_limit: vec![fuzzyloop_control::defaults::U_LIMIT],
                    known_inertia: vec![],
                    known_model: KnownModelKind::Nominal,
                    inertia_lower_bound: None,
                    model_error: None,
                    max_catch_up: 1000,
                    velocity: VelocityConfig::default(),
                    $($table: None,)*
                }
            }
        }

        impl ControllerConfig {
            /// Run `v` for `law` with its table (its defaults when absent).
            pub fn visit_law<V: LawVisitor>(&self, law: LawKind, v: V) -> V::Output {
                match law {
                    $(
                        LawKind::$var => match &self.$table {
                            Some(p) => v.visit::<$fam>(p),
                            None => v.visit::<$fam>(&Default::default()),
                        },
                    )*
                }
            }

            /// Make the selected law's table explicit.
            pub fn fill_law_defaults(&mut self) {
                match self.law {
                    $(
                        LawKind::$var => {
                            if self.$table.is_none() {
                                self.$table = Some(Default::default());
                            }
                        }
                    )*
                }
            }

            /// Every law's table, its defaults where absent (the key reference lists them all).
            pub(crate) fn fill_every_table(&mut self) {
                $(
                    if self.$table.is_none() {
                        self.$table = Some(Default::default());
                    }
                )*
            }

            /// The laws whose tables are to be checked: the selected one and every one given.
            pub(crate) fn laws_to_check(&self) -> Vec<LawKind> {
                let mut v = vec![self.law];
                $(
                    if self.$table.is_some() && self.law != LawKind::$var {
                        v.push(LawKind::$var);
                    }
                )*
                v
            }
        }
    };
}

crate::control_laws!(config_laws);

crate::by_name!(LawKind, "law");

impl ControllerConfig {
    /// Check `law`'s table for a plant with N joints; an error names the key under
    /// `controller.<law>.`.
    pub fn check_law<const N: usize>(&self, law: LawKind) -> Result<(), ConfigError> {
        struct Check<const N: usize>(LawKind);
        impl<const N: usize> LawVisitor for Check<N> {
            type Output = Result<(), ConfigError>;
            fn visit<F: LawFamily>(self, params: &F::Params) -> Self::Output {
                F::validate::<N>(params)
                    .map_err(|e| param_error(e, &format!("controller.{}", self.0.name())))
            }
        }
        self.visit_law(law, Check::<N>(law))
    }

    /// The output limit, checked by `fuzzyloop_control::validate_output_limit`.
    pub fn output_limit<const N: usize>(&self) -> Result<SVector<f64, N>, ConfigError> {
        joints("controller.u_limit", &self.u_limit, N)?;
        let u = SVector::from_column_slice(&self.u_limit);
        validate_output_limit(&u).map_err(|e| match e {
            ControlError::JointNotPositive { joint, value, .. } => invalid(
                &format!("controller.u_limit[{joint}]"),
                value,
                crate::error::RULE_POSITIVE,
            ),
            e => invalid("controller.u_limit", &self.u_limit, format!("{e:?}")),
        })?;
        Ok(u)
    }

    /// The configured velocity estimator (None: the measured q̇), checked by its `validate`
    /// (the alpha-beta gains are checked whichever estimator is selected); an error names the
    /// `controller.velocity.` key.
    pub fn velocity_estimation(&self) -> Result<Option<VelocityEstimation>, ConfigError> {
        let v = &self.velocity;
        let ab = VelocityEstimation::AlphaBeta {
            alpha: v.alpha,
            beta: v.beta,
        };
        ab.validate()
            .map_err(|e| invalid(&format!("controller.velocity.{}", e.name), e.value, e.rule))?;
        Ok(match v.estimator {
            VelocityEstimatorKind::Measured => None,
            VelocityEstimatorKind::FiniteDifference => Some(VelocityEstimation::FiniteDifference),
            VelocityEstimatorKind::AlphaBeta => Some(ab),
        })
    }
}
