//! The controller's known part of f(x) (paper eq. 4.4) for each registered plant model, as
//! one enum generated from the registry (`fuzzyloop_config::plant_models!`), so that the law
//! holds it by value: [`Law`](crate::Law) stays `Copy`, the motor path keeps its statically
//! dispatched `KnownInertia` arithmetic (bit-identical), and the loop neither allocates nor
//! goes through a vtable. (A `Box<dyn KnownModel<N> + Send>` would do the job too, but would
//! make the law non-`Copy`, put a heap pointer and an indirect call in every period, and need
//! a clone-through-vtable for the controller's restart copy.) Each model's nominal model is
//! its own (`fuzzyloop_plant::PlantModel::Nominal`), in the model's file.

use crate::BuildError;
use fuzzyloop_config::{KnownModelKind, PlantModel, ValidConfig};
use fuzzyloop_control::{ControlError, KnownModel, NoKnownModel};
use nalgebra::SVector;

/// The first M entries of an N-vector as an M-vector. Only called where M = N (a variant is
/// built only for its model's n, checked by `check_dof`), so the copy is exact.
#[inline]
fn resize<const N: usize, const M: usize>(v: &SVector<f64, N>) -> SVector<f64, M> {
    SVector::from_fn(|i, _| v[i])
}

macro_rules! known_parts {
    ($($table:ident : $var:ident => $ty:ty, $n:literal;)*) => {
        /// The known model of the configured plant, for n = N: one variant per registered
        /// model (holding that model's `Nominal`, of its own n), and `None`.
        #[derive(Debug, Clone, Copy, PartialEq)]
        // By value on purpose (see the module doc): boxing the chain's M̂ would put a heap
        // pointer in the loop.
        #[allow(clippy::large_enum_variant)]
        pub enum KnownPart<const N: usize> {
            $(
                #[doc = concat!("The nominal model of `plant.", stringify!($table), "` (n = ", stringify!($n), ").")]
                $var(<$ty as fuzzyloop_plant::PlantModel<$n>>::Nominal),
            )*
            /// `controller.known_model = "none"`: 0, with m1 from
            /// `Config::unmodelled_inertia_lower_bound`.
            None(NoKnownModel),
        }

        impl<const N: usize> KnownPart<N> {
            /// The known model the config asks for, for a plant of n = N (checked).
            pub fn from_config(cfg: &ValidConfig) -> Result<Self, BuildError> {
                crate::check_dof::<N>(cfg)?;
                if cfg.controller.known_model == KnownModelKind::None {
                    return Ok(Self::None(NoKnownModel {
                        inertia_lower_bound: cfg.unmodelled_inertia_lower_bound()?,
                    }));
                }
                let spec = cfg.nominal_spec();
                let table = |e: fuzzyloop_params::ParamError| BuildError::Param(e.within("controller"));
                Ok(match cfg.plant.model {
                    $(
                        PlantModel::$var => {
                            let nominal = match &cfg.plant.$table {
                                Some(p) => <$ty as fuzzyloop_plant::PlantModel<$n>>::nominal(p, &spec),
                                None => <$ty as fuzzyloop_plant::PlantModel<$n>>::nominal(&Default::default(), &spec),
                            };
                            Self::$var(nominal.map_err(table)?)
                        }
                    )*
                })
            }

            /// n of the model this known part is for (N for `None`).
            fn model_dof(&self) -> usize {
                match self {
                    $(Self::$var(_) => $n,)*
                    Self::None(_) => N,
                }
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
                    $(
                        // Built only for N = its n, so the copies are exact.
                        Self::$var(k) => resize::<$n, N>(&k.known_part(
                            &resize::<N, $n>(q),
                            &resize::<N, $n>(qdot),
                            &resize::<N, $n>(qdot_r),
                            &resize::<N, $n>(qddot_r),
                        )),
                    )*
                    Self::None(m) => m.known_part(q, qdot, qdot_r, qddot_r),
                }
            }

            fn inertia_lower_bound(&self) -> f64 {
                match self {
                    $(Self::$var(k) => k.inertia_lower_bound(),)*
                    Self::None(m) => KnownModel::<N>::inertia_lower_bound(m),
                }
            }

            fn validate(&self) -> Result<(), ControlError> {
                if self.model_dof() != N {
                    return Err(ControlError::NotPositive {
                        name: "known_model_dof",
                        value: N as f64,
                    });
                }
                match self {
                    $(Self::$var(k) => k.validate(),)*
                    Self::None(m) => KnownModel::<N>::validate(m),
                }
            }
        }
    };
}

fuzzyloop_config::plant_models!(known_parts);

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloop_config::Config;
    use fuzzyloop_plant::{ArmDynamics, ChainDynamics, InitialState, NominalArm};

    fn arm_dynamics(cfg: &Config) -> ArmDynamics {
        let table = cfg.plant.arm.as_ref().expect("[plant.arm]");
        table.params(&InitialState::at_rest()).unwrap().dynamics
    }

    fn chain_dynamics(cfg: &Config) -> ChainDynamics {
        let table = cfg.plant.chain.as_ref().expect("[plant.chain]");
        table.params(&InitialState::at_rest()).unwrap().dynamics
    }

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
        let k = KnownPart::<2>::from_config(&cfg.clone().validated().unwrap()).unwrap();
        let nominal = arm_dynamics(&cfg).scaled(1.2);
        assert_eq!(k, KnownPart::TwoLinkArm(NominalArm::new(nominal)));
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
        let exact = KnownPart::<2>::from_config(&arm_config(None).validated().unwrap()).unwrap();
        assert_eq!(
            exact,
            KnownPart::TwoLinkArm(NominalArm::new(arm_dynamics(&cfg)))
        );
    }

    #[test]
    fn motor_known_part_is_the_known_inertia() {
        let cfg = Config::default();
        let k = KnownPart::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
        assert_eq!(
            k,
            KnownPart::DcMotorLugre(fuzzyloop_control::KnownInertia::new(SVector::from([
                0.0023
            ])))
        );
        // And the arm's config is refused for n = 1, naming both sizes.
        let e = KnownPart::<1>::from_config(&arm_config(None).validated().unwrap()).unwrap_err();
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
        let k = KnownPart::<6>::from_config(&cfg.clone().validated().unwrap()).unwrap();
        let nominal = chain_dynamics(&cfg).scaled(1.2);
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
            KnownPart::<2>::from_config(&cfg.clone().validated().unwrap()),
            Err(BuildError::DofMismatch {
                configured: 6,
                built: 2
            })
        ));
        assert!(matches!(
            crate::build_plant::<2>(&cfg.clone().validated().unwrap()),
            Err(BuildError::DofMismatch {
                configured: 6,
                built: 2
            })
        ));
        // "none": 0, with the plant's own m1 unless configured.
        cfg.controller.known_model = KnownModelKind::None;
        cfg.controller.model_error = None;
        let k = KnownPart::<6>::from_config(&cfg.clone().validated().unwrap()).unwrap();
        assert_eq!(k.known_part(&q, &q, &q, &a), SVector::<f64, 6>::zeros());
        let own = chain_dynamics(&cfg).inertia_lower_bound();
        assert_eq!(k.inertia_lower_bound(), own);
        cfg.controller.inertia_lower_bound = Some(0.01);
        let k = KnownPart::<6>::from_config(&cfg.clone().validated().unwrap()).unwrap();
        assert_eq!(k.inertia_lower_bound(), 0.01);
    }
}
