use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy, ThreadPriority,
    ThreadPriorityValue, ThreadSchedulePolicy,
};

/// What a process asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority 1..=99; 0 = leave the scheduling policy alone.
    pub priority: u8,
    /// CPU to pin the calling thread to; None = not pinned.
    pub cpu: Option<usize>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE) and pre-fault the stack.
    pub lock_memory: bool,
    /// Hold /dev/cpu_dma_latency at this many µs for the process's lifetime (PM QoS); None =
    /// no request.
    pub cpu_dma_latency_us: Option<u32>,
    /// Fail instead of degrading to best effort.
    pub require: bool,
}

/// An RT setting that could not be applied.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    /// mlockall failed.
    #[error("mlockall failed: {0} (needs CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK; systemd: LimitMEMLOCK=infinity)")]
    LockMemory(std::io::Error),
    /// sched_setscheduler failed.
    #[error("cannot set SCHED_FIFO priority {priority}: {reason} (needs root, CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority}; systemd: LimitRTPRIO= or CPUSchedulingPolicy=fifo)")]
    Priority {
        /// Requested priority.
        priority: u8,
        /// What the OS said.
        reason: String,
    },
    /// /dev/cpu_dma_latency could not be opened or written.
    #[error("cannot hold {} at {us} us: {source} (needs root, or a unit that opens the file to the service's group: docs/latency.md)", crate::pm_qos::CPU_DMA_LATENCY)]
    CpuDmaLatency {
        /// Requested latency.
        us: u32,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The CPU does not exist or may not be used.
    #[error("cannot pin to CPU {cpu}: {reason}")]
    Affinity {
        /// Requested CPU.
        cpu: usize,
        /// Why.
        reason: String,
    },
}

/// What was actually applied (and what was not, as warnings).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct RtReport {
    /// Memory is locked.
    pub memory_locked: bool,
    /// SCHED_FIFO priority in force (0 = normal scheduling).
    pub fifo_priority: i32,
    /// The policy was already real-time when we started (e.g. set by a systemd unit) and was kept.
    pub policy_inherited: bool,
    /// CPU pinned to.
    pub cpu: Option<usize>,
    /// PM QoS request held for the process's lifetime [µs] (None: no request held).
    #[serde(default)]
    pub cpu_dma_latency_us: Option<u32>,
    /// Things requested but not applied (best-effort mode).
    pub warnings: Vec<String>,
}

impl RtReport {
    /// One line for logs.
    pub fn describe(&self) -> String {
        format!(
            "memory locked: {}, SCHED_FIFO priority: {}{}, cpu: {}, cpu_dma_latency: {}",
            self.memory_locked,
            self.fifo_priority,
            if self.policy_inherited {
                " (inherited)"
            } else {
                ""
            },
            self.cpu
                .map(|c| c.to_string())
                .unwrap_or_else(|| "any".into()),
            self.cpu_dma_latency_us
                .map(|us| format!("held at {us} us"))
                .unwrap_or_else(|| "off".into())
        )
    }
}

fn current_fifo_priority() -> i32 {
    use thread_priority::unix::{
        thread_native_id, thread_schedule_policy_param, RealtimeThreadSchedulePolicy as Rt,
        ThreadSchedulePolicy,
    };
    match thread_schedule_policy_param(thread_native_id()) {
        Ok((ThreadSchedulePolicy::Realtime(Rt::Fifo), p)) => p.sched_priority,
        _ => 0,
    }
}

/// The number of CPUs online (sysconf(_SC_NPROCESSORS_ONLN)): a pin to CPU `c` needs `c <
/// online_cpus()` (the run's check and `config check`'s).
pub fn online_cpus() -> usize {
    // Stays libc (issue 26): rustix has no sysconf, and std's available_parallelism counts
    // the affinity mask and cgroup quota, not the CPUs online that a pin may name.
    // SAFETY: sysconf has no preconditions.
    unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize
}

/// Apply a request to the calling thread. With `require = false` every failure becomes a
/// warning in the report and the process runs best effort.
pub fn apply_rt(req: &RtRequest) -> Result<RtReport, RtError> {
    let mut report = RtReport::default();
    let fail = |e: RtError, report: &mut RtReport| -> Result<(), RtError> {
        if req.require {
            Err(e)
        } else {
            report.warnings.push(e.to_string());
            Ok(())
        }
    };

    if req.lock_memory {
        use rustix::mm::{mlockall, MlockAllFlags};
        match mlockall(MlockAllFlags::CURRENT | MlockAllFlags::FUTURE) {
            Ok(()) => {
                report.memory_locked = true;
                crate::prefault_stack(512 * 1024);
            }
            Err(e) => fail(RtError::LockMemory(e.into()), &mut report)?,
        }
    }

    if let Some(us) = req.cpu_dma_latency_us {
        match crate::pm_qos::hold_for_process(us) {
            Ok(held) => report.cpu_dma_latency_us = Some(held),
            Err(source) => fail(RtError::CpuDmaLatency { us, source }, &mut report)?,
        }
    }

    if let Some(cpu) = req.cpu {
        // Not core_affinity::get_core_ids(): it lists only the CPUs of the *current* mask, so a
        // thread or child born pinned elsewhere could never move.
        let online = online_cpus();
        if cpu >= online {
            fail(
                RtError::Affinity {
                    cpu,
                    reason: format!("this machine has CPUs 0..{}", online - 1),
                },
                &mut report,
            )?;
        } else if core_affinity::set_for_current(core_affinity::CoreId { id: cpu }) {
            report.cpu = Some(cpu);
        } else {
            fail(
                RtError::Affinity {
                    cpu,
                    reason: "sched_setaffinity refused (cpuset or container limits?)".into(),
                },
                &mut report,
            )?;
        }
    }

    if req.priority > 0 {
        let inherited = current_fifo_priority();
        if inherited > 0 {
            // The unit (CPUSchedulingPolicy=fifo) or the parent already made us RT: keep it, so
            // unit and code never fight over the policy.
            report.fifo_priority = inherited;
            report.policy_inherited = true;
        } else {
            let result = ThreadPriorityValue::try_from(req.priority)
                .map_err(|e| e.to_string())
                .and_then(|v| {
                    set_thread_priority_and_policy(
                        thread_native_id(),
                        ThreadPriority::Crossplatform(v),
                        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                    )
                    .map_err(|e| format!("{e:?}"))
                });
            match result {
                Ok(()) => report.fifo_priority = current_fifo_priority(),
                Err(reason) => fail(
                    RtError::Priority {
                        priority: req.priority,
                        reason,
                    },
                    &mut report,
                )?,
            }
        }
    }
    Ok(report)
}
