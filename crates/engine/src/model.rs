//! The configured plant model, built for the n the code is instantiated for. The models and
//! their n come from the registry (`fuzzyloop_config::registry`); nothing here names one.

use crate::BuildError;
use fuzzyloop_config::{PlantVisitor, ValidConfig};
use fuzzyloop_plant::Plant;

pub use fuzzyloop_config::{DofVisitor, SUPPORTED_DOF};

/// The configured plant model behind one pointer (built once, before the loop; the loop
/// calls it through a vtable and never allocates).
pub type DynPlant<const N: usize> = Box<dyn Plant<N> + Send>;

/// Call `v.visit::<n>()`; an n no registered model has is an error naming the supported ones.
pub fn with_dof<V: DofVisitor>(n: usize, v: V) -> Result<V::Output, BuildError> {
    fuzzyloop_config::with_dof(n, v).ok_or(BuildError::UnsupportedDof { dof: n })
}

/// Fails unless the config's plant has n = N.
pub(crate) fn check_dof<const N: usize>(cfg: &ValidConfig) -> Result<(), BuildError> {
    if cfg.dof() == N {
        Ok(())
    } else {
        Err(BuildError::DofMismatch {
            configured: cfg.dof(),
            built: N,
        })
    }
}

/// A model of n = M as a plant of n = N: Ok only when M = N. Rust cannot prove M = N to the
/// type checker without a runtime check (no const-generic equality bound on stable), so this
/// is a type-id comparison, once, when the plant is built; never in the loop.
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

/// The plant model of a validated config at its x(0), for n = N.
pub fn build_plant<const N: usize>(cfg: &ValidConfig) -> Result<DynPlant<N>, BuildError> {
    struct Build<'a, const N: usize>(&'a ValidConfig);
    impl<const N: usize> PlantVisitor for Build<'_, N> {
        type Output = Result<DynPlant<N>, BuildError>;
        fn visit<const M: usize, P: fuzzyloop_plant::PlantModel<M>>(
            self,
            params: &P::Params,
        ) -> Self::Output {
            let initial = self.0.plant.initial_state::<M>()?;
            let model = P::from_params(params, &initial)
                .map_err(|e| BuildError::Param(e.within("plant")))?;
            as_dof::<M, N>(Box::new(model))
        }
    }
    check_dof::<N>(cfg)?;
    cfg.plant.visit(Build::<N>(cfg))
}
