//! The controller's known part of f(x) (paper eq. 4.4) for each plant model, as one enum so
//! that the law holds it by value: [`Law`](crate::Law) stays `Copy`, the motor path keeps its
//! statically dispatched `KnownInertia` arithmetic (bit-identical), and the loop neither
//! allocates nor goes through a vtable. (A `Box<dyn KnownModel<N> + Send>` would do the job
//! too, but would make the law non-`Copy`, put a heap pointer and an indirect call in every
//! period, and need a clone-through-vtable for the controller's restart copy.)

use crate::BuildError;
use fuzzyloop_config::{Config, KnownModelKind, PlantModel};
use fuzzyloop_control::{ControlError, KnownInertia, KnownModel, NoKnownModel};
use fuzzyloop_plant::{ArmDynamics, ChainDynamics, CHAIN_DOF};
use nalgebra::{SMatrix, SVector};

/// The nominal arm model as the controller's known part, n = 2:
/// M̂(q) q̈_r + Ĉ(q, q̇) q̇_r + ĝ(q) = `ArmDynamics::model_torque` of the nominal parameters
/// (the formulas live only in the plant crate), m1 = its `inertia_lower_bound`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalArm {
    /// The nominal parameters (the plant's, scaled by 1 + `controller.model_error`).
    pub dynamics: ArmDynamics,
    /// m1 of the nominal model, computed once.
    inertia_lower_bound: f64,
}

impl NominalArm {
    /// The known part of the arm with nominal parameters `dynamics`.
    pub fn new(dynamics: ArmDynamics) -> Self {
        Self {
            dynamics,
            inertia_lower_bound: dynamics.inertia_lower_bound(),
        }
    }
}

impl KnownModel<2> for NominalArm {
    fn known_part(
        &self,
        q: &SVector<f64, 2>,
        qdot: &SVector<f64, 2>,
        qdot_r: &SVector<f64, 2>,
        qddot_r: &SVector<f64, 2>,
    ) -> SVector<f64, 2> {
        self.dynamics.model_torque(q, qdot, qdot_r, qddot_r)
    }

    fn inertia_lower_bound(&self) -> f64 {
        self.inertia_lower_bound
    }

    /// `ArmDynamics::validate`, reported as a non-positive `known_model` parameter.
    fn validate(&self) -> Result<(), ControlError> {
        match self.dynamics.validate() {
            Ok(()) => Ok(()),
            Err(e) => Err(ControlError::NotPositive {
                name: "model_error",
                value: e.value(),
            }),
        }
    }
}

/// The nominal chain model as the controller's known part, n = 6: M̂ q̈_r + ĝ(q)
/// (`ChainDynamics::model_torque`; C = 0), m1 = its `inertia_lower_bound`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalChain {
    /// The nominal parameters (the plant's, scaled by 1 + `controller.model_error`).
    pub dynamics: ChainDynamics,
    /// M̂, computed once (constant).
    mass: SMatrix<f64, CHAIN_DOF, CHAIN_DOF>,
    inertia_lower_bound: f64,
}

impl NominalChain {
    /// The known part of the chain with nominal parameters `dynamics`.
    pub fn new(dynamics: ChainDynamics) -> Self {
        Self {
            dynamics,
            mass: dynamics.mass_matrix(),
            inertia_lower_bound: dynamics.inertia_lower_bound(),
        }
    }

    /// M̂ q̈_r + ĝ(q): `ChainDynamics::model_torque` with M̂ precomputed (same arithmetic).
    #[inline]
    fn torque(
        &self,
        q: &SVector<f64, CHAIN_DOF>,
        qddot_r: &SVector<f64, CHAIN_DOF>,
    ) -> SVector<f64, CHAIN_DOF> {
        self.mass * qddot_r + self.dynamics.gravity(q)
    }
}

/// The known model of the configured plant, for n = N.
#[derive(Debug, Clone, Copy, PartialEq)]
// By value on purpose (see the module doc): boxing the chain's M̂ would put a heap pointer in
// the loop.
#[allow(clippy::large_enum_variant)]
pub enum KnownPart<const N: usize> {
    /// The motor: M = diag(known inertia), known part M q̈_r (Sec. V).
    Inertia(KnownInertia<N>),
    /// The 2-link arm (only ever built with N = 2, see [`KnownPart::from_config`]).
    Arm(NominalArm),
    /// The 6-joint chain (only ever built with N = 6).
    Chain(NominalChain),
    /// `controller.known_model = "none"`: 0, with m1 from
    /// `Config::unmodelled_inertia_lower_bound`.
    None(NoKnownModel),
}

#[inline]
fn to2<const N: usize>(v: &SVector<f64, N>) -> SVector<f64, 2> {
    SVector::from([v[0], v[1]])
}

impl<const N: usize> KnownPart<N> {
    /// The known model the config asks for, for a plant of n = N (checked).
    pub fn from_config(cfg: &Config) -> Result<Self, BuildError> {
        crate::check_dof::<N>(cfg)?;
        if cfg.controller.known_model == KnownModelKind::None {
            return Ok(Self::None(NoKnownModel {
                inertia_lower_bound: cfg.unmodelled_inertia_lower_bound()?,
            }));
        }
        Ok(match cfg.plant.model {
            PlantModel::DcMotorLugre => Self::Inertia(cfg.known_model::<N>()?),
            // check_dof made N = 2 here.
            PlantModel::TwoLinkArm => Self::Arm(NominalArm::new(cfg.arm_known_dynamics()?)),
            // check_dof made N = 6 here.
            PlantModel::SerialChain => Self::Chain(NominalChain::new(cfg.chain_known_dynamics()?)),
        })
    }
}

impl<const N: usize> KnownModel<N> for KnownPart<N> {
    #[inline]
    fn known_part(
        &self,
        q: &SVector<f64, N>,
        qdot: &SVector<f64, N>,
        qdot_r: &SVector<f64, N>,
        qddot_r: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        match self {
            Self::Inertia(m) => m.known_part(q, qdot, qdot_r, qddot_r),
            Self::Arm(a) => {
                // Constructed only for N = 2, so the indices 0, 1 exist and the copy is exact.
                let t = a.known_part(&to2(q), &to2(qdot), &to2(qdot_r), &to2(qddot_r));
                SVector::from_fn(|i, _| t[i])
            }
            Self::Chain(c) => {
                // Constructed only for N = 6: the copies are exact.
                let q6 = SVector::<f64, CHAIN_DOF>::from_fn(|i, _| q[i]);
                let a6 = SVector::<f64, CHAIN_DOF>::from_fn(|i, _| qddot_r[i]);
                let t = c.torque(&q6, &a6);
                SVector::from_fn(|i, _| t[i])
            }
            Self::None(m) => m.known_part(q, qdot, qdot_r, qddot_r),
        }
    }

    fn inertia_lower_bound(&self) -> f64 {
        match self {
            Self::Inertia(m) => m.inertia_lower_bound(),
            Self::Arm(a) => a.inertia_lower_bound(),
            Self::Chain(c) => c.inertia_lower_bound,
            Self::None(m) => KnownModel::<N>::inertia_lower_bound(m),
        }
    }

    fn validate(&self) -> Result<(), ControlError> {
        match self {
            Self::Inertia(m) => m.validate(),
            Self::Arm(a) => {
                if N != 2 {
                    return Err(ControlError::NotPositive {
                        name: "known_model_dof",
                        value: N as f64,
                    });
                }
                a.validate()
            }
            Self::Chain(c) => {
                if N != CHAIN_DOF {
                    return Err(ControlError::NotPositive {
                        name: "known_model_dof",
                        value: N as f64,
                    });
                }
                c.dynamics
                    .validate()
                    .map_err(|e| ControlError::NotPositive {
                        name: "model_error",
                        value: e.value(),
                    })
            }
            Self::None(m) => KnownModel::<N>::validate(m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm_config(model_error: Option<f64>) -> Config {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/arm.toml"
        ))
        .unwrap();
        let mut cfg = Config::from_toml_str(&text).unwrap();
        cfg.controller.model_error = model_error;
        cfg
    }

    #[test]
    fn arm_known_part_is_the_nominal_model_torque() {
        // Exact equality: the known part is model_torque of the scaled parameters, nothing
        // else; m1 is the nominal inertia_lower_bound.
        let cfg = arm_config(Some(0.2));
        let k = KnownPart::<2>::from_config(&cfg).unwrap();
        let nominal = cfg.plant.arm_params().unwrap().dynamics.scaled(1.2);
        assert_eq!(k, KnownPart::Arm(NominalArm::new(nominal)));
        let (q, qd, qdr, qddr) = (
            SVector::from([0.3, -1.1]),
            SVector::from([0.7, 0.2]),
            SVector::from([0.5, -0.4]),
            SVector::from([2.0, 3.0]),
        );
        assert_eq!(
            k.known_part(&q, &qd, &qdr, &qddr),
            nominal.model_torque(&q, &qd, &qdr, &qddr)
        );
        assert_eq!(k.inertia_lower_bound(), nominal.inertia_lower_bound());
        assert!(k.validate().is_ok());
        // model_error absent = the plant's own arm.
        let exact = KnownPart::<2>::from_config(&arm_config(None)).unwrap();
        assert_eq!(
            exact,
            KnownPart::Arm(NominalArm::new(cfg.plant.arm_params().unwrap().dynamics))
        );
    }

    #[test]
    fn motor_known_part_is_the_known_inertia() {
        let cfg = Config::default();
        let k = KnownPart::<1>::from_config(&cfg).unwrap();
        assert_eq!(k, KnownPart::Inertia(cfg.known_model::<1>().unwrap()));
        // And the arm's config is refused for n = 1, naming both sizes.
        let e = KnownPart::<1>::from_config(&arm_config(None)).unwrap_err();
        assert!(matches!(
            e,
            BuildError::DofMismatch {
                configured: 2,
                built: 1
            }
        ));
    }

    #[test]
    fn chain_and_no_model_known_parts() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/chain.toml"
        ))
        .unwrap();
        let mut cfg = Config::from_toml_str(&text).unwrap();
        let k = KnownPart::<6>::from_config(&cfg).unwrap();
        let nominal = cfg.plant.chain_params().unwrap().dynamics.scaled(1.2);
        let q = SVector::<f64, 6>::from_fn(|i, _| 0.2 * i as f64 - 0.5);
        let a = SVector::<f64, 6>::from_fn(|i, _| 1.0 + i as f64);
        // The precomputed M̂ gives exactly ChainDynamics::model_torque.
        assert_eq!(
            k.known_part(&q, &q, &q, &a),
            nominal.model_torque(&q, &q, &q, &a)
        );
        assert_eq!(k.inertia_lower_bound(), nominal.inertia_lower_bound());
        // The chain's config is refused for n = 2, naming both sizes.
        assert!(matches!(
            KnownPart::<2>::from_config(&cfg),
            Err(BuildError::DofMismatch {
                configured: 6,
                built: 2
            })
        ));
        assert!(matches!(
            crate::build_plant::<2>(&cfg),
            Err(BuildError::DofMismatch {
                configured: 6,
                built: 2
            })
        ));
        // "none": 0, with the plant's own m1 unless configured.
        cfg.controller.known_model = KnownModelKind::None;
        cfg.controller.model_error = None;
        let k = KnownPart::<6>::from_config(&cfg).unwrap();
        assert_eq!(k.known_part(&q, &q, &q, &a), SVector::<f64, 6>::zeros());
        let own = cfg
            .plant
            .chain_params()
            .unwrap()
            .dynamics
            .inertia_lower_bound();
        assert_eq!(k.inertia_lower_bound(), own);
        cfg.controller.inertia_lower_bound = Some(0.01);
        let k = KnownPart::<6>::from_config(&cfg).unwrap();
        assert_eq!(k.inertia_lower_bound(), 0.01);
    }
}
