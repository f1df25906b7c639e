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
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleep until the absolute CLOCK_MONOTONIC time `t_ns` (clock_nanosleep TIMER_ABSTIME):
/// no drift accumulates across periods. Returns at once if `t_ns` is past. Restarts on EINTR
/// so that a signal (whose handler only sets a flag) does not shorten the period.
#[inline]
pub fn sleep_until_ns(t_ns: u64) {
    let ts = rustix::time::Timespec {
        tv_sec: (t_ns / 1_000_000_000) as i64,
        tv_nsec: (t_ns % 1_000_000_000) as i64,
    };
    let clock = rustix::time::ClockId::Monotonic;
    while rustix::thread::clock_nanosleep_absolute(clock, &ts) == Err(rustix::io::Errno::INTR) {}
}

/// Touch `bytes` of stack now so that the loop never page-faults on it (with mlockall the
/// pages then stay resident).
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 64 * 1024;
    fn touch(n: usize) {
        // black_box: the compiler must assume the whole buffer is read, so it is written
        // (every page of it touched) and stays on the stack across the recursion.
        let mut buf = [0u8; CHUNK];
        core::hint::black_box(&mut buf);
        if n > CHUNK {
            touch(n - CHUNK);
        }
        core::hint::black_box(&buf);
    }
    touch(bytes);
}
