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
}
