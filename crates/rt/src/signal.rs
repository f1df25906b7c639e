//! The one termination flag of every fuzzyloop process: SIGINT and SIGTERM set it, the loops
//! and supervisors poll it. Hand-written over `signal-hook-registry` rather than
//! `signal_hook::flag` because the run's report says which signal came and who sent it (the
//! pid and uid the kernel puts in siginfo), which a boolean flag loses. The handler only stores
//! to atomics (async-signal-safe); polling is one relaxed load, no system call, so the loop may
//! call [`Termination::requested`] every period.

use std::sync::atomic::{AtomicI32, AtomicU32, Ordering};
use std::sync::OnceLock;

static SIGNAL: AtomicI32 = AtomicI32::new(0);
static SENDER_PID: AtomicI32 = AtomicI32::new(0);
static SENDER_UID: AtomicU32 = AtomicU32::new(0);
static INSTALLED: OnceLock<Result<(), SignalError>> = OnceLock::new();

/// The handlers could not be installed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot install the SIGINT/SIGTERM handler: {0}")]
pub struct SignalError(String);

/// The process's termination request (a handle: every copy reads the same flag).
#[derive(Debug, Clone, Copy)]
pub struct Termination(());

/// The first termination signal and who sent it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SignalOrigin {
    /// Signal number (SIGINT or SIGTERM).
    pub signal: i32,
    /// The sender's pid; None when the kernel sent it (a terminal's Ctrl-C).
    pub sender_pid: Option<i32>,
    /// The sender's real uid (with `sender_pid`).
    pub sender_uid: Option<u32>,
}

impl Termination {
    /// Install the SIGINT and SIGTERM handlers (once per process; later calls return the same
    /// handle). From then on the signals no longer end the process: it polls and ends itself.
    pub fn install() -> Result<Self, SignalError> {
        INSTALLED
            .get_or_init(|| {
                for sig in [libc::SIGINT, libc::SIGTERM] {
                    // Stays unsafe (issue 26): a handler that reads the siginfo (the sender's
                    // pid and uid) has no safe registration in any crate; signal-hook's safe
                    // flag API drops the siginfo.
                    // SAFETY: the action only touches atomics, which is async-signal-safe.
                    unsafe {
                        signal_hook_registry::register_sigaction(sig, |info: &libc::siginfo_t| {
                            if SIGNAL
                                .compare_exchange(
                                    0,
                                    info.si_signo,
                                    Ordering::Relaxed,
                                    Ordering::Relaxed,
                                )
                                .is_ok()
                            {
                                SENDER_PID.store(info.si_pid(), Ordering::Relaxed);
                                SENDER_UID.store(info.si_uid(), Ordering::Relaxed);
                            }
                        })
                    }
                    .map_err(|e| SignalError(e.to_string()))?;
                }
                Ok(())
            })
            .clone()
            .map(|()| Self(()))
    }

    /// True once SIGINT or SIGTERM came. One relaxed load: fine inside the loop.
    #[inline]
    pub fn requested(&self) -> bool {
        SIGNAL.load(Ordering::Relaxed) != 0
    }

    /// The first termination signal's number, if one came.
    #[inline]
    pub fn signal(&self) -> Option<i32> {
        match SIGNAL.load(Ordering::Relaxed) {
            0 => None,
            s => Some(s),
        }
    }

    /// The first termination signal and its sender, if one came.
    pub fn origin(&self) -> Option<SignalOrigin> {
        self.signal().map(|signal| {
            let pid = SENDER_PID.load(Ordering::Relaxed);
            SignalOrigin {
                signal,
                sender_pid: (pid > 0).then_some(pid),
                sender_uid: (pid > 0).then(|| SENDER_UID.load(Ordering::Relaxed)),
            }
        })
    }
}

/// "SIGINT", "SIGTERM" or "signal".
pub fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        _ => "signal",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_real_sigterm_sets_the_flag_and_names_its_sender() {
        let t = Termination::install().expect("install");
        assert!(!t.requested());
        rustix::process::kill_process(rustix::process::getpid(), rustix::process::Signal::TERM)
            .expect("kill");
        let until = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while !t.requested() && std::time::Instant::now() < until {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let o = t.origin().expect("the signal was seen");
        assert_eq!(o.signal, libc::SIGTERM);
        assert_eq!(signal_name(o.signal), "SIGTERM");
        assert_eq!(o.sender_pid, Some(std::process::id() as i32));
        assert_eq!(o.sender_uid, Some(rustix::process::getuid().as_raw()));
        // A second install returns a handle to the same flag.
        assert!(Termination::install().expect("again").requested());
    }
}
