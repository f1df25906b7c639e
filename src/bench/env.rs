//! The machine a benchmark ran on (from [`crate::machine`], the one home of uname and CPU
//! facts), and the hypervisor's steal time.

use serde::Serialize;

/// The machine a benchmark ran on.
#[derive(Serialize)]
pub(crate) struct Machine {
    pub(crate) kernel: String,
    kernel_version: String,
    pub(crate) preemption: &'static str,
    pub(crate) cpu: String,
    pub(crate) cpus: usize,
    root: bool,
}

pub(crate) fn machine() -> Machine {
    let read = |p: &str| {
        std::fs::read_to_string(p)
            .unwrap_or_default()
            .trim()
            .to_string()
    };
    let u = crate::machine::uname();
    let version = u.version;
    let preemption = preemption(&read("/sys/kernel/realtime"), &version);
    Machine {
        kernel: u.release,
        kernel_version: version,
        preemption,
        cpu: crate::machine::cpu_model(),
        cpus: crate::machine::cpus(),
        // SAFETY: geteuid has no preconditions.
        root: unsafe { libc::geteuid() } == 0,
    }
}

/// The kernel's preemption model from /sys/kernel/realtime (`realtime`, trimmed; "" where it
/// is absent) and the uname version string (`uname -v`).
pub(super) fn preemption(realtime: &str, version: &str) -> &'static str {
    if realtime == "1" || version.contains("PREEMPT_RT") {
        "PREEMPT_RT"
    } else if version.contains("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if version.contains("PREEMPT") {
        "PREEMPT"
    } else {
        "none"
    }
}

/// The steal time of all CPUs so far [USER_HZ ticks] (0 where /proc/stat has none).
pub(super) fn steal_ticks() -> u64 {
    std::fs::read_to_string("/proc/stat")
        .map(|s| steal_of(&s))
        .unwrap_or(0)
}

/// The steal time of the "cpu" line (the first) of a /proc/stat text (0 where it has none).
pub(super) fn steal_of(proc_stat: &str) -> u64 {
    proc_stat
        .lines()
        .next()
        .and_then(|l| l.split_whitespace().nth(8))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}
