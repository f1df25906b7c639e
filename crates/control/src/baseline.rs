//! The paper's baseline without friction compensation, eq. (5.5), as a registered law
//! (`controller.law = "baseline"`, table `[controller.baseline]`): u = [known part] − K s. The
//! arithmetic is [`BaselineLaw`]'s.

use crate::family::{control_param_error, gains_from, ControlLaw, LawContext, LawFamily};
use crate::{BaselineLaw, ControlInput, ControlOutput, KnownModel};
use alloc::vec::Vec;
use fuzzyloop_params::ParamError;

/// The baseline's table `[controller.baseline]`: the same Λ and K as the robust law's defaults
/// (paper.md §5), so that `sim --controller both` compares like with like.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct BaselineParams {
    /// Λ per joint [1/s]: s = q̃̇ + Λ q̃ (4.1).
    pub lambda: Vec<f64>,
    /// K per joint [Nm·s/rad]: u = [known part] − K s (5.5).
    pub k: Vec<f64>,
}

impl Default for BaselineParams {
    fn default() -> Self {
        let g = crate::Gains::<1>::default();
        Self {
            lambda: g.lambda.iter().copied().collect(),
            k: g.k.iter().copied().collect(),
        }
    }
}

impl<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send> ControlLaw<N>
    for BaselineLaw<N, K>
{
    #[inline]
    fn update(&mut self, input: &ControlInput<N>, _adapt: bool) -> ControlOutput<N> {
        BaselineLaw::update(self, input)
    }
}

/// The baseline (5.5): `controller.law = "baseline"`.
#[derive(Debug, Clone, Copy)]
pub struct Baseline;

impl LawFamily for Baseline {
    const NAME: &'static str = "baseline";
    const DESCRIPTION: &'static str =
        "the paper's baseline (5.5): known part - K s, no friction compensation";
    const TITLE: &'static str = "baseline law (5.5)";
    const LOGS: &'static [&'static str] = &["s"];
    const USES_KNOWN_MODEL: bool = true;
    type Params = BaselineParams;
    type Law<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send + 'static> =
        BaselineLaw<N, K>;

    fn validate<const N: usize>(p: &BaselineParams) -> Result<(), ParamError> {
        gains_from::<N>(&p.lambda, &p.k).map(|_| ())
    }

    fn build<const N: usize, K: KnownModel<N> + Copy + core::fmt::Debug + Send + 'static>(
        p: &BaselineParams,
        ctx: LawContext<N, K>,
    ) -> Result<BaselineLaw<N, K>, ParamError> {
        let gains = gains_from::<N>(&p.lambda, &p.k)?;
        BaselineLaw::new(gains, ctx.known, ctx.u_limit, ctx.period).map_err(control_param_error)
    }
}
