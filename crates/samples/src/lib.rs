//! The samples that cross process boundaries: `#[repr(C)]`, `Copy`, fixed size, no pointers,
//! [`ZeroCopySend`] so iceoryx2 can place them in shared memory, const-generic in the number
//! of degrees of freedom `N`. Every sample carries a sequence number and CLOCK_MONOTONIC
//! timestamps (ns), so latencies and losses are computed from the data.
//!
//! ```
//! use fuzzyloop_samples::{StateSample, SampleHeader, SAMPLE_VERSION};
//! let s = StateSample::<1>::zeroed(7);
//! assert_eq!(s.header.seq, 7);
//! assert!(s.header.check::<1>().is_ok());
//! assert!(s.header.check::<2>().is_err());
//! ```

use iceoryx2::prelude::ZeroCopySend;

/// Bumped whenever a sample's layout or meaning changes; checked on connect (the
/// `fuzzyloop.version` attribute) and part of every iceoryx2 type name ([`TYPE_NAME_PREFIX`]).
pub const SAMPLE_VERSION: u32 = 2;

/// Every iceoryx2 type name of the wire contract starts with it (docs/interop.md): the names
/// are `fuzzyloop/<Type>/v<SAMPLE_VERSION>[/n<N>]`, independent of Rust paths, so that a
/// rename inside this crate cannot break a client, and a layout change (a new version) is
/// refused by iceoryx2 itself (incompatible types) instead of being misread.
pub const TYPE_NAME_PREFIX: &str = "fuzzyloop/";

/// Longest type name [`wire_name`] builds (iceoryx2 allows 256 bytes).
const TYPE_NAME_CAP: usize = 64;

/// A type name `fuzzyloop/<ty>/v<SAMPLE_VERSION>` (and `/n<dof>` when `dof` is `Some`), built
/// at compile time: the derive's `#[type_name("…")]` takes only a literal, which cannot
/// carry the const generic N, so the generic samples name themselves through this (the one
/// home of the naming scheme).
const fn wire_name(ty: &str, dof: Option<usize>) -> ([u8; TYPE_NAME_CAP], usize) {
    let mut out = [0u8; TYPE_NAME_CAP];
    let mut len = 0;
    let parts: [&[u8]; 3] = [TYPE_NAME_PREFIX.as_bytes(), ty.as_bytes(), b"/v"];
    let mut p = 0;
    while p < parts.len() {
        let mut i = 0;
        while i < parts[p].len() {
            out[len] = parts[p][i];
            len += 1;
            i += 1;
        }
        p += 1;
    }
    len = push_decimal(&mut out, len, SAMPLE_VERSION as usize);
    if let Some(n) = dof {
        out[len] = b'/';
        out[len + 1] = b'n';
        len = push_decimal(&mut out, len + 2, n);
    }
    (out, len)
}

const fn push_decimal(out: &mut [u8; TYPE_NAME_CAP], mut len: usize, mut v: usize) -> usize {
    let mut digits = [0u8; 20];
    let mut d = 0;
    loop {
        digits[d] = b'0' + (v % 10) as u8;
        d += 1;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    while d > 0 {
        d -= 1;
        out[len] = digits[d];
        len += 1;
    }
    len
}

const fn wire_str(name: &'static ([u8; TYPE_NAME_CAP], usize)) -> &'static str {
    match core::str::from_utf8(name.0.split_at(name.1).0) {
        Ok(s) => s,
        Err(_) => panic!("type names are ASCII"),
    }
}

const fn str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// The iceoryx2 type name `T` registers its services with (what a client must declare to open
/// them; docs/interop.md). A safe wrapper: the names of this crate are plain `&'static str`.
pub fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` is unsafe only because an implementor promises layout equality
    // across languages; reading the name has no precondition.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// Flag in [`StateSample::flags`]: the command for the previous period did not arrive in
/// time and the last valid command was held (a deadline miss).
pub const STATE_FLAG_COMMAND_MISSED: u32 = 1;
/// Flag in [`StateSample::flags`]: the watchdog tripped, u = 0 was applied (safe state).
pub const STATE_FLAG_SAFE_STATE: u32 = 2;
/// Flag in [`StateSample::flags`]: the drive clamped the applied command to its own torque
/// limit (`plant.drive_limit`), whatever the controller asked for.
pub const STATE_FLAG_DRIVE_LIMITED: u32 = 4;
/// Flag in [`StateSample::flags`]: the plant refused at least one command sample offered for
/// the previous period (wrong header, wrong period, not finite); see the plant summary.
pub const STATE_FLAG_COMMAND_REFUSED: u32 = 8;
/// Flag in [`StateSample::flags`]: the integrator needed more substeps than
/// `timing.max_substeps` allowed this period (bounded, counted).
pub const STATE_FLAG_SUBSTEP_BUDGET: u32 = 16;
/// Flag in [`StateSample::flags`]: the plant model could not advance (a non-finite result was
/// refused; the state was kept). The emulator never publishes a non-finite state.
pub const STATE_FLAG_PLANT_FAULT: u32 = 32;
/// Flag in [`StateSample::flags`]: the plant has no velocity sensor (`plant.sensor.velocity =
/// "none"`): [`StateSample::velocity`] is 0 and means nothing; the controller estimates q̇.
pub const STATE_FLAG_VELOCITY_NOT_SENT: u32 = 64;
/// Flag in [`StateSample::flags`]: the sensor model is on (`[plant.sensor]`): position and
/// velocity are measurements (quantised, noisy) that may differ from the emulator's truth.
pub const STATE_FLAG_SENSOR_MODEL: u32 = 128;
/// Flag in [`StateSample::flags`]: at least one command sample offered for the previous period
/// came from another publisher than the controller the plant is bound to; refused (also
/// counted as refused, [`STATE_FLAG_COMMAND_REFUSED`]).
pub const STATE_FLAG_FOREIGN_COMMAND: u32 = 256;
/// Flag in [`StateSample::flags`]: the plant's last period — it stops after this state
/// (its planned end, or a SIGTERM/SIGINT). A plant whose stream ends without it died.
pub const STATE_FLAG_END_OF_RUN: u32 = 512;
/// Flag in [`StateSample::flags`]: t_k had passed while the plant still ran (a stall): it ran
/// period k at once, without sleeping for t_k, so `t_wake_ns − t_tick_ns` is how far behind
/// it was, not a wake-up latency (wake-up histograms leave such ticks out and count them).
pub const STATE_FLAG_TICK_OVERDUE: u32 = 1024;
/// Flag in [`CommandSample::flags`]: the output limit was hit.
pub const COMMAND_FLAG_SATURATED: u32 = 1;
/// Flag in [`CommandSample::flags`]: loop gain near s = 0 above 2·m1/Ts (paper.md §4).
pub const COMMAND_FLAG_OVER_GAIN_LIMIT: u32 = 2;
/// Flag in [`CommandSample::flags`]: the state was not finite; the controller answered with
/// u = 0 without running the law.
pub const COMMAND_FLAG_SAFE_ANSWER: u32 = 4;
/// Flag in [`CommandSample::flags`]: adaptation (4.21)–(4.22) was frozen for this state (it
/// was produced without the previous command: anti-windup).
pub const COMMAND_FLAG_ADAPTATION_FROZEN: u32 = 8;
/// Flag in [`CommandSample::flags`]: the command comes from a law outside fuzzyloop (an
/// external controller, docs/interop.md "Writing a controller"). Such a law fills the header,
/// the timestamps, `publish_index`, `command`, `desired_position` and `desired_velocity`; the
/// robust law's diagnostics (`filtered_error`, `compensation`, `robust_*`, ρ̂, ε̂,
/// `effective_gain`, `gain_limit`) mean nothing and are logged as 0 whatever they hold
/// ([`CommandSample::for_log`]).
pub const COMMAND_FLAG_EXTERNAL_LAW: u32 = 16;

/// Who published a sample: iceoryx2's unique publisher id (`Sample::origin()`), carried beside
/// the payload, never in it, so a peer cannot forge it. The engine binds each stream to one
/// sender and refuses the others (the trust boundary, docs/architecture.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SenderId(pub u128);

/// Common head of every sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct SampleHeader {
    /// [`SAMPLE_VERSION`] of the sender.
    pub version: u32,
    /// N of the sender.
    pub dof: u32,
    /// Period index k.
    pub seq: u64,
    /// When the sender published it (CLOCK_MONOTONIC, ns).
    pub t_publish_ns: u64,
}

/// A sample whose header does not match this build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeaderMismatch {
    /// Sender's version.
    pub version: u32,
    /// Sender's N.
    pub dof: u32,
}

impl core::fmt::Display for HeaderMismatch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "peer sends samples of version {} for n = {} degrees of freedom; this build expects version {SAMPLE_VERSION}",
            self.version, self.dof
        )
    }
}

impl SampleHeader {
    /// A header for period `seq` from this build.
    pub const fn new<const N: usize>(seq: u64) -> Self {
        Self {
            version: SAMPLE_VERSION,
            dof: N as u32,
            seq,
            t_publish_ns: 0,
        }
    }

    /// Ok when the sender was built with the same version and N.
    pub fn check<const N: usize>(&self) -> Result<(), HeaderMismatch> {
        if self.version == SAMPLE_VERSION && self.dof == N as u32 {
            Ok(())
        } else {
            Err(HeaderMismatch {
                version: self.version,
                dof: self.dof,
            })
        }
    }
}

/// Plant → controller (and logger): the measured state x_k at tick t_k. iceoryx2 type name
/// [`StateSample::TYPE_NAME`], `fuzzyloop/StateSample/v2/n<N>`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample<const N: usize> {
    /// seq = k, t_publish_ns = when the plant published it.
    pub header: SampleHeader,
    /// Scheduled tick t_k (ns).
    pub t_tick_ns: u64,
    /// When the plant actually woke for t_k (ns).
    pub t_wake_ns: u64,
    /// q_k as the sensor measured it [rad] (the exact q_k with the sensor model off).
    pub position: [f64; N],
    /// q̇_k as the sensor measured it [rad/s]; 0 with [`STATE_FLAG_VELOCITY_NOT_SENT`].
    pub velocity: [f64; N],
    /// F(x_k), eq. (5.4) [Nm] — for the log; the controller does not use it.
    pub friction: [f64; N],
    /// The u the drive applied over [t_{k−1}, t_k) [Nm] (its mean over the period with a
    /// current lag).
    pub applied_command: [f64; N],
    /// Emulator only, for the log and the RMS error: the true q_k of the model [rad]. A real
    /// drive does not report it and the controller never reads it.
    pub true_position: [f64; N],
    /// Emulator only: the true q̇_k [rad/s] (see [`true_position`](Self::true_position)).
    pub true_velocity: [f64; N],
    /// STATE_FLAG_* bits for the period that ended at t_k.
    pub flags: u32,
    /// Padding, always 0.
    pub reserved: u32,
    /// Deadline misses so far.
    pub misses_total: u64,
    /// Plant compute time for this period (integration + publish prep) (ns).
    pub compute_ns: u64,
}

impl<const N: usize> StateSample<N> {
    /// All-zero sample of period `seq`.
    pub const fn zeroed(seq: u64) -> Self {
        Self {
            header: SampleHeader::new::<N>(seq),
            t_tick_ns: 0,
            t_wake_ns: 0,
            position: [0.0; N],
            velocity: [0.0; N],
            friction: [0.0; N],
            applied_command: [0.0; N],
            true_position: [0.0; N],
            true_velocity: [0.0; N],
            flags: 0,
            reserved: 0,
            misses_total: 0,
            compute_ns: 0,
        }
    }
}

/// Controller → plant (and logger): u_k for state k, with the law's diagnostics. iceoryx2 type
/// name [`CommandSample::TYPE_NAME`], `fuzzyloop/CommandSample/v2/n<N>`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandSample<const N: usize> {
    /// seq = k of the state it answers, t_publish_ns = when the controller published it.
    pub header: SampleHeader,
    /// t_publish_ns of the state it answers (ns).
    pub t_state_publish_ns: u64,
    /// When the controller had the state in hand (ns).
    pub t_receive_ns: u64,
    /// Law compute time (ns).
    pub compute_ns: u64,
    /// 0, 1, 2, … per command this controller published: gaps are losses on the way.
    pub publish_index: u64,
    /// u_k after the output limit [Nm].
    pub command: [f64; N],
    /// q_d(t_k).
    pub desired_position: [f64; N],
    /// q̇_d(t_k).
    pub desired_velocity: [f64; N],
    /// s (4.1).
    pub filtered_error: [f64; N],
    /// W0 ξ + u_W + u_ε.
    pub compensation: [f64; N],
    /// u_W (4.23).
    pub robust_weight_term: [f64; N],
    /// u_ε (4.24).
    pub robust_approximation_term: [f64; N],
    /// ρ̂_k.
    pub weight_bound_estimate: f64,
    /// ε̂_k.
    pub approximation_bound_estimate: f64,
    /// Loop gain near s = 0.
    pub effective_gain: f64,
    /// 2·m1/Ts.
    pub gain_limit: f64,
    /// COMMAND_FLAG_* bits.
    pub flags: u32,
    /// States the controller skipped before this one (it was behind).
    pub skipped_states: u32,
}

impl<const N: usize> CommandSample<N> {
    /// All-zero command for period `seq`.
    pub const fn zeroed(seq: u64) -> Self {
        Self {
            header: SampleHeader::new::<N>(seq),
            t_state_publish_ns: 0,
            t_receive_ns: 0,
            compute_ns: 0,
            publish_index: 0,
            command: [0.0; N],
            desired_position: [0.0; N],
            desired_velocity: [0.0; N],
            filtered_error: [0.0; N],
            compensation: [0.0; N],
            robust_weight_term: [0.0; N],
            robust_approximation_term: [0.0; N],
            weight_bound_estimate: 0.0,
            approximation_bound_estimate: 0.0,
            effective_gain: 0.0,
            gain_limit: 0.0,
            flags: 0,
            skipped_states: 0,
        }
    }
}

/// Why a command is not logged ([`CommandSample::for_log`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnloggableCommand {
    /// `command`, `desired_position` or `desired_velocity` holds a NaN or an infinity.
    NotFinite,
}

impl<const N: usize> CommandSample<N> {
    /// The command as the log records it: refused when u, q_d or q̇_d is not finite (the plant
    /// refuses a non-finite u too); with [`COMMAND_FLAG_EXTERNAL_LAW`] the law's diagnostics are
    /// set to 0 (a foreign law cannot fill them), otherwise any non-finite diagnostic refuses
    /// the command. So no NaN reaches the log, the report or the plots from a peer.
    pub fn for_log(&self) -> Result<Self, UnloggableCommand> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(&self.command)
            && finite(&self.desired_position)
            && finite(&self.desired_velocity))
        {
            return Err(UnloggableCommand::NotFinite);
        }
        let mut c = *self;
        if c.flags & COMMAND_FLAG_EXTERNAL_LAW != 0 {
            c.filtered_error = [0.0; N];
            c.compensation = [0.0; N];
            c.robust_weight_term = [0.0; N];
            c.robust_approximation_term = [0.0; N];
            c.weight_bound_estimate = 0.0;
            c.approximation_bound_estimate = 0.0;
            c.effective_gain = 0.0;
            c.gain_limit = 0.0;
        } else if !(finite(&c.filtered_error)
            && finite(&c.compensation)
            && finite(&c.robust_weight_term)
            && finite(&c.robust_approximation_term)
            && finite(&[
                c.weight_bound_estimate,
                c.approximation_bound_estimate,
                c.effective_gain,
                c.gain_limit,
            ]))
        {
            return Err(UnloggableCommand::NotFinite);
        }
        Ok(c)
    }
}

impl<const N: usize> StateSample<N> {
    const NAME: ([u8; TYPE_NAME_CAP], usize) = wire_name("StateSample", Some(N));
    /// Its iceoryx2 type name, `fuzzyloop/StateSample/v<SAMPLE_VERSION>/n<N>`.
    pub const TYPE_NAME: &'static str = wire_str(&Self::NAME);
}

impl<const N: usize> CommandSample<N> {
    const NAME: ([u8; TYPE_NAME_CAP], usize) = wire_name("CommandSample", Some(N));
    /// Its iceoryx2 type name, `fuzzyloop/CommandSample/v<SAMPLE_VERSION>/n<N>`.
    pub const TYPE_NAME: &'static str = wire_str(&Self::NAME);
}

impl LoopStatus {
    const NAME: ([u8; TYPE_NAME_CAP], usize) = wire_name("LoopStatus", None);
    /// Its iceoryx2 type name, `fuzzyloop/LoopStatus/v<SAMPLE_VERSION>` (the derive's
    /// `#[type_name]` literal, checked equal to the scheme at compile time).
    pub const TYPE_NAME: &'static str = wire_str(&Self::NAME);
}

// The literal in LoopStatus's `#[type_name]` follows SAMPLE_VERSION: bumping one without the
// other does not compile.
const _: () = assert!(str_eq(LoopStatus::TYPE_NAME, "fuzzyloop/LoopStatus/v2"));

// Unsafe by iceoryx2's design (issue 26: it stays): `ZeroCopySend` is the promise that a type
// may live in shared memory. By hand rather than derived: the derive names a generic type by a literal or by its Rust
// path (`fuzzyloop_samples::StateSample<1>`), and the wire name must carry N (see
// `wire_name`).
// SAFETY: #[repr(C)], only u32/u64/f64 fields and arrays of them (no pointers, no handles);
// the field calls below check at compile time that every field is ZeroCopySend, as the derive
// does.
unsafe impl<const N: usize> ZeroCopySend for StateSample<N> {
    unsafe fn type_name() -> &'static str {
        Self::TYPE_NAME
    }
    fn __is_zero_copy_send(&self) {
        let Self {
            header,
            t_tick_ns,
            t_wake_ns,
            position,
            velocity,
            friction,
            applied_command,
            true_position,
            true_velocity,
            flags,
            reserved,
            misses_total,
            compute_ns,
        } = self;
        header.__is_zero_copy_send();
        t_tick_ns.__is_zero_copy_send();
        t_wake_ns.__is_zero_copy_send();
        position.__is_zero_copy_send();
        velocity.__is_zero_copy_send();
        friction.__is_zero_copy_send();
        applied_command.__is_zero_copy_send();
        true_position.__is_zero_copy_send();
        true_velocity.__is_zero_copy_send();
        flags.__is_zero_copy_send();
        reserved.__is_zero_copy_send();
        misses_total.__is_zero_copy_send();
        compute_ns.__is_zero_copy_send();
    }
}

// SAFETY: as for StateSample.
unsafe impl<const N: usize> ZeroCopySend for CommandSample<N> {
    unsafe fn type_name() -> &'static str {
        Self::TYPE_NAME
    }
    fn __is_zero_copy_send(&self) {
        let Self {
            header,
            t_state_publish_ns,
            t_receive_ns,
            compute_ns,
            publish_index,
            command,
            desired_position,
            desired_velocity,
            filtered_error,
            compensation,
            robust_weight_term,
            robust_approximation_term,
            weight_bound_estimate,
            approximation_bound_estimate,
            effective_gain,
            gain_limit,
            flags,
            skipped_states,
        } = self;
        header.__is_zero_copy_send();
        t_state_publish_ns.__is_zero_copy_send();
        t_receive_ns.__is_zero_copy_send();
        compute_ns.__is_zero_copy_send();
        publish_index.__is_zero_copy_send();
        command.__is_zero_copy_send();
        desired_position.__is_zero_copy_send();
        desired_velocity.__is_zero_copy_send();
        filtered_error.__is_zero_copy_send();
        compensation.__is_zero_copy_send();
        robust_weight_term.__is_zero_copy_send();
        robust_approximation_term.__is_zero_copy_send();
        weight_bound_estimate.__is_zero_copy_send();
        approximation_bound_estimate.__is_zero_copy_send();
        effective_gain.__is_zero_copy_send();
        gain_limit.__is_zero_copy_send();
        flags.__is_zero_copy_send();
        skipped_states.__is_zero_copy_send();
    }
}

// Layout is part of the protocol: pin it at compile time (N = 1, the motor; N = 2, the arm).
const _: () = {
    assert!(core::mem::size_of::<SampleHeader>() == 24);
    assert!(core::mem::size_of::<StateSample<1>>() == 24 + 16 + 48 + 8 + 16);
    assert!(core::mem::size_of::<StateSample<2>>() == 24 + 16 + 96 + 8 + 16);
    assert!(core::mem::size_of::<CommandSample<1>>() == 24 + 32 + 56 + 32 + 8);
    assert!(core::mem::size_of::<CommandSample<2>>() == 24 + 32 + 112 + 32 + 8);
    assert!(core::mem::align_of::<StateSample<1>>() == 8);
    assert!(core::mem::align_of::<CommandSample<1>>() == 8);
};

/// A latency histogram cheap enough for the real-time thread: 8 buckets per octave from
/// 1 µs to ~1 s (one `leading_zeros`, a shift and an increment per value, no allocation),
/// published in [`LoopStatus`] so that monitors compute quantiles outside the loop.
/// Resolution: a quantile is reported as its bucket's upper edge (at most 12.5 % high, and
/// never above the maximum).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct CoarseHistogram {
    /// Values below 1 µs.
    pub below: u64,
    /// `buckets[8·o + s]`: values in [2^o µs · (1 + s/8), 2^o µs · (1 + (s+1)/8)).
    pub buckets: [u64; COARSE_BUCKETS],
    /// Values at or above 2^20 µs (~1.05 s).
    pub above: u64,
    /// Largest value recorded [ns].
    pub max_ns: u64,
}

/// Octaves × sub-buckets of a [`CoarseHistogram`].
pub const COARSE_BUCKETS: usize = 20 * 8;

impl Default for CoarseHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl CoarseHistogram {
    /// An empty histogram.
    pub const fn new() -> Self {
        Self {
            below: 0,
            buckets: [0; COARSE_BUCKETS],
            above: 0,
            max_ns: 0,
        }
    }

    /// Record a value in ns.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        if ns > self.max_ns {
            self.max_ns = ns;
        }
        // In units of 1/8 µs the leading one gives the octave, the next three bits the
        // sub-bucket; values below 1 µs (< 8 units) go to `below`.
        let v = ns / 125;
        if v < 8 {
            self.below += 1;
            return;
        }
        let top = 63 - v.leading_zeros() as usize;
        let octave = top - 3;
        if octave >= 20 {
            self.above += 1;
            return;
        }
        let sub = ((v >> octave) & 7) as usize;
        self.buckets[octave * 8 + sub] += 1;
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.below + self.above + self.buckets.iter().sum::<u64>()
    }

    /// Upper edge [ns] of the bucket holding quantile `q` ∈ [0, 1] (0 when empty); the
    /// maximum when it falls in the overflow bucket.
    pub fn quantile(&self, q: f64) -> u64 {
        let n = self.count();
        if n == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as u64).max(1);
        let mut seen = self.below;
        if seen >= rank {
            return self.max_ns.min(1000);
        }
        for (i, c) in self.buckets.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let (octave, sub) = ((i / 8) as u32, (i % 8) as u64);
                let upper_ns = ((9 + sub) << octave) * 125;
                return upper_ns.min(self.max_ns);
            }
        }
        self.max_ns
    }
}

/// Live counters of a running loop, published by the plant a few times a second. Everything
/// here is a counter or a [`CoarseHistogram`]: nothing is computed in the real-time thread.
/// The same for every n, so its type name has no `/n` part (checked against
/// [`SAMPLE_VERSION`] at compile time, below).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fuzzyloop/LoopStatus/v2")]
pub struct LoopStatus {
    /// Header (seq = status counter).
    pub header: SampleHeader,
    /// Ticks so far.
    pub ticks: u64,
    /// Deadline misses so far.
    pub misses: u64,
    /// 1 while in the safe state.
    pub safe_state: u64,
    /// Times the safe state was entered.
    pub safe_state_entries: u64,
    /// Command samples the plant refused (header, period, not finite).
    pub refused_commands: u64,
    /// Periods the drive clamped the command at its limit.
    pub drive_limited_periods: u64,
    /// Periods that hit the integrator's substep budget.
    pub substep_budget_periods: u64,
    /// Periods of the run (0 = until stopped).
    pub planned_ticks: u64,
    /// Response latency (state published → command at the plant).
    pub response: CoarseHistogram,
    /// Tick wake-up latency.
    pub wakeup: CoarseHistogram,
}

impl LoopStatus {
    /// An empty status of a run of `planned_ticks` periods (0 = until stopped).
    pub const fn new<const N: usize>(planned_ticks: u64) -> Self {
        Self {
            header: SampleHeader::new::<N>(0),
            ticks: 0,
            misses: 0,
            safe_state: 0,
            safe_state_entries: 0,
            refused_commands: 0,
            drive_limited_periods: 0,
            substep_budget_periods: 0,
            planned_ticks,
            response: CoarseHistogram::new(),
            wakeup: CoarseHistogram::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_carry_version_and_n() {
        assert_eq!(type_name::<StateSample<1>>(), "fuzzyloop/StateSample/v2/n1");
        assert_eq!(type_name::<StateSample<6>>(), "fuzzyloop/StateSample/v2/n6");
        assert_eq!(
            type_name::<CommandSample<2>>(),
            "fuzzyloop/CommandSample/v2/n2"
        );
        assert_eq!(
            type_name::<CommandSample<123>>(),
            "fuzzyloop/CommandSample/v2/n123"
        );
        assert_eq!(type_name::<LoopStatus>(), "fuzzyloop/LoopStatus/v2");
        assert_eq!(type_name::<LoopStatus>(), LoopStatus::TYPE_NAME);
    }

    #[test]
    fn external_law_diagnostics_are_logged_as_zero() {
        let mut c = CommandSample::<1>::zeroed(3);
        c.command = [0.2];
        c.weight_bound_estimate = f64::NAN;
        c.filtered_error = [f64::INFINITY];
        assert_eq!(c.for_log(), Err(UnloggableCommand::NotFinite));
        c.flags = COMMAND_FLAG_EXTERNAL_LAW;
        let logged = c.for_log().expect("external law: diagnostics zeroed");
        assert_eq!(logged.weight_bound_estimate, 0.0);
        assert_eq!(logged.filtered_error, [0.0]);
        assert_eq!(logged.command, [0.2]);
        c.desired_position = [f64::NAN];
        assert_eq!(c.for_log(), Err(UnloggableCommand::NotFinite));
    }

    #[test]
    fn coarse_quantiles_are_within_one_bucket() {
        let mut h = CoarseHistogram::new();
        for us in 1..=1000u64 {
            h.record(us * 1000);
        }
        for (q, exact) in [(0.5, 500_000u64), (0.99, 990_000), (1.0, 1_000_000)] {
            let got = h.quantile(q);
            assert!(
                got >= exact && (got as f64) <= exact as f64 * 1.125,
                "q {q}: {got} vs {exact}"
            );
        }
        // Small values keep their resolution: 1.999 µs is reported within 12.5 %, not as 1 µs.
        let mut small = CoarseHistogram::new();
        small.record(1999);
        small.record(5000);
        assert!(
            (1999..=2250).contains(&small.quantile(0.5)),
            "{}",
            small.quantile(0.5)
        );
        assert_eq!(small.quantile(1.0), 5000);
        assert_eq!(h.count(), 1000);
        assert_eq!(h.max_ns, 1_000_000);
        h.record(5_000_000_000);
        assert_eq!(h.above, 1);
        assert_eq!(h.quantile(1.0), 5_000_000_000);
        h.record(10);
        assert_eq!(h.below, 1);
    }
}
