//! The machine a benchmark ran on (from [`crate::machine`], the one home of uname and CPU
//! facts), and the hypervisor's steal time.

use serde::Serialize;

/// The machine a benchmark ran on.
#[derive(Serialize)]
pub(crate) struct Machine {
    pub(crate) kernel: String,
    pub(super) kernel_version: String,
    pub(crate) preemption: &'static str,
    /// PREEMPT_DYNAMIC's mode in effect (`crate::machine::preempt_mode`), where known.
    pub(crate) preempt_mode: Option<String>,
    pub(crate) cpu: String,
    pub(crate) cpus: usize,
    pub(super) root: bool,
}

impl Machine {
    /// The machine in one line, as every figure and table names it.
    pub(crate) fn label(&self) -> String {
        format!(
            "{} ({}, {} CPUs, kernel {})",
            self.cpu,
            self.preemption_label(),
            self.cpus,
            self.kernel
        )
    }

    /// The preemption model, and PREEMPT_DYNAMIC's mode where known ("PREEMPT_DYNAMIC
    /// preempt=none").
    pub(crate) fn preemption_label(&self) -> String {
        match &self.preempt_mode {
            Some(m) => format!("{} preempt={m}", self.preemption),
            None => self.preemption.to_string(),
        }
    }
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
        preempt_mode: crate::machine::preempt_mode(),
        cpu: crate::machine::cpu_model(),
        cpus: crate::machine::cpus(),
        root: rustix::process::geteuid().is_root(),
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

#[cfg(test)]
mod tests {
    use super::{preemption, steal_of};

    #[test]
    fn preemption_model_is_read_from_the_uname_version_string() {
        // As `uname -v` prints them on Debian/Ubuntu kernels and this machine's.
        assert_eq!(
            preemption("", "#1 SMP PREEMPT_RT Debian 6.1.69-1 (2023-12-30)"),
            "PREEMPT_RT"
        );
        assert_eq!(
            preemption("0", "#1 SMP PREEMPT_DYNAMIC @0"),
            "PREEMPT_DYNAMIC"
        );
        assert_eq!(preemption("", "#1 SMP PREEMPT Thu Jan 1 2024"), "PREEMPT");
        assert_eq!(preemption("", "#1 SMP Debian 6.1.69-1"), "none");
    }

    #[test]
    fn the_label_names_the_preempt_mode_where_known() {
        let mut m = super::Machine {
            kernel: "7.3.0".into(),
            kernel_version: "#1 SMP PREEMPT_DYNAMIC".into(),
            preemption: "PREEMPT_DYNAMIC",
            preempt_mode: Some("none".into()),
            cpu: "AMD EPYC".into(),
            cpus: 2,
            root: true,
        };
        assert_eq!(
            m.label(),
            "AMD EPYC (PREEMPT_DYNAMIC preempt=none, 2 CPUs, kernel 7.3.0)"
        );
        m.preempt_mode = None;
        assert_eq!(
            m.label(),
            "AMD EPYC (PREEMPT_DYNAMIC, 2 CPUs, kernel 7.3.0)"
        );
    }

    #[test]
    fn sys_kernel_realtime_wins_over_the_version_string() {
        assert_eq!(preemption("1", "#1 SMP PREEMPT_DYNAMIC @0"), "PREEMPT_RT");
        assert_eq!(preemption("1", ""), "PREEMPT_RT");
    }

    #[test]
    fn steal_is_the_eighth_figure_of_the_cpu_line() {
        let stat = "cpu  10132153 290696 3084719 46828483 16683 0 25195 175628 0 0\n\
                    cpu0 5066076 145348 1542359 23414241 8341 0 12597 87814 0 0\n";
        assert_eq!(steal_of(stat), 175628);
        // Old kernels without the steal column, and no /proc/stat at all.
        assert_eq!(steal_of("cpu  1 2 3 4 5 6 7\n"), 0);
        assert_eq!(steal_of(""), 0);
    }
}
