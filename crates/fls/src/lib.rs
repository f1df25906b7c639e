//! Fuzzy logic system (FLS) of Tang & Vélez-Díaz (2003), Sec. III, eqs. (3.1)–(3.5).
//!
//! Singleton fuzzifier, Gaussian membership functions (3.2), product inference and the
//! centre-average defuzzifier give the normalised fuzzy basis functions ξ(x) (3.4) and the
//! output y = W ξ(x) (3.5).
//!
//! The basis is computed from the exponents with the largest one subtracted first
//! (log-sum-exp), so it never underflows to 0/0 even when x is many σ away from every centre.
//!
//! [`PerJointBasis`] / [`PerJointSystem`] are the same FLS with one rule base per joint on
//! that joint's own inputs: the paper's ξ is then the concatenation of the per-joint bases and
//! W is block diagonal (docs/arm.md, "FLS structure").
//!
//! Sizes are compile-time: `I` inputs, `O` outputs and a rule *capacity* `CAP`; the number of
//! rules actually used is chosen at run time (≤ `CAP`), unused slots of ξ are exactly 0.
//! W ξ (3.5) and ‖ξ‖ are summed over the rules in use only, in the order a product over the
//! whole capacity would add them, so they cost the rules, not the capacity, and give the same
//! bits ([`FuzzyBasis::weigh`], [`FuzzyBasis::norm`]). Nothing here allocates.
//!
//! ```
//! use fuzzyloop_fls::{FuzzyBasis, FuzzySystem, Rule};
//! use nalgebra::{SMatrix, SVector};
//! // The paper's Sec. V example: input q̇, rules "q̇ is P" and "q̇ is N".
//! let basis = FuzzyBasis::<1, 2>::new(&[
//!     Rule::new([0.05], [0.05]).unwrap(),
//!     Rule::new([-0.05], [0.05]).unwrap(),
//! ]).unwrap();
//! let fls = FuzzySystem::<1, 1, 2>::new(basis, SMatrix::from_row_slice(&[0.34, -0.34]));
//! let xi = fls.basis().basis(&SVector::from([3.0]));
//! assert!((xi.sum() - 1.0).abs() < 1e-12);
//! let y = fls.output(&SVector::from([3.0]));
//! assert!((y[0] - 0.34).abs() < 1e-9); // far on the positive side: y = W1
//! ```
#![no_std]

use nalgebra::{SMatrix, SVector};

/// Why a rule or rule base was rejected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FlsError {
    /// A Gaussian width σ was not finite and strictly positive (eq. 3.2 divides by σ).
    NonPositiveWidth { input: usize, value: f64 },
    /// A centre x̄ was NaN or infinite.
    NonFiniteCentre { input: usize, value: f64 },
    /// No rule at all: ξ (3.4) would be 0/0.
    NoRules,
    /// More rules than the compile-time capacity.
    TooManyRules { given: usize, capacity: usize },
}

impl core::fmt::Display for FlsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonPositiveWidth { input, value } => {
                write!(
                    f,
                    "Gaussian width sigma of input {input} is {value}; it must be finite and > 0"
                )
            }
            Self::NonFiniteCentre { input, value } => {
                write!(
                    f,
                    "Gaussian centre of input {input} is {value}; it must be finite"
                )
            }
            Self::NoRules => write!(f, "a fuzzy system needs at least one rule"),
            Self::TooManyRules { given, capacity } => {
                write!(
                    f,
                    "{given} rules given but at most {capacity} are supported"
                )
            }
        }
    }
}

impl core::error::Error for FlsError {}

/// One rule's antecedent: a Gaussian set per input, μ(xᵢ) = exp(−((xᵢ − x̄ᵢ)/σᵢ)²) (3.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rule<const I: usize> {
    /// Centres x̄ᵢˡ.
    pub centre: [f64; I],
    /// Widths σᵢˡ (> 0).
    pub width: [f64; I],
}

impl<const I: usize> Rule<I> {
    /// A rule with the given centres and widths, checked.
    pub fn new(centre: [f64; I], width: [f64; I]) -> Result<Self, FlsError> {
        for i in 0..I {
            if !centre[i].is_finite() {
                return Err(FlsError::NonFiniteCentre {
                    input: i,
                    value: centre[i],
                });
            }
            if !(width[i].is_finite() && width[i] > 0.0) {
                return Err(FlsError::NonPositiveWidth {
                    input: i,
                    value: width[i],
                });
            }
        }
        Ok(Self { centre, width })
    }

    /// ln Πᵢ μ_Aᵢˡ(xᵢ) = −Σᵢ ((xᵢ − x̄ᵢ)/σᵢ)²: the log of the product inference of (3.2)–(3.3).
    #[inline]
    pub fn log_firing_strength(&self, x: &SVector<f64, I>) -> f64 {
        let mut e = 0.0;
        for i in 0..I {
            let d = (x[i] - self.centre[i]) / self.width[i];
            e -= d * d;
        }
        e
    }
}

/// 1/σ, at most `f64::MAX`: a subnormal σ (below 1/`f64::MAX`) would give ∞ and
/// (x − x̄)·∞ = NaN at x = x̄, where the quotient was 0.
fn inverse_width(width: f64) -> f64 {
    (1.0 / width).min(f64::MAX)
}

/// The normalised fuzzy basis functions ξ(x) of eq. (3.4), for up to `CAP` rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzyBasis<const I: usize, const CAP: usize> {
    rules: [Rule<I>; CAP],
    /// 1/σᵢˡ of each rule, taken once: (xᵢ − x̄ᵢ)·(1/σᵢ) in [`basis`](Self::basis) instead of
    /// a division per rule and input every period (≤ 1 ulp from the quotient, unless σ is
    /// below 1/`f64::MAX` and the reciprocal is clamped).
    inverse_width: [[f64; I]; CAP],
    len: usize,
}

impl<const I: usize, const CAP: usize> FuzzyBasis<I, CAP> {
    /// Whether `len` rules fit a basis: 1..=CAP ([`FlsError::NoRules`],
    /// [`FlsError::TooManyRules`]). The rule [`new`](Self::new) applies.
    pub fn check_rule_count(len: usize) -> Result<(), FlsError> {
        if len == 0 {
            return Err(FlsError::NoRules);
        }
        if len > CAP {
            return Err(FlsError::TooManyRules {
                given: len,
                capacity: CAP,
            });
        }
        Ok(())
    }

    /// A rule base from 1..=CAP rules.
    pub fn new(rules: &[Rule<I>]) -> Result<Self, FlsError> {
        Self::check_rule_count(rules.len())?;
        let filler = rules[0];
        let mut all = [filler; CAP];
        all[..rules.len()].copy_from_slice(rules);
        Ok(Self {
            rules: all,
            inverse_width: all.map(|r| r.width.map(inverse_width)),
            len: rules.len(),
        })
    }

    /// Number of rules in use (N in the paper).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never true: a basis has at least one rule.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The rules in use.
    pub fn rules(&self) -> &[Rule<I>] {
        &self.rules[..self.len]
    }

    /// ξ(x), eq. (3.4), computed as softmax of the log firing strengths (log-sum-exp): the
    /// largest exponent is subtracted first, so the largest term is exactly 1 and the
    /// denominator is in [1, N]: no underflow to 0/0, no NaN for any finite x.
    /// Slots beyond [`len`](Self::len) are 0. A NaN input gives NaN (garbage in is not hidden).
    pub fn basis(&self, x: &SVector<f64, I>) -> SVector<f64, CAP> {
        let mut xi = SVector::<f64, CAP>::zeros();
        let mut max = f64::NEG_INFINITY;
        for l in 0..self.len {
            // Rule::log_firing_strength with the products by 1/σ.
            let mut e = 0.0;
            for i in 0..I {
                let d = (x[i] - self.rules[l].centre[i]) * self.inverse_width[l][i];
                e -= d * d;
            }
            xi[l] = e;
            if e > max {
                max = e;
            }
        }
        // Only when every exponent is −∞ (|x| beyond ~1e154·σ); fall back to the nearest rule.
        if max == f64::NEG_INFINITY {
            return self.nearest_rule_indicator(x);
        }
        let mut sum = 0.0;
        for l in 0..self.len {
            // The largest term is e⁰ = 1 exactly: no exp for it (the same bits, one exp less
            // per period for the paper's two rules). `libm::exp`, not the plant's
            // `fuzzyloop_math::exp`: here the table-driven one made the motor's controller
            // period 12 % slower in CPU time for the same instructions (issue 25 item 6,
            // docs/results/criterion-2026-12-18-issue25.md).
            let w = if xi[l] == max {
                1.0
            } else {
                libm::exp(xi[l] - max)
            };
            xi[l] = w;
            sum += w;
        }
        // One division, not one per rule (sum ∈ [1, N]: ≤ 1 ulp more per ξ_l).
        let inverse_sum = 1.0 / sum;
        for l in 0..self.len {
            xi[l] *= inverse_sum;
        }
        xi
    }

    /// W ξ, eq. (3.5), for ξ from [`basis`](Self::basis) (its slots beyond
    /// [`len`](Self::len) exactly 0): the same bits as the whole product `weights * xi`
    /// (nalgebra's, which adds column by column, W₀ξ₀ + W₁ξ₁ + …), from the rules in use
    /// only. The unused columns add products with ξ = 0, which change no non-zero sum; only
    /// an exactly zero row takes its sign from them, as it did.
    #[inline]
    pub fn weigh<const O: usize>(
        &self,
        weights: &SMatrix<f64, O, CAP>,
        xi: &SVector<f64, CAP>,
    ) -> SVector<f64, O> {
        let used = self.len.min(CAP);
        SVector::from_fn(|i, _| {
            let mut y = weights[(i, 0)] * xi[0];
            for l in 1..used {
                y += weights[(i, l)] * xi[l];
            }
            if y == 0.0 {
                for l in used..CAP {
                    y += weights[(i, l)] * xi[l];
                }
            }
            y
        })
    }

    /// ‖ξ‖ for ξ from [`basis`](Self::basis): the same bits as `xi.norm()` over the whole
    /// capacity, from the rules in use only ([`capacity_order_sum`]).
    #[inline]
    pub fn norm(&self, xi: &SVector<f64, CAP>) -> f64 {
        libm::sqrt(self.norm_squared(xi))
    }

    /// ‖ξ‖² for ξ from [`basis`](Self::basis), as [`norm`](Self::norm).
    #[inline]
    pub fn norm_squared(&self, xi: &SVector<f64, CAP>) -> f64 {
        capacity_order_sum::<CAP>(self.len, |l| xi[l] * xi[l])
    }

    fn nearest_rule_indicator(&self, x: &SVector<f64, I>) -> SVector<f64, CAP> {
        let mut xi = SVector::<f64, CAP>::zeros();
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for l in 0..self.len {
            let mut d = 0.0;
            for i in 0..I {
                // Scaled first so that the comparison itself does not overflow.
                let t = libm::fabs((x[i] - self.rules[l].centre[i]) / self.rules[l].width[i]);
                if t > d {
                    d = t;
                }
            }
            if d < best_d {
                best_d = d;
                best = l;
            }
        }
        if best_d.is_nan() {
            return xi.map(|_| f64::NAN);
        }
        xi[best] = 1.0;
        xi
    }
}

/// Σ_{i<len} term(i) for a vector of `CAP` entries whose entries from `len` on are products
/// with an unused slot of ξ (exactly 0), added in the order nalgebra's `dot` and `norm` add
/// the whole vector: for 8 or more entries eight interleaved partial sums over the full blocks
/// of eight, then (p₀ + p₄) + (p₁ + p₅) + (p₂ + p₆) + (p₃ + p₇), then the entries past the last
/// full block one by one, all from +0; for 2, 3 and 4 entries its closed forms. A sum that
/// starts at +0 never becomes −0, so a zero term never changes it: leaving out the unused
/// entries gives the same bits at a cost proportional to the rules in use, not to `CAP` (the
/// controller's capacity is 16 rules, the paper's rule base 2; issue 25 item 6). A test holds
/// it to nalgebra bit for bit.
#[inline]
fn capacity_order_sum<const CAP: usize>(len: usize, term: impl Fn(usize) -> f64) -> f64 {
    match CAP {
        // nalgebra's closed forms take every entry (they do not start from +0).
        2 => term(0) + term(1),
        3 => term(0) + term(1) + term(2),
        4 => (term(0) + term(2)) + (term(1) + term(3)),
        // At most four entries in use (the paper's two rules): the other partial sums stay
        // +0, and the pattern is the entries added one by one from +0.
        _ if len <= 4 => {
            let mut sum = 0.0;
            for i in 0..len {
                sum += term(i);
            }
            sum
        }
        _ => {
            let len = len.min(CAP);
            let blocks = CAP / 8 * 8;
            let mut partial = [0.0; 8];
            for i in 0..len.min(blocks) {
                partial[i % 8] += term(i);
            }
            let mut sum = 0.0;
            sum += partial[0] + partial[4];
            sum += partial[1] + partial[5];
            sum += partial[2] + partial[6];
            sum += partial[3] + partial[7];
            for i in blocks..len {
                sum += term(i);
            }
            sum
        }
    }
}

/// A fuzzy logic system y = W ξ(x) (3.5) with `O` outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzySystem<const I: usize, const O: usize, const CAP: usize> {
    basis: FuzzyBasis<I, CAP>,
    /// Consequent (weight) matrix W ∈ R^{O×CAP}; columns beyond the rule count are unused.
    pub weights: SMatrix<f64, O, CAP>,
}

impl<const I: usize, const O: usize, const CAP: usize> FuzzySystem<I, O, CAP> {
    /// An FLS from a basis and a weight matrix.
    pub fn new(basis: FuzzyBasis<I, CAP>, weights: SMatrix<f64, O, CAP>) -> Self {
        Self { basis, weights }
    }

    /// The rule base.
    pub fn basis(&self) -> &FuzzyBasis<I, CAP> {
        &self.basis
    }

    /// y = W ξ(x), eq. (3.5) ([`FuzzyBasis::weigh`]).
    pub fn output(&self, x: &SVector<f64, I>) -> SVector<f64, O> {
        self.basis.weigh(&self.weights, &self.basis.basis(x))
    }
}

/// One rule base per joint (the paper's (3.1)–(3.5) applied to each joint on its own inputs):
/// joint j's normalised basis ξʲ(xⱼ) ∈ R^R (3.4) from its own inputs xⱼ ∈ R^I only (for the
/// Sec. V rules, xⱼ = q̇ⱼ). In the paper's notation the fuzzy basis vector is the
/// concatenation ξ = (ξ¹; …; ξⁿ) ∈ R^{nR} and W is block diagonal, W = diag(w₁, …, wₙ) with
/// wⱼ ∈ R^R, so (Wᵀξ)ⱼ = wⱼᵀ ξʲ: joint j's fuzzy term sees only joint j's rules, and
/// ‖ξ‖² = Σⱼ ‖ξʲ‖² (docs/arm.md, "FLS structure").
///
/// Stored as an R × N matrix: column j is ξʲ (no `N·R` const expression is needed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJointBasis<const N: usize, const I: usize, const R: usize> {
    joints: [FuzzyBasis<I, R>; N],
}

impl<const N: usize, const I: usize, const R: usize> PerJointBasis<N, I, R> {
    /// One rule base per joint.
    pub fn new(joints: [FuzzyBasis<I, R>; N]) -> Self {
        Self { joints }
    }

    /// Joint j's rule base.
    pub fn joint(&self, j: usize) -> &FuzzyBasis<I, R> {
        &self.joints[j]
    }

    /// ξ as an R × N matrix: column j is ξʲ(xⱼ) of (3.4), xⱼ column j of `inputs`. Each
    /// column sums to 1 (log-sum-exp, as [`FuzzyBasis::basis`]); its Frobenius norm is ‖ξ‖ of
    /// the concatenated basis vector.
    pub fn basis(&self, inputs: &SMatrix<f64, I, N>) -> SMatrix<f64, R, N> {
        let mut xi = SMatrix::<f64, R, N>::zeros();
        for j in 0..N {
            let x: SVector<f64, I> = inputs.column(j).into_owned();
            xi.set_column(j, &self.joints[j].basis(&x));
        }
        xi
    }
}

/// Per-joint FLS outputs yⱼ = wⱼᵀ ξʲ(xⱼ): (3.5) with the block-diagonal W of
/// [`PerJointBasis`]; `weights` row j is wⱼᵀ (columns beyond joint j's rule count unused).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJointSystem<const N: usize, const I: usize, const R: usize> {
    basis: PerJointBasis<N, I, R>,
    /// Row j: joint j's consequents wⱼᵀ ∈ R^R.
    pub weights: SMatrix<f64, N, R>,
}

impl<const N: usize, const I: usize, const R: usize> PerJointSystem<N, I, R> {
    /// A per-joint FLS from its bases and weight rows.
    pub fn new(basis: PerJointBasis<N, I, R>, weights: SMatrix<f64, N, R>) -> Self {
        Self { basis, weights }
    }

    /// The rule bases.
    pub fn basis(&self) -> &PerJointBasis<N, I, R> {
        &self.basis
    }

    /// (y, ‖ξ‖): yⱼ = wⱼᵀ ξʲ(xⱼ) (3.5, block-diagonal W) and the norm of the concatenated
    /// basis vector, ‖ξ‖ = (Σⱼ ‖ξʲ‖²)^½, the ‖ξ‖ of the robust term (4.9). Joint by joint,
    /// over each joint's rules in use (no R × N matrix of ξ): the same bits as the dot
    /// products and the Frobenius norm of [`PerJointBasis::basis`] ([`capacity_order_sum`]).
    pub fn output_and_norm(&self, inputs: &SMatrix<f64, I, N>) -> (SVector<f64, N>, f64) {
        let mut y = SVector::<f64, N>::zeros();
        let mut norm_squared = 0.0;
        for j in 0..N {
            let basis = &self.basis.joints[j];
            let x: SVector<f64, I> = inputs.column(j).into_owned();
            let xi = basis.basis(&x);
            y[j] = capacity_order_sum::<R>(basis.len, |l| self.weights[(j, l)] * xi[l]);
            norm_squared += basis.norm_squared(&xi);
        }
        (y, libm::sqrt(norm_squared))
    }

    /// y of [`output_and_norm`](Self::output_and_norm).
    pub fn output(&self, inputs: &SMatrix<f64, I, N>) -> SVector<f64, N> {
        self.output_and_norm(inputs).0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn paper_basis() -> FuzzyBasis<1, 2> {
        FuzzyBasis::new(&[
            Rule::new([0.05], [0.05]).unwrap(),
            Rule::new([-0.05], [0.05]).unwrap(),
        ])
        .unwrap()
    }

    #[test]
    fn matches_naive_formula_where_naive_is_safe() {
        let b = paper_basis();
        for &v in &[-0.2, -0.05, 0.0, 0.01, 0.07, 0.15] {
            let mp = libm::exp(-((v - 0.05f64) / 0.05).powi(2));
            let mn = libm::exp(-((v + 0.05f64) / 0.05).powi(2));
            let xi = b.basis(&SVector::from([v]));
            assert!((xi[0] - mp / (mp + mn)).abs() < 1e-14, "v={v}");
            assert!((xi[1] - mn / (mp + mn)).abs() < 1e-14, "v={v}");
        }
    }

    #[test]
    fn products_by_reciprocals_match_the_quotients() {
        // ξ from (x − x̄)·(1/σ) and ξ_l·(1/Σ) against (3.2)–(3.4) with quotients, over the
        // paper run's range of q̇ and beyond. Bound: the exponents e_l − max carry a rounding
        // of ~|e_l|·ε, which e^x turns into a relative error of that size (the conditioning
        // of exp).
        let b = paper_basis();
        for k in 0..=40_000 {
            let v = -4.0 + k as f64 * 2e-4;
            let e = |c: f64| -((v - c) / 0.05).powi(2);
            let (ep, en) = (e(0.05), e(-0.05));
            let m = ep.max(en);
            let (wp, wn) = (libm::exp(ep - m), libm::exp(en - m));
            let xi = b.basis(&SVector::from([v]));
            let tol = 8.0 * f64::EPSILON * (1.0 + ep.abs() + en.abs());
            for (got, want) in [(xi[0], wp / (wp + wn)), (xi[1], wn / (wp + wn))] {
                assert!(
                    (got - want).abs() <= tol * want,
                    "v={v}: {got:e} vs {want:e}"
                );
            }
        }
    }

    #[test]
    fn a_subnormal_width_gives_no_nan() {
        // 1/σ = ∞ for σ below 1/f64::MAX; clamped, x = x̄ still has membership 1.
        let b = FuzzyBasis::<1, 2>::new(&[
            Rule::new([0.0], [1e-310]).unwrap(),
            Rule::new([1.0], [0.5]).unwrap(),
        ])
        .unwrap();
        let xi = b.basis(&SVector::from([0.0]));
        let want = 1.0 / (1.0 + libm::exp(-4.0));
        assert!((xi[0] - want).abs() < 1e-12 && xi[1].is_finite(), "{xi:?}");
        let xi = b.basis(&SVector::from([1e-300]));
        assert!(xi.iter().all(|v| v.is_finite()), "{xi:?}");
    }

    #[test]
    fn naive_product_would_be_nan_where_ours_is_not() {
        // q̇ = 3 rad/s, σ = 0.05: exp(−3600) underflows, 0/0 = NaN in the naive form.
        let mp = libm::exp(-((3.0f64 - 0.05) / 0.05).powi(2));
        let mn = libm::exp(-((3.0f64 + 0.05) / 0.05).powi(2));
        assert!((mp / (mp + mn)).is_nan());
        let xi = paper_basis().basis(&SVector::from([3.0]));
        assert!(xi[0] == 1.0 && xi[1] < 1e-100, "{xi:?}");
    }

    #[test]
    fn extreme_inputs_fall_back_to_nearest_rule() {
        // Both exponents overflow to −∞: one rule gets weight 1, no NaN.
        let xi = paper_basis().basis(&SVector::from([-1e300]));
        assert_eq!(xi.sum(), 1.0);
        assert!(xi.iter().all(|v| *v == 0.0 || *v == 1.0));
        let wide = FuzzyBasis::<1, 2>::new(&[
            Rule::new([1e299], [1.0]).unwrap(),
            Rule::new([-1e299], [1.0]).unwrap(),
        ])
        .unwrap();
        let xi = wide.basis(&SVector::from([-1e300]));
        assert_eq!((xi[0], xi[1]), (0.0, 1.0));
    }

    #[test]
    fn unused_capacity_is_zero() {
        let b = FuzzyBasis::<1, 8>::new(&[
            Rule::new([1.0], [1.0]).unwrap(),
            Rule::new([-1.0], [1.0]).unwrap(),
            Rule::new([0.0], [1.0]).unwrap(),
        ])
        .unwrap();
        let xi = b.basis(&SVector::from([0.3]));
        assert!((xi.sum() - 1.0).abs() < 1e-12);
        assert!(xi.iter().skip(3).all(|&v| v == 0.0));
    }

    #[test]
    fn bad_rules_are_rejected() {
        assert_eq!(
            Rule::new([0.0], [0.0]),
            Err(FlsError::NonPositiveWidth {
                input: 0,
                value: 0.0
            })
        );
        assert!(matches!(
            Rule::new([f64::NAN], [1.0]),
            Err(FlsError::NonFiniteCentre { .. })
        ));
        assert_eq!(FuzzyBasis::<1, 2>::new(&[]), Err(FlsError::NoRules));
        assert_eq!(FuzzyBasis::<1, 2>::check_rule_count(2), Ok(()));
        assert_eq!(
            FuzzyBasis::<1, 2>::check_rule_count(0),
            Err(FlsError::NoRules)
        );
        let r = Rule::new([0.0], [1.0]).unwrap();
        assert_eq!(
            FuzzyBasis::<1, 2>::new(&[r, r, r]),
            Err(FlsError::TooManyRules {
                given: 3,
                capacity: 2
            })
        );
    }

    #[test]
    fn per_joint_basis_is_the_product_grid_factorised() {
        // Two joints with P/N each: the 4-rule product grid on (x1, x2) factorises,
        // ξ_(a,b) = ξ¹_a ξ²_b, so the grid with W0 rows [w, w, −w, −w] / [w, −w, w, −w] gives
        // the per-joint outputs w(ξʲ_P − ξʲ_N), and ‖ξ_grid‖ = ‖ξ¹‖‖ξ²‖.
        let pn = paper_basis();
        let pj = PerJointSystem::<2, 1, 2>::new(
            PerJointBasis::new([pn, pn]),
            SMatrix::from_row_slice(&[0.1, -0.1, 0.1, -0.1]),
        );
        let grid = FuzzyBasis::<2, 4>::new(&[
            Rule::new([0.05, 0.05], [0.05, 0.05]).unwrap(),
            Rule::new([0.05, -0.05], [0.05, 0.05]).unwrap(),
            Rule::new([-0.05, 0.05], [0.05, 0.05]).unwrap(),
            Rule::new([-0.05, -0.05], [0.05, 0.05]).unwrap(),
        ])
        .unwrap();
        let wg =
            SMatrix::<f64, 2, 4>::from_row_slice(&[0.1, 0.1, -0.1, -0.1, 0.1, -0.1, 0.1, -0.1]);
        for &(a, b) in &[(0.0, 0.0), (0.03, -0.2), (-0.07, 0.01), (1.0, -1.0)] {
            let x = SMatrix::<f64, 1, 2>::from_row_slice(&[a, b]);
            let (y, norm) = pj.output_and_norm(&x);
            let xg = grid.basis(&SVector::from([a, b]));
            let yg = wg * xg;
            assert!((y - yg).norm() < 1e-15, "{y} vs {yg}");
            let b1 = pn.basis(&SVector::from([a]));
            let b2 = pn.basis(&SVector::from([b]));
            assert!((xg.norm() - b1.norm() * b2.norm()).abs() < 1e-15);
            // The per-joint ‖ξ‖ is that of the concatenation (ξ¹; ξ²).
            let concat = libm::sqrt(b1.norm_squared() + b2.norm_squared());
            assert!((norm - concat).abs() < 1e-15);
            let cols = pj.basis().basis(&x);
            assert!((cols.column(0).sum() - 1.0).abs() < 1e-15);
            assert!((cols.column(1).sum() - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn per_joint_rules_see_only_their_joint() {
        // Joint 1's output does not move when joint 0's input does.
        let pn = paper_basis();
        let pj = PerJointSystem::<2, 1, 2>::new(
            PerJointBasis::new([pn, pn]),
            SMatrix::from_row_slice(&[0.1, -0.1, 0.3, -0.3]),
        );
        let y0 = pj.output(&SMatrix::from_row_slice(&[-1.0, 0.02]));
        let y1 = pj.output(&SMatrix::from_row_slice(&[1.0, 0.02]));
        assert_eq!(y0[1], y1[1]);
        assert!((y0[0] + 0.1).abs() < 1e-9 && (y1[0] - 0.1).abs() < 1e-9);
    }

    /// ξ-like vectors of capacity CAP (entries from `len` on exactly 0) and weights of any
    /// sign (some exactly ±0): [`FuzzyBasis::weigh`], [`FuzzyBasis::norm`] and the per-joint
    /// dot products give nalgebra's bits over the whole capacity.
    fn same_bits_as_nalgebra<const CAP: usize>(seed: u64) {
        let mut state = seed;
        let mut next = move || {
            // xorshift64*: reproducible, no dependency.
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        };
        let r = Rule::new([0.0], [1.0]).unwrap();
        for len in 1..=CAP {
            let basis = FuzzyBasis::<1, CAP>::new(&[r; CAP][..len]).unwrap();
            for _ in 0..200 {
                let mut xi = SVector::<f64, CAP>::zeros();
                for l in 0..len {
                    // Spread over many binades, some exactly 0 (an underflowed rule).
                    xi[l] = if next() < 0.1 {
                        0.0
                    } else {
                        libm::exp(-40.0 * next())
                    };
                }
                let w = SMatrix::<f64, 3, CAP>::from_fn(|_, _| match next() {
                    u if u < 0.1 => 0.0,
                    u if u < 0.2 => -0.0,
                    u => (u - 0.6) * 10.0,
                });
                let full = w * xi;
                let ours = basis.weigh(&w, &xi);
                for i in 0..3 {
                    assert_eq!(ours[i].to_bits(), full[i].to_bits(), "CAP {CAP} len {len}");
                    let row = capacity_order_sum::<CAP>(len, |l| w[(i, l)] * xi[l]);
                    let dot = w.row(i).transpose().dot(&xi);
                    assert_eq!(row.to_bits(), dot.to_bits(), "CAP {CAP} len {len}");
                }
                assert_eq!(basis.norm(&xi).to_bits(), xi.norm().to_bits());
            }
        }
    }

    #[test]
    fn products_over_the_rules_in_use_are_the_capacity_products_bit_for_bit() {
        same_bits_as_nalgebra::<1>(1);
        same_bits_as_nalgebra::<2>(2);
        same_bits_as_nalgebra::<3>(3);
        same_bits_as_nalgebra::<4>(4);
        same_bits_as_nalgebra::<5>(5);
        same_bits_as_nalgebra::<8>(8);
        same_bits_as_nalgebra::<11>(11);
        same_bits_as_nalgebra::<16>(16);
        same_bits_as_nalgebra::<20>(20);
    }

    #[test]
    fn per_joint_output_and_norm_are_the_matrix_forms_bit_for_bit() {
        // Joints with 1, 2, 5 and 9 of 16 rules, inputs near and far from the centres.
        let rules = |n: usize| -> FuzzyBasis<1, 16> {
            let rs: [Rule<1>; 16] = core::array::from_fn(|l| {
                Rule::new([0.05 * l as f64 - 0.2], [0.03 + 0.01 * l as f64]).unwrap()
            });
            FuzzyBasis::new(&rs[..n]).unwrap()
        };
        let w = SMatrix::<f64, 4, 16>::from_fn(|j, l| {
            if l < [1, 2, 5, 9][j] {
                (l as f64 - 3.5) * 0.1 * (j as f64 + 1.0)
            } else {
                0.0
            }
        });
        let sys = PerJointSystem::<4, 1, 16>::new(
            PerJointBasis::new([rules(1), rules(2), rules(5), rules(9)]),
            w,
        );
        for k in 0..2000 {
            let v = (k as f64 - 1000.0) * 1e-3;
            let x = SMatrix::<f64, 1, 4>::from_row_slice(&[v, -0.5 * v, 3.0 * v, v * v]);
            let (y, norm) = sys.output_and_norm(&x);
            let xi = sys.basis().basis(&x);
            for j in 0..4 {
                let dot = w.row(j).transpose().dot(&xi.column(j));
                assert_eq!(y[j].to_bits(), dot.to_bits(), "k {k} joint {j}");
            }
            assert_eq!(norm.to_bits(), xi.norm().to_bits(), "k {k}");
        }
    }

    proptest! {
        /// ξ sums to 1, lies in [0, 1] and has no NaN for |x| up to 1e6 (tolerance 1e-12).
        #[test]
        fn basis_is_a_partition_of_unity(x0 in -1e6f64..1e6, x1 in -1e6f64..1e6,
                                         c in proptest::collection::vec((-10.0f64..10.0, 1e-3f64..10.0), 1..16)) {
            let rules: [Rule<2>; 16] = core::array::from_fn(|l| {
                let (cc, w) = c[l % c.len()];
                Rule::new([cc, -cc], [w, 2.0 * w]).unwrap()
            });
            let b = FuzzyBasis::<2, 16>::new(&rules[..c.len()]).unwrap();
            let xi = b.basis(&SVector::from([x0, x1]));
            prop_assert!(xi.iter().all(|v| v.is_finite() && *v >= 0.0 && *v <= 1.0));
            prop_assert!((xi.sum() - 1.0).abs() < 1e-12);
        }

        /// Per joint: every column of ξ is a partition of unity, the outputs and ‖ξ‖ are
        /// finite, and ‖ξ‖² ∈ [n/R, n] (each column's squared norm is in [1/R, 1]).
        #[test]
        fn per_joint_columns_are_partitions_of_unity(q in proptest::collection::vec(-1e6f64..1e6, 6),
                                                     v in proptest::collection::vec(-1e6f64..1e6, 6),
                                                     w in proptest::collection::vec(-10.0f64..10.0, 18)) {
            let r = |c: f64, s: f64| Rule::new([c, -c], [s, 0.05]).unwrap();
            let b = FuzzyBasis::<2, 3>::new(&[r(0.0, 1.0), r(0.05, 0.5), r(-0.05, 2.0)]).unwrap();
            let sys = PerJointSystem::<6, 2, 3>::new(
                PerJointBasis::new([b; 6]),
                SMatrix::from_row_slice(&w),
            );
            let x = SMatrix::<f64, 2, 6>::from_fn(|i, j| if i == 0 { q[j] } else { v[j] });
            let xi = sys.basis().basis(&x);
            for j in 0..6 {
                prop_assert!((xi.column(j).sum() - 1.0).abs() < 1e-12);
                prop_assert!(xi.column(j).iter().all(|e| e.is_finite() && *e >= 0.0));
            }
            let (y, norm) = sys.output_and_norm(&x);
            prop_assert!(y.iter().all(|e| e.is_finite()));
            prop_assert!(norm * norm >= 2.0 - 1e-12 && norm * norm <= 6.0 + 1e-12, "{}", norm);
        }
    }
}
