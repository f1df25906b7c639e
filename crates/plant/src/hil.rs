//! What stands between the emulated plant and a controller on real hardware (not in the
//! paper; docs/architecture.md "HIL realism"): the **sensor** — encoder quantisation, additive
//! position noise, a noisy tachometer or no velocity at all — and the **drive** — transport
//! delay, torque limit, slew-rate limit, first-order current loop. Pure, allocation-free and
//! seeded: the same parameters and seed give the same measurement and torque sequences, so
//! the offline loop and the three processes stay bit-identical.
//!
//! Every effect is off by default, and an effect that is off does no arithmetic at all (it
//! is bypassed, not run with a neutral parameter), so the paper run is unchanged bit for bit.
//!
//! ```
//! use fuzzyloop_plant::hil::{Drive, DriveParams};
//! // A 2-period transport delay: the command of period k is applied in period k + 2.
//! let mut d = Drive::<1>::new(DriveParams { delay_periods: 2, ..DriveParams::default() }, [5.0], 1e-3).unwrap();
//! let applied: Vec<f64> = [1.0, 2.0, 3.0, 4.0].iter().map(|&u| d.step([u]).u[0]).collect();
//! assert_eq!(applied, [0.0, 0.0, 1.0, 2.0]);
//! ```

use core::f64::consts::TAU;

/// Longest transport delay the drive can emulate [periods]: the delay line is a fixed array
/// of this many commands, so its memory is fixed and no period allocates.
pub const MAX_DELAY_PERIODS: usize = 64;

/// Why sensor or drive parameters were rejected. Each variant names the field of
/// [`SensorParams`] / [`DriveParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HilError {
    /// A parameter that must be finite and ≥ 0 was not.
    Negative {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The delay is longer than [`MAX_DELAY_PERIODS`].
    DelayTooLong {
        /// The periods asked for.
        periods: u32,
    },
    /// The period the drive is discretised for is not finite and > 0.
    Period {
        /// Its value [s].
        value: f64,
    },
}

impl HilError {
    /// The field it concerns (`period` for [`Period`](Self::Period)).
    pub fn parameter(&self) -> &'static str {
        match *self {
            Self::Negative { name, .. } => name,
            Self::DelayTooLong { .. } => "delay_periods",
            Self::Period { .. } => "period",
        }
    }
}

impl core::fmt::Display for HilError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::Negative { name, value } => write!(f, "{name} = {value} must be finite and >= 0"),
            Self::DelayTooLong { periods } => write!(
                f,
                "delay_periods = {periods} must be at most {MAX_DELAY_PERIODS} (the delay line's capacity)"
            ),
            Self::Period { value } => write!(f, "period = {value} must be finite and > 0"),
        }
    }
}

impl core::error::Error for HilError {}

fn non_negative(name: &'static str, value: f64) -> Result<(), HilError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(HilError::Negative { name, value })
    }
}

/// SplitMix64 (Steele, Lea & Flood, OOPSLA 2014; the seeding generator of the xoshiro
/// family): a 64-bit counter through a bijective mixer. Written here instead of taken from a
/// crate because the exact sequence is part of a contract — seeded runs are compared bit for
/// bit between sim and HIL and the docs quote their numbers — and `rand`'s small generator is
/// documented as free to change between releases, while no pinned xoshiro/PCG or
/// `rand_distr` crate is available to this workspace. It passes BigCrush; for measurement
/// noise of a test bench that is more than enough (not for cryptography).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// The generator seeded with `seed` (every seed, 0 included, gives a full-period stream).
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1]: the top 53 bits, shifted by one ulp so that ln() below is finite.
    fn open_unit(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Standard normal variates by Box–Muller on [`SplitMix64`] (both variates of a pair are
/// used). |z| ≤ √(−2 ln 2⁻⁵³) ≈ 8.6, so a draw is always finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian {
    rng: SplitMix64,
    spare: Option<f64>,
}

impl Gaussian {
    /// A stream seeded with `seed`.
    pub const fn new(seed: u64) -> Self {
        Self {
            rng: SplitMix64::new(seed),
            spare: None,
        }
    }

    /// The next N(0, 1) variate.
    pub fn sample(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let r = libm::sqrt(-2.0 * libm::log(self.rng.open_unit()));
        let phi = TAU * self.rng.open_unit();
        self.spare = Some(r * libm::sin(phi));
        r * libm::cos(phi)
    }
}

/// The encoder: q rounded to the nearest of the 2π/counts steps (a mid-tread quantiser: an
/// encoder whose count is read at the centre of its interval, error within ±step/2).
pub fn quantise(q: f64, step: f64) -> f64 {
    libm::round(q / step) * step
}

/// What the sensor sends as q̇.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VelocitySensor {
    /// A tachometer: q̇ plus noise of σ = `velocity_noise` (0: the exact q̇).
    #[default]
    Tachometer,
    /// No velocity sensor: the state sample says so and the controller must estimate q̇.
    None,
}

/// The sensor model (all off by default: the exact q and q̇).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorParams {
    /// Encoder counts per revolution; 0 = no quantisation. Step 2π/counts [rad].
    pub counts_per_rev: u32,
    /// σ of additive Gaussian noise on q, before quantisation [rad]; 0 = none.
    pub position_noise: f64,
    /// Tachometer or no velocity.
    pub velocity: VelocitySensor,
    /// σ of additive Gaussian noise on the tachometer's q̇ [rad/s]; 0 = none.
    pub velocity_noise: f64,
    /// Seed of the noise stream (same seed, same run).
    pub seed: u64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            counts_per_rev: 0,
            position_noise: 0.0,
            velocity: VelocitySensor::Tachometer,
            velocity_noise: 0.0,
            seed: 1,
        }
    }
}

impl SensorParams {
    /// Noise σ finite and ≥ 0.
    pub fn validate(&self) -> Result<(), HilError> {
        non_negative("position_noise", self.position_noise)?;
        non_negative("velocity_noise", self.velocity_noise)
    }

    /// True when a measurement can differ from the truth (some effect is on).
    pub fn is_active(&self) -> bool {
        self.counts_per_rev > 0
            || self.position_noise > 0.0
            || self.velocity == VelocitySensor::None
            || self.velocity_noise > 0.0
    }

    /// The encoder step 2π/counts [rad], if quantising.
    pub fn step(&self) -> Option<f64> {
        (self.counts_per_rev > 0).then(|| TAU / self.counts_per_rev as f64)
    }
}

/// One measurement of x_k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured<const N: usize> {
    /// Measured q [rad].
    pub position: [f64; N],
    /// Measured q̇ [rad/s]; `None` when there is no velocity sensor.
    pub velocity: Option<[f64; N]>,
}

/// The sensor: measures the true q, q̇ once per period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensor {
    params: SensorParams,
    step: Option<f64>,
    noise: Gaussian,
}

impl Sensor {
    /// A sensor with checked parameters.
    pub fn new(params: SensorParams) -> Result<Self, HilError> {
        params.validate()?;
        Ok(Self {
            params,
            step: params.step(),
            noise: Gaussian::new(params.seed),
        })
    }

    /// Its parameters.
    pub fn params(&self) -> &SensorParams {
        &self.params
    }

    /// Measure (q, q̇). Noise is drawn per joint in order (position, then velocity), only
    /// for an effect that is on, so a run's stream depends only on the parameters and seed.
    pub fn measure<const N: usize>(&mut self, q: &[f64; N], qdot: &[f64; N]) -> Measured<N> {
        let p = self.params;
        let mut position = *q;
        let mut velocity = *qdot;
        for j in 0..N {
            if p.position_noise > 0.0 {
                position[j] += p.position_noise * self.noise.sample();
            }
            if let Some(step) = self.step {
                position[j] = quantise(position[j], step);
            }
            if p.velocity == VelocitySensor::Tachometer && p.velocity_noise > 0.0 {
                velocity[j] += p.velocity_noise * self.noise.sample();
            }
        }
        Measured {
            position,
            velocity: (p.velocity == VelocitySensor::Tachometer).then_some(velocity),
        }
    }
}

/// The drive model beyond its torque limit (all off by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveParams {
    /// Slew-rate limit of the torque setpoint [Nm/s]; 0 = none. The setpoint moves by at most
    /// `slew_rate`·Ts per period.
    pub slew_rate: f64,
    /// Time constant τ of the first-order current (torque) loop [s]; 0 = none.
    pub current_lag: f64,
    /// Transport delay of the command [periods], 0 ..= [`MAX_DELAY_PERIODS`].
    pub delay_periods: u32,
}

impl DriveParams {
    /// Rates finite and ≥ 0, delay within the line's capacity.
    pub fn validate(&self) -> Result<(), HilError> {
        non_negative("slew_rate", self.slew_rate)?;
        non_negative("current_lag", self.current_lag)?;
        if self.delay_periods as usize > MAX_DELAY_PERIODS {
            return Err(HilError::DelayTooLong {
                periods: self.delay_periods,
            });
        }
        Ok(())
    }
}

/// What the drive applied over one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput<const N: usize> {
    /// The torque over the period [Nm] (with a current lag: its exact mean over the period).
    pub u: [f64; N],
    /// The torque limit clamped the (delayed) command on some joint.
    pub limited: bool,
}

/// The drive: delay line → torque limit → slew-rate limit → first-order current loop.
///
/// The limit comes before the slew and the lag, so the torque never exceeds it (the lag's
/// output is a convex combination of limited values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive<const N: usize> {
    limit: [f64; N],
    delay: usize,
    line: [[f64; N]; MAX_DELAY_PERIODS],
    head: usize,
    max_change: Option<f64>,
    setpoint: [f64; N],
    /// (a, m): i_k = s + (i_{k−1} − s)·a and the period's mean torque is s + (i_{k−1} − s)·m,
    /// with a = e^{−Ts/τ}, m = (τ/Ts)(1 − a).
    lag: Option<(f64, f64)>,
    current: [f64; N],
}

impl<const N: usize> Drive<N> {
    /// A drive with torque limit `limit` [Nm] per joint, discretised for period `ts` [s].
    /// Everything starts at rest (u = 0 in the line, the setpoint and the current).
    pub fn new(params: DriveParams, limit: [f64; N], ts: f64) -> Result<Self, HilError> {
        params.validate()?;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(HilError::Period { value: ts });
        }
        let lag = (params.current_lag > 0.0).then(|| {
            let a = libm::exp(-ts / params.current_lag);
            (a, params.current_lag / ts * (1.0 - a))
        });
        Ok(Self {
            limit,
            delay: params.delay_periods as usize,
            line: [[0.0; N]; MAX_DELAY_PERIODS],
            head: 0,
            max_change: (params.slew_rate > 0.0).then_some(params.slew_rate * ts),
            setpoint: [0.0; N],
            lag,
            current: [0.0; N],
        })
    }

    /// The drive with only its torque limit (every other effect off); cannot fail.
    pub const fn limit_only(limit: [f64; N]) -> Self {
        Self {
            limit,
            delay: 0,
            line: [[0.0; N]; MAX_DELAY_PERIODS],
            head: 0,
            max_change: None,
            setpoint: [0.0; N],
            lag: None,
            current: [0.0; N],
        }
    }

    /// One period: `command` (the arbiter's decision for it) goes in, the torque applied over
    /// the period comes out. Bounded work, no allocation; a finite command gives a finite
    /// torque (the arbiter refuses non-finite commands before they get here).
    pub fn step(&mut self, command: [f64; N]) -> DriveOutput<N> {
        // Transport delay: the line holds the last `delay` commands, oldest at `head`.
        let delayed = if self.delay == 0 {
            command
        } else {
            let out = self.line[self.head];
            self.line[self.head] = command;
            self.head = (self.head + 1) % self.delay;
            out
        };
        let mut u = delayed;
        let mut limited = false;
        for (v, lim) in u.iter_mut().zip(&self.limit) {
            let clamped = v.clamp(-lim, *lim);
            limited |= clamped != *v;
            *v = clamped;
        }
        if let Some(max) = self.max_change {
            for (s, target) in self.setpoint.iter_mut().zip(&u) {
                *s += (target - *s).clamp(-max, max);
            }
            u = self.setpoint;
        }
        if let Some((a, m)) = self.lag {
            for (i, s) in self.current.iter_mut().zip(u.iter_mut()) {
                let mean = *s + (*i - *s) * m;
                *i = *s + (*i - *s) * a;
                *s = mean;
            }
        }
        DriveOutput { u, limited }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    fn drive(p: DriveParams) -> Drive<1> {
        Drive::new(p, [5.0], 1e-3).unwrap()
    }

    #[test]
    fn quantisation_step_is_two_pi_over_counts() {
        let p = SensorParams {
            counts_per_rev: 4096,
            ..SensorParams::default()
        };
        let step = p.step().unwrap();
        assert_eq!(step, TAU / 4096.0);
        let mut s = Sensor::new(p).unwrap();
        // Every measurement is a whole number of steps, within half a step of the truth.
        for i in 0..2000 {
            let q = -1.3 + i as f64 * 1.37e-3;
            let m = s.measure(&[q], &[0.7]);
            let counts = m.position[0] / step;
            assert!((counts - libm::round(counts)).abs() < 1e-9, "q {q}");
            assert!((m.position[0] - q).abs() <= step / 2.0 + 1e-15);
            assert_eq!(m.velocity, Some([0.7]), "quantisation leaves q̇ alone");
        }
        // Consecutive distinct readings differ by exactly one step when q moves slowly.
        let a = s.measure(&[0.5 * step + 1e-9], &[0.0]).position[0];
        let b = s.measure(&[0.5 * step - 1e-9], &[0.0]).position[0];
        assert!(((a - b) - step).abs() < 1e-15);
    }

    #[test]
    fn off_sensor_is_the_identity_and_draws_nothing() {
        let mut s = Sensor::new(SensorParams::default()).unwrap();
        assert!(!s.params().is_active());
        let before = s;
        let m = s.measure(&[0.123456789, -2.0], &[1e-17, 3.0]);
        assert_eq!(m.position, [0.123456789, -2.0]);
        assert_eq!(m.velocity, Some([1e-17, 3.0]));
        assert_eq!(s, before, "no noise drawn");
    }

    #[test]
    fn noise_has_its_sigma_and_the_seed_fixes_the_stream() {
        let p = SensorParams {
            position_noise: 1e-3,
            velocity_noise: 2e-2,
            seed: 42,
            ..SensorParams::default()
        };
        let run = |p: SensorParams| {
            let mut s = Sensor::new(p).unwrap();
            (0..20_000)
                .map(|_| s.measure(&[0.0], &[0.0]))
                .collect::<std::vec::Vec<_>>()
        };
        let a = run(p);
        assert_eq!(a, run(p), "same seed, same measurements");
        assert_ne!(
            a,
            run(SensorParams { seed: 43, ..p }),
            "another seed differs"
        );
        let (mut sq, mut sv, mut mq) = (0.0, 0.0, 0.0);
        for m in &a {
            sq += m.position[0] * m.position[0];
            sv += m.velocity.unwrap()[0].powi(2);
            mq += m.position[0];
        }
        let n = a.len() as f64;
        let (sig_q, sig_v) = ((sq / n).sqrt(), (sv / n).sqrt());
        // 20 000 draws: the sample σ is within ~1 % (3 standard errors is 1.5 %).
        assert!((sig_q / 1e-3 - 1.0).abs() < 0.02, "σ_q {sig_q}");
        assert!((sig_v / 2e-2 - 1.0).abs() < 0.02, "σ_v {sig_v}");
        assert!(
            (mq / n).abs() < 3.0 * 1e-3 / n.sqrt() + 1e-6,
            "mean {}",
            mq / n
        );
    }

    #[test]
    fn no_velocity_sensor_sends_none_and_keeps_the_position() {
        let mut s = Sensor::new(SensorParams {
            velocity: VelocitySensor::None,
            velocity_noise: 1.0,
            ..SensorParams::default()
        })
        .unwrap();
        assert!(s.params().is_active());
        let m = s.measure(&[0.25], &[1.0]);
        assert_eq!(m.velocity, None);
        assert_eq!(m.position, [0.25]);
    }

    #[test]
    fn gaussian_is_finite_and_splitmix_matches_its_reference() {
        // First outputs of SplitMix64 seeded with 0 (the reference implementation's).
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        let mut g = Gaussian::new(7);
        assert!((0..100_000).all(|_| g.sample().is_finite()));
    }

    #[test]
    fn gaussian_stream_of_a_seed_is_pinned() {
        // The sensor noise's exact stream is part of the sim = HIL contract and of seeded
        // runs' documented numbers (docs/architecture.md "Reproducible noise"): these are the first
        // six N(0, 1) draws of seed 42, bit for bit. An independent Python version (math.log,
        // math.sqrt, math.cos, math.sin of glibc) gives the same bits. A change here changes
        // every seeded run: it needs a new seed scheme, not a new expected value.
        let mut g = Gaussian::new(42);
        let got: std::vec::Vec<u64> = (0..6).map(|_| g.sample().to_bits()).collect();
        let want: [u64; 6] = [
            0x3fda_8ac4_b546_f4ff, // 0.41471975043153003
            0x3fe4_e2c3_bafb_6395, // 0.652681222151943
            0xbfec_8a54_f4e9_1a85, // -0.8918862136277573
            0x3ff5_3ab5_d478_5911, // 1.3268335628141055
            0x3ffb_ac69_cd41_42c2, // 1.729593087937403
            0xbffe_2279_a491_32e3, // -1.8834167889028144
        ];
        assert_eq!(got, want, "{:?}", got.iter().map(|b| f64::from_bits(*b)));
    }

    #[test]
    fn delay_shifts_the_command_by_exactly_d_periods() {
        for d in [1u32, 2, 7, MAX_DELAY_PERIODS as u32] {
            let mut dr = drive(DriveParams {
                delay_periods: d,
                ..DriveParams::default()
            });
            let cmds: std::vec::Vec<f64> = (0..200).map(|k| 0.01 * k as f64 - 0.5).collect();
            let out: std::vec::Vec<f64> = cmds.iter().map(|&u| dr.step([u]).u[0]).collect();
            let d = d as usize;
            assert!(out[..d].iter().all(|&u| u == 0.0), "d = {d}: at rest first");
            assert_eq!(&out[d..], &cmds[..200 - d], "d = {d}");
        }
        assert_eq!(
            DriveParams {
                delay_periods: 65,
                ..DriveParams::default()
            }
            .validate(),
            Err(HilError::DelayTooLong { periods: 65 })
        );
    }

    #[test]
    fn limit_clamps_and_reports_it() {
        let mut dr = drive(DriveParams::default());
        assert_eq!(
            dr.step([7.0]),
            DriveOutput {
                u: [5.0],
                limited: true
            }
        );
        assert_eq!(
            dr.step([-9.0]),
            DriveOutput {
                u: [-5.0],
                limited: true
            }
        );
        assert_eq!(
            dr.step([4.5]),
            DriveOutput {
                u: [4.5],
                limited: false
            }
        );
        // Off effects are bypassed: the value passes unchanged, bit for bit.
        assert_eq!(dr.step([0.1 + 0.2]).u, [0.1 + 0.2]);
    }

    #[test]
    fn slew_rate_ramps_at_rate_times_period() {
        // 100 Nm/s at 1 ms: 0.1 Nm per period; a step to 1 Nm takes 10 periods.
        let mut dr = drive(DriveParams {
            slew_rate: 100.0,
            ..DriveParams::default()
        });
        for m in 1..=15 {
            let u = dr.step([1.0]).u[0];
            let expected = (0.1 * m as f64).min(1.0);
            assert!(
                (u - expected).abs() < 1e-12,
                "period {m}: {u} vs {expected}"
            );
        }
        // And down again, through zero, to the limit's other side.
        let mut last = 1.0;
        for _ in 0..200 {
            let u = dr.step([-8.0]).u[0];
            assert!(last - u <= 0.1 + 1e-12 && u >= -5.0);
            last = u;
        }
        assert_eq!(last, -5.0);
    }

    #[test]
    fn current_lag_is_the_exact_first_order_response() {
        // τ = 0.5 ms at Ts = 1 ms. Step to U: i(t) = U(1 − e^{−t/τ}); the torque applied over
        // period m (from t = (m−1)Ts to mTs) is the mean of i over it.
        let (tau, ts, big_u) = (0.5e-3, 1e-3, 0.8);
        let mut dr = drive(DriveParams {
            current_lag: tau,
            ..DriveParams::default()
        });
        for m in 1..=10 {
            let got = dr.step([big_u]).u[0];
            let (t0, t1) = ((m - 1) as f64 * ts, m as f64 * ts);
            // ∫ U(1 − e^{−t/τ}) dt / Ts over [t0, t1]
            let exact = big_u * (1.0 - tau / ts * (libm::exp(-t0 / tau) - libm::exp(-t1 / tau)));
            assert!((got - exact).abs() < 1e-14, "period {m}: {got} vs {exact}");
        }
        // First period: U(1 − (τ/Ts)(1 − e^{−2})) = 0.8·(1 − 0.5·0.8647) ≈ 0.4541.
        let mut fresh = drive(DriveParams {
            current_lag: tau,
            ..DriveParams::default()
        });
        assert!((fresh.step([big_u]).u[0] - 0.454_134_113_3).abs() < 1e-9);
    }

    #[test]
    fn effects_compose_in_order_delay_limit_slew_lag() {
        let mut dr = Drive::<2>::new(
            DriveParams {
                slew_rate: 1000.0,
                current_lag: 1e-3,
                delay_periods: 3,
            },
            [5.0, 1.0],
            1e-3,
        )
        .unwrap();
        let mut outs = std::vec::Vec::new();
        for _ in 0..40 {
            let o = dr.step([10.0, -10.0]);
            assert!(o.u[0].abs() <= 5.0 && o.u[1].abs() <= 1.0);
            outs.push(o);
        }
        assert!(outs[..3].iter().all(|o| o.u == [0.0, 0.0] && !o.limited));
        assert!(outs[3..].iter().all(|o| o.limited));
        assert!((outs[39].u[0] - 5.0).abs() < 1e-6 && (outs[39].u[1] + 1.0).abs() < 1e-6);
    }
}
