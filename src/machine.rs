//! What this machine is, read once here for every report and benchmark: uname(2) (rather than
//! running `uname`, which a minimal container may lack) and the CPU model.

/// uname(2)'s fields ("unknown" where it failed).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Uname {
    /// Kernel name (`uname -s`).
    pub sysname: String,
    /// Host name (`uname -n`).
    pub nodename: String,
    /// Kernel release (`uname -r`).
    pub release: String,
    /// Kernel version and build (`uname -v`), where PREEMPT_RT / PREEMPT_DYNAMIC shows.
    pub version: String,
    /// Architecture (`uname -m`).
    pub machine: String,
}

/// This machine's uname(2).
pub fn uname() -> Uname {
    let u = rustix::system::uname();
    let field = |f: &std::ffi::CStr| f.to_string_lossy().into_owned();
    Uname {
        sysname: field(u.sysname()),
        nodename: field(u.nodename()),
        release: field(u.release()),
        version: field(u.version()),
        machine: field(u.machine()),
    }
}

/// The CPU model from /proc/cpuinfo ("" when it does not say).
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .unwrap_or("")
        .trim()
        .to_string()
}

/// The preemption mode a PREEMPT_DYNAMIC kernel runs in (`none`, `voluntary`, `full`,
/// `lazy`), where it can be read: the active one of /sys/kernel/debug/sched/preempt (root and
/// debugfs), else, on a PREEMPT_DYNAMIC kernel, the `preempt=` of the kernel command line
/// (which sets it at boot; other kernels ignore it); None when neither says. It matters to
/// the loop (docs/latency.md "Placement"): with `none` a task inside the kernel keeps its CPU
/// when the loop's SCHED_FIFO thread wakes, until it returns to user space, so a neighbour's
/// copy or build stalls the loop for milliseconds.
pub fn preempt_mode() -> Option<String> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let dynamic = uname().version.contains("PREEMPT_DYNAMIC");
    preempt_mode_of(
        read("/sys/kernel/debug/sched/preempt").as_deref(),
        read("/proc/cmdline").filter(|_| dynamic).as_deref(),
    )
}

/// [`preempt_mode`] from the texts of debugfs' `sched/preempt` ("none voluntary (full) lazy",
/// the active one in parentheses) and /proc/cmdline.
pub fn preempt_mode_of(debugfs: Option<&str>, cmdline: Option<&str>) -> Option<String> {
    let active = debugfs.and_then(|d| {
        d.split_whitespace()
            .find_map(|w| w.strip_prefix('(')?.strip_suffix(')'))
            .map(str::to_string)
    });
    active.or_else(|| {
        // The kernel's own command line, before any `--` (what follows is init's).
        cmdline?
            .split_whitespace()
            .take_while(|w| *w != "--")
            .filter_map(|w| w.strip_prefix("preempt="))
            .last()
            .map(str::to_string)
    })
}

/// Online CPUs (1 when unknown).
pub fn cpus() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

#[cfg(test)]
mod tests {
    #[test]
    fn uname_matches_the_kernels_own_files() {
        let u = super::uname();
        let read = |p: &str| std::fs::read_to_string(p).map(|s| s.trim().to_string());
        assert_eq!(u.sysname, "Linux");
        if let Ok(release) = read("/proc/sys/kernel/osrelease") {
            assert_eq!(u.release, release);
        }
        if let Ok(version) = read("/proc/sys/kernel/version") {
            assert_eq!(u.version, version);
        }
        assert!(!u.machine.is_empty() && u.machine != "unknown");
        assert!(super::cpus() >= 1);
    }

    #[test]
    fn the_preempt_mode_is_debugfs_active_one_else_the_kernel_command_line() {
        use super::preempt_mode_of as mode;
        // This VM's command line (abridged): preempt=none, and init's own options after `--`.
        let cmdline = "console=ttyS0 quiet rdinit=/process_api preempt=none sched_delay_zero=0 -- --firecracker-init --preempt=full\n";
        assert_eq!(mode(None, Some(cmdline)).as_deref(), Some("none"));
        assert_eq!(
            mode(Some("none voluntary (full) lazy\n"), Some(cmdline)).as_deref(),
            Some("full")
        );
        // The last of several wins, as the kernel parses them.
        assert_eq!(
            mode(None, Some("preempt=voluntary preempt=full")).as_deref(),
            Some("full")
        );
        assert_eq!(mode(Some("none voluntary full"), Some("quiet")), None);
        // A `--` at the start: all of it is init's.
        assert_eq!(mode(None, Some("-- preempt=full")), None);
        assert_eq!(mode(None, None), None);
    }
}
