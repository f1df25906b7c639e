//! Real-time plumbing shared by the plant and controller processes, each piece explicit and
//! optional (ros2_control style): lock memory, SCHED_FIFO priority, CPU pinning, an absolute
//! periodic timer on CLOCK_MONOTONIC, pre-allocated latency histograms, and a counting global
//! allocator that proves the loop body does not allocate.
//!
//! ```
//! use fuzzyloop_rt::{now_ns, sleep_until_ns};
//! let t0 = now_ns();
//! sleep_until_ns(t0 + 1_000_000); // absolute: 1 ms after t0
//! assert!(now_ns() >= t0 + 1_000_000);
//! ```

mod alloc;
mod histogram;
pub mod pm_qos;
mod setup;
mod signal;

pub use alloc::{
    allocation_count, arm_pool, disarm_pool, pool_allocation_count, CountingAllocator,
};
pub use histogram::{LatencyHistogram, Percentiles};
pub use pm_qos::{CpuDmaLatencyHold, CPU_DMA_LATENCY};
pub use setup::{apply_rt, online_cpus, RtError, RtReport, RtRequest};
pub use signal::{signal_name, SignalError, SignalOrigin, Termination};

/// CLOCK_MONOTONIC now, in ns (vDSO: no system call).
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleep until the absolute CLOCK_MONOTONIC time `t_ns` (clock_nanosleep TIMER_ABSTIME):
/// no drift accumulates across periods. Returns at once if `t_ns` is past. Restarts on EINTR
/// so that a signal (whose handler only sets a flag) does not shorten the period.
#[inline]
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Touch `bytes` of stack now so that the loop never page-faults on it (with mlockall the
/// pages then stay resident).
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 64 * 1024;
    fn touch(n: usize) {
        let mut buf = [0u8; CHUNK];
        // SAFETY: volatile write into a local buffer, only to force the page in.
        unsafe { core::ptr::write_volatile(buf.as_mut_ptr(), 1) };
        if n > CHUNK {
            touch(n - CHUNK);
        }
        core::hint::black_box(&buf);
    }
    touch(bytes);
}
