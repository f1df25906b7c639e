/// One classical Runge–Kutta step of ẋ = f(x) over `h` (4th order). `f` must be pure.
#[inline]
pub fn rk4_step<const S: usize>(
    x: &[f64; S],
    h: f64,
    f: impl Fn(&[f64; S]) -> [f64; S],
) -> [f64; S] {
    let add = |x: &[f64; S], k: &[f64; S], c: f64| -> [f64; S] {
        core::array::from_fn(|i| x[i] + c * k[i])
    };
    let k1 = f(x);
    let k2 = f(&add(x, &k1, 0.5 * h));
    let k3 = f(&add(x, &k2, 0.5 * h));
    let k4 = f(&add(x, &k3, h));
    core::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// NaN-propagating maximum (f64::max drops a NaN): the substep-rate estimates of the arm and
/// the chain must see a NaN to refuse the step.
#[inline]
pub(crate) fn max_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || a > b {
        a
    } else {
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn oscillator_error(steps: u32) -> f64 {
        // ẍ = −x from (1, 0) over t = 1: exact (cos 1, −sin 1).
        let h = 1.0 / steps as f64;
        let mut x = [1.0, 0.0];
        for _ in 0..steps {
            x = rk4_step(&x, h, |s| [s[1], -s[0]]);
        }
        libm::hypot(x[0] - libm::cos(1.0), x[1] + libm::sin(1.0))
    }

    #[test]
    fn fourth_order_convergence_on_smooth_case() {
        // Halving h must cut the error by 2^4 = 16; accept 14..18.
        for n in [10, 20, 40] {
            let ratio = oscillator_error(n) / oscillator_error(2 * n);
            assert!((14.0..18.0).contains(&ratio), "n={n}: ratio {ratio}");
        }
    }
}
