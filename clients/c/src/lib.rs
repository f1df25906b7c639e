//! The C peer helper (`clients/c/fuzzyloop_peer.h`): [`fuzzyloop_client`] behind a C ABI.
//!
//! A C program implements one callback — x_k in, u_k out — and calls
//! `fuzzyloop_peer_run_controller`; the waits, the header checks, the publisher binding, the
//! command's header, times and flags, the safe answer and the end of the run are done here,
//! by the same code as the Rust client's (docs/interop.md "Writing a controller").
//!
//! Why a Rust library and not a helper over iceoryx2's own C bindings: the loop's
//! shared-memory layout is that of iceoryx2 0.10.0, and iceoryx2's C bindings of that version
//! are not published as a package (crates.io has the Rust crates only). Linking the very
//! iceoryx2 crates the loop uses makes a layout mismatch impossible, and keeps one
//! implementation of the peer rules for Rust and C. The C program sees only this header.
//!
//! Every function catches panics (a panic must not unwind into C) and reports failures with
//! a return code and [`fuzzyloop_peer_last_error`].

use fuzzyloop_client::{
    apply_realtime, Client, ClientError, Command, Controller, Options, Reference, State, Stats,
    ValidConfig,
};
use std::cell::RefCell;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::time::Duration;

/// Largest n of a state or command here: the chain's 6 (fuzzyloop's plants have n = 1, 2, 6).
pub const FUZZYLOOP_PEER_MAX_DOF: usize = 6;

/// Success.
pub const FUZZYLOOP_PEER_OK: c_int = 0;
/// A bad argument: a null pointer, a string that is not UTF-8, an unsupported n, an unknown key.
pub const FUZZYLOOP_PEER_ERR_ARGUMENT: c_int = 1;
/// The config file could not be loaded or is invalid.
pub const FUZZYLOOP_PEER_ERR_CONFIG: c_int = 2;
/// Joining the instance or a publish failed (another controller runs, another n or version).
pub const FUZZYLOOP_PEER_ERR_IPC: c_int = 3;
/// No plant published within the timeout.
pub const FUZZYLOOP_PEER_ERR_NO_PLANT: c_int = 4;
/// The bound plant went silent without its end-of-run state.
pub const FUZZYLOOP_PEER_ERR_PLANT_LOST: c_int = 5;
/// A bug in this library (a panic, caught): the message says where.
pub const FUZZYLOOP_PEER_ERR_INTERNAL: c_int = 6;

/// x_k as the plant measured it (`fuzzyloop_peer_state_t`); entries past `n` are 0.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct FuzzyloopPeerState {
    /// Period index k (t_k = t_0 + k·Ts on the plant's clock).
    pub k: u64,
    /// Scheduled tick t_k, CLOCK_MONOTONIC [ns].
    pub t_tick_ns: u64,
    /// `FUZZYLOOP_STATE_FLAG_*` (fuzzyloop.h).
    pub flags: u32,
    /// Degrees of freedom.
    pub n: u32,
    /// q_k [rad].
    pub position: [f64; FUZZYLOOP_PEER_MAX_DOF],
    /// q̇_k [rad/s].
    pub velocity: [f64; FUZZYLOOP_PEER_MAX_DOF],
}

/// u_k and the reference it tracked (`fuzzyloop_peer_command_t`), zeroed before each call.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct FuzzyloopPeerCommand {
    /// u_k [N·m].
    pub u: [f64; FUZZYLOOP_PEER_MAX_DOF],
    /// q_d(t_k) [rad] (the run's tracking error is q − this; 0: none).
    pub desired_position: [f64; FUZZYLOOP_PEER_MAX_DOF],
    /// q̇_d(t_k) [rad/s].
    pub desired_velocity: [f64; FUZZYLOOP_PEER_MAX_DOF],
}

/// q_d, q̇_d, q̈_d at t_k (`fuzzyloop_peer_desired_t`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct FuzzyloopPeerDesired {
    /// q_d [rad].
    pub position: [f64; FUZZYLOOP_PEER_MAX_DOF],
    /// q̇_d [rad/s].
    pub velocity: [f64; FUZZYLOOP_PEER_MAX_DOF],
    /// q̈_d [rad/s²].
    pub acceleration: [f64; FUZZYLOOP_PEER_MAX_DOF],
}

/// Where and how (`fuzzyloop_peer_options_t`).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct FuzzyloopPeerOptions {
    /// Instance name; NULL: "fuzzyloop".
    pub instance: *const c_char,
    /// The run's config file; NULL: the paper defaults.
    pub config_path: *const c_char,
    /// Degrees of freedom; 0: the config's.
    pub n: u32,
    /// Seconds to wait for the plant's first state; ≤ 0: 30.
    pub plant_timeout_s: f64,
    /// Nonzero: apply the config's controller real-time settings first (best effort, as
    /// fuzzyloop's own controller; what was not applied is written to stderr).
    pub apply_realtime: c_int,
}

/// Counters of a run (`fuzzyloop_peer_stats_t`), as the Rust client's `Stats`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct FuzzyloopPeerStats {
    /// Commands published.
    pub commands: u64,
    /// States answered with u = 0 (not finite, or the callback returned nonzero / a NaN).
    pub safe_answers: u64,
    /// States refused for their header (another version or n).
    pub refused_header: u64,
    /// States refused for their publisher (not the bound plant).
    pub refused_foreign: u64,
    /// States refused as older than one already answered.
    pub refused_stale: u64,
    /// States dropped because a newer one was queued.
    pub skipped: u64,
}

impl From<Stats> for FuzzyloopPeerStats {
    fn from(s: Stats) -> Self {
        Self {
            commands: s.commands,
            safe_answers: s.safe_answers,
            refused_header: s.refused_header,
            refused_foreign: s.refused_foreign,
            refused_stale: s.refused_stale,
            skipped: s.skipped,
        }
    }
}

/// The law: fills `*cmd` for `*x` and returns 0; a nonzero return sends the safe answer u = 0.
pub type FuzzyloopPeerOnState = extern "C" fn(
    user: *mut c_void,
    x: *const FuzzyloopPeerState,
    cmd: *mut FuzzyloopPeerCommand,
) -> c_int;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

struct Failure(c_int, String);

fn set_error(msg: &str) {
    // An interior NUL cannot come from our messages; replaced rather than lost if it does.
    let c = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// Runs `f` with panics caught; its failure becomes the return code and the last error.
fn guarded(f: impl FnOnce() -> Result<(), Failure>) -> c_int {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => {
            set_error("");
            FUZZYLOOP_PEER_OK
        }
        Ok(Err(Failure(code, msg))) => {
            set_error(&msg);
            code
        }
        Err(p) => {
            let what = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_error(&format!(
                "internal error in fuzzyloop_peer (please report): {what}"
            ));
            FUZZYLOOP_PEER_ERR_INTERNAL
        }
    }
}

/// A C string argument; NULL gives `None`.
///
/// # Safety
/// `p` is NULL or a NUL-terminated string valid for the call.
unsafe fn opt_str<'a>(p: *const c_char, what: &str) -> Result<Option<&'a str>, Failure> {
    if p.is_null() {
        return Ok(None);
    }
    // SAFETY: the caller's contract (documented in fuzzyloop_peer.h).
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str()
        .map(Some)
        .map_err(|_| Failure(FUZZYLOOP_PEER_ERR_ARGUMENT, format!("{what} is not UTF-8")))
}

fn load_config(path: Option<&str>) -> Result<ValidConfig, Failure> {
    match path {
        None => Ok(ValidConfig::default()),
        Some(p) => ValidConfig::load(Path::new(p))
            .map(|(c, _warnings)| c)
            .map_err(|e| Failure(FUZZYLOOP_PEER_ERR_CONFIG, format!("{p}: {e}"))),
    }
}

fn dof(requested: u32, cfg: &ValidConfig) -> Result<usize, Failure> {
    match if requested == 0 {
        cfg.dof()
    } else {
        requested as usize
    } {
        n @ (1 | 2 | 6) => Ok(n),
        n => Err(Failure(
            FUZZYLOOP_PEER_ERR_ARGUMENT,
            format!("n = {n}: fuzzyloop's plants have n = 1, 2 or 6"),
        )),
    }
}

struct Callback {
    f: FuzzyloopPeerOnState,
    user: *mut c_void,
}

impl<const N: usize> Controller<N> for Callback {
    fn on_state(&mut self, x: &State<N>) -> Command<N> {
        let mut s = FuzzyloopPeerState {
            k: x.k,
            t_tick_ns: x.t_tick_ns,
            flags: x.flags,
            n: N as u32,
            position: [0.0; FUZZYLOOP_PEER_MAX_DOF],
            velocity: [0.0; FUZZYLOOP_PEER_MAX_DOF],
        };
        s.position[..N].copy_from_slice(&x.position);
        s.velocity[..N].copy_from_slice(&x.velocity);
        let mut c = FuzzyloopPeerCommand::default();
        if (self.f)(self.user, &s, &mut c) != 0 {
            // The client answers a non-finite command with the safe answer (and counts it).
            return Command::torque([f64::NAN; N]);
        }
        let take = |v: &[f64; FUZZYLOOP_PEER_MAX_DOF]| core::array::from_fn(|j| v[j]);
        Command {
            u: take(&c.u),
            desired_position: take(&c.desired_position),
            desired_velocity: take(&c.desired_velocity),
        }
    }
}

fn serve<const N: usize>(opts: &Options, cb: &mut Callback) -> Result<Stats, Failure> {
    let code = |e: &ClientError| match e {
        ClientError::Instance(_)
        | ClientError::Node(_)
        | ClientError::Ports(_)
        | ClientError::Send(_)
        | ClientError::Receive(_) => FUZZYLOOP_PEER_ERR_IPC,
        ClientError::NoPlant { .. } => FUZZYLOOP_PEER_ERR_NO_PLANT,
        ClientError::PlantLost { .. } => FUZZYLOOP_PEER_ERR_PLANT_LOST,
    };
    let mut client = Client::<N>::connect(opts).map_err(|e| Failure(code(&e), e.to_string()))?;
    client.run(cb).map_err(|e| Failure(code(&e), e.to_string()))
}

/// Runs `on_state` as the controller of the instance until the plant's end-of-run state
/// (then 0). See fuzzyloop_peer.h.
///
/// # Safety
/// `opts` points to valid options whose strings are NULL or NUL-terminated; `stats` is NULL
/// or writable; `on_state` is safe to call with `user` from this thread.
#[no_mangle]
pub unsafe extern "C" fn fuzzyloop_peer_run_controller(
    opts: *const FuzzyloopPeerOptions,
    on_state: Option<FuzzyloopPeerOnState>,
    user: *mut c_void,
    stats: *mut FuzzyloopPeerStats,
) -> c_int {
    guarded(|| {
        // SAFETY: the caller's contract.
        let o = unsafe { opts.as_ref() }
            .ok_or_else(|| Failure(FUZZYLOOP_PEER_ERR_ARGUMENT, "options are NULL".to_string()))?;
        let f = on_state
            .ok_or_else(|| Failure(FUZZYLOOP_PEER_ERR_ARGUMENT, "on_state is NULL".to_string()))?;
        // SAFETY: the caller's contract.
        let instance = unsafe { opt_str(o.instance, "instance")? }.unwrap_or("fuzzyloop");
        // SAFETY: the caller's contract.
        let cfg = load_config(unsafe { opt_str(o.config_path, "config_path")? })?;
        let n = dof(o.n, &cfg)?;
        let mut options = Options::new(instance).with_config(&cfg);
        if o.plant_timeout_s > 0.0 && o.plant_timeout_s.is_finite() {
            options.plant_timeout = Duration::from_secs_f64(o.plant_timeout_s);
        }
        if o.apply_realtime != 0 {
            // Before joining: the plant's clock starts when our command publisher appears.
            let rt = apply_realtime(&cfg).map_err(|e| {
                Failure(
                    FUZZYLOOP_PEER_ERR_CONFIG,
                    format!("real-time settings: {e}"),
                )
            })?;
            for w in &rt.warnings {
                eprintln!("fuzzyloop_peer: real-time setting not applied: {w}");
            }
        }
        let mut cb = Callback { f, user };
        let s = match n {
            1 => serve::<1>(&options, &mut cb),
            2 => serve::<2>(&options, &mut cb),
            _ => serve::<6>(&options, &mut cb),
        }?;
        // SAFETY: the caller's contract.
        if let Some(out) = unsafe { stats.as_mut() } {
            *out = s.into();
        }
        Ok(())
    })
}

// One per reference, in the Box of `FuzzyloopPeerReference`: the variants' size difference
// costs nothing, and boxing each would add an indirection to every call of the callback.
#[allow(clippy::large_enum_variant)]
enum AnyReference {
    N1(Reference<1>),
    N2(Reference<2>),
    N6(Reference<6>),
}

/// The run's desired trajectory, as fuzzyloop's own controller computes it
/// (`fuzzyloop_peer_reference_t`, opaque to C).
pub struct FuzzyloopPeerReference(AnyReference);

/// The reference of the config at `config_path` (NULL: paper defaults) for n (0: the
/// config's); NULL on failure (see `fuzzyloop_peer_last_error`).
///
/// # Safety
/// `config_path` is NULL or a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn fuzzyloop_peer_reference_new(
    config_path: *const c_char,
    n: u32,
) -> *mut FuzzyloopPeerReference {
    let mut out = std::ptr::null_mut();
    guarded(|| {
        // SAFETY: the caller's contract.
        let cfg = load_config(unsafe { opt_str(config_path, "config_path")? })?;
        let e =
            |e: fuzzyloop_client::ReferenceError| Failure(FUZZYLOOP_PEER_ERR_CONFIG, e.to_string());
        let r = match dof(n, &cfg)? {
            1 => AnyReference::N1(Reference::from_config(&cfg).map_err(e)?),
            2 => AnyReference::N2(Reference::from_config(&cfg).map_err(e)?),
            _ => AnyReference::N6(Reference::from_config(&cfg).map_err(e)?),
        };
        out = Box::into_raw(Box::new(FuzzyloopPeerReference(r)));
        Ok(())
    });
    out
}

fn fill<const N: usize>(r: &mut Reference<N>, k: u64, out: &mut FuzzyloopPeerDesired) {
    let d = r.at(k);
    out.position[..N].copy_from_slice(&d.position);
    out.velocity[..N].copy_from_slice(&d.velocity);
    out.acceleration[..N].copy_from_slice(&d.acceleration);
}

/// q_d, q̇_d, q̈_d at period k into `*out` (entries past n are 0). Allocation-free: safe to
/// call from the callback.
///
/// # Safety
/// `r` comes from `fuzzyloop_peer_reference_new` and is not freed; `out` is writable.
#[no_mangle]
pub unsafe extern "C" fn fuzzyloop_peer_reference_at(
    r: *mut FuzzyloopPeerReference,
    k: u64,
    out: *mut FuzzyloopPeerDesired,
) -> c_int {
    // SAFETY: the caller's contract.
    let (Some(r), Some(out)) = (unsafe { r.as_mut() }, unsafe { out.as_mut() }) else {
        return FUZZYLOOP_PEER_ERR_ARGUMENT;
    };
    *out = FuzzyloopPeerDesired::default();
    match &mut r.0 {
        AnyReference::N1(r) => fill(r, k, out),
        AnyReference::N2(r) => fill(r, k, out),
        AnyReference::N6(r) => fill(r, k, out),
    }
    FUZZYLOOP_PEER_OK
}

/// Frees a reference (NULL is ignored).
///
/// # Safety
/// `r` is NULL or from `fuzzyloop_peer_reference_new`, freed once.
#[no_mangle]
pub unsafe extern "C" fn fuzzyloop_peer_reference_free(r: *mut FuzzyloopPeerReference) {
    if !r.is_null() {
        // SAFETY: the caller's contract: r came from Box::into_raw above.
        drop(unsafe { Box::from_raw(r) });
    }
}

/// The number at the dotted `key` (e.g. "timing.period") of the config at `config_path`
/// (NULL: paper defaults), after validation and defaults, into `*out`.
///
/// # Safety
/// `config_path` is NULL or a NUL-terminated string; `key` is NUL-terminated; `out` writable.
#[no_mangle]
pub unsafe extern "C" fn fuzzyloop_peer_config_number(
    config_path: *const c_char,
    key: *const c_char,
    out: *mut f64,
) -> c_int {
    guarded(|| {
        // SAFETY: the caller's contract.
        let cfg = load_config(unsafe { opt_str(config_path, "config_path")? })?;
        // SAFETY: the caller's contract.
        let key = unsafe { opt_str(key, "key")? }
            .ok_or_else(|| Failure(FUZZYLOOP_PEER_ERR_ARGUMENT, "key is NULL".to_string()))?;
        // SAFETY: the caller's contract.
        let out = unsafe { out.as_mut() }
            .ok_or_else(|| Failure(FUZZYLOOP_PEER_ERR_ARGUMENT, "out is NULL".to_string()))?;
        let table: toml::Table = cfg.to_toml_string().parse().map_err(|e| {
            Failure(
                FUZZYLOOP_PEER_ERR_INTERNAL,
                format!("the config as TOML: {e}"),
            )
        })?;
        let mut v: Option<&toml::Value> = None;
        for (i, part) in key.split('.').enumerate() {
            v = if i == 0 {
                table.get(part)
            } else {
                v.and_then(|t| t.get(part))
            };
        }
        *out = match v {
            Some(toml::Value::Float(x)) => *x,
            Some(toml::Value::Integer(i)) => *i as f64,
            Some(_) => {
                return Err(Failure(
                    FUZZYLOOP_PEER_ERR_ARGUMENT,
                    format!("{key} is not a number (`fuzzyloop config print` shows the keys)"),
                ))
            }
            None => {
                return Err(Failure(
                    FUZZYLOOP_PEER_ERR_ARGUMENT,
                    format!("no key {key} (`fuzzyloop config print` shows the keys)"),
                ))
            }
        };
        Ok(())
    })
}

/// The message of this thread's last failure ("" after a success); valid until the next call.
#[no_mangle]
pub extern "C" fn fuzzyloop_peer_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}
