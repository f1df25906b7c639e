//! Which plant model a config selects, and which n the code is instantiated for. This is
//! the one registry: adding a plant model touches this file (and the plant crate), never the
//! services, which only ask for "the configured plant of n = N".

use crate::BuildError;
use fuzzyloop_config::{Config, PlantModel};
use fuzzyloop_plant::{DcMotorLuGre, Plant, SerialChain, TwoLinkArm, CHAIN_DOF};

/// The configured plant model behind one pointer (built once, before the loop; the loop
/// calls it through a vtable and never allocates).
pub type DynPlant<const N: usize> = Box<dyn Plant<N> + Send>;

/// The numbers of degrees of freedom the engine, the samples and the services are built for.
pub const SUPPORTED_DOF: &[usize] = &[1, 2, CHAIN_DOF];

/// Code generic in n, run for the n a config asks for: `visit::<N>()` is called with N equal
/// to the runtime n (see [`with_dof`]).
pub trait DofVisitor {
    /// What the visit returns.
    type Output;
    /// Run for n = N.
    fn visit<const N: usize>(self) -> Self::Output;
}

/// Call `v.visit::<n>()`; an n the build does not support is an error naming the supported
/// ones.
pub fn with_dof<V: DofVisitor>(n: usize, v: V) -> Result<V::Output, BuildError> {
    match n {
        1 => Ok(v.visit::<1>()),
        2 => Ok(v.visit::<2>()),
        CHAIN_DOF => Ok(v.visit::<CHAIN_DOF>()),
        _ => Err(BuildError::UnsupportedDof { dof: n }),
    }
}

/// Fails unless the config's plant has n = N.
pub(crate) fn check_dof<const N: usize>(cfg: &Config) -> Result<(), BuildError> {
    if cfg.dof() == N {
        Ok(())
    } else {
        Err(BuildError::DofMismatch {
            configured: cfg.dof(),
            built: N,
        })
    }
}

/// A model of n = M as a plant of n = N: Ok only when M = N (the check is a type-id
/// comparison at build time, not in the loop).
fn as_dof<const M: usize, const N: usize>(
    p: Box<dyn Plant<M> + Send>,
) -> Result<DynPlant<N>, BuildError> {
    let any: Box<dyn core::any::Any> = Box::new(p);
    any.downcast::<DynPlant<N>>()
        .map(|b| *b)
        .map_err(|_| BuildError::DofMismatch {
            configured: M,
            built: N,
        })
}

/// The plant model of a validated config, for n = N.
pub fn build_plant<const N: usize>(cfg: &Config) -> Result<DynPlant<N>, BuildError> {
    check_dof::<N>(cfg)?;
    match cfg.plant.model {
        PlantModel::DcMotorLugre => {
            let motor = DcMotorLuGre::new(cfg.plant.motor_params()?).map_err(BuildError::Plant)?;
            as_dof::<1, N>(Box::new(motor))
        }
        PlantModel::TwoLinkArm => {
            let arm = TwoLinkArm::new(cfg.plant.arm_params()?).map_err(BuildError::Plant)?;
            as_dof::<2, N>(Box::new(arm))
        }
        PlantModel::SerialChain => {
            let chain = SerialChain::new(cfg.plant.chain_params()?).map_err(BuildError::Plant)?;
            as_dof::<CHAIN_DOF, N>(Box::new(chain))
        }
    }
}
