//! PM QoS: a CPU wake-up latency request through `/dev/cpu_dma_latency`. While the file is held
//! open with a value written, the idle governor keeps every CPU out of idle states whose exit
//! latency exceeds it (0: no idle state but polling). Closing the file drops the request, so a
//! request lives exactly as long as its [`CpuDmaLatencyHold`] (or, through [`hold_for_process`],
//! as long as the process). cyclictest does the same unless run with `--laptop`.

use std::fs::File;
use std::io::Write;
use std::sync::OnceLock;

/// The kernel's PM QoS file for the CPU DMA (wake-up) latency.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// An active request; dropping it releases the request.
#[derive(Debug)]
pub struct CpuDmaLatencyHold {
    _file: File,
    us: u32,
}

impl CpuDmaLatencyHold {
    /// Request a wake-up latency of at most `us` µs until the hold is dropped. Fails as the OS
    /// says (the file is root's, mode 0600, unless a unit or udev rule opened it to a group).
    pub fn new(us: u32) -> std::io::Result<Self> {
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(CPU_DMA_LATENCY)?;
        // The interface takes a native-endian s32 (or an ASCII hex string); a short write
        // would be refused by the kernel, so one write_all is the whole request.
        file.write_all(&(us.min(i32::MAX as u32) as i32).to_ne_bytes())?;
        Ok(Self { _file: file, us })
    }

    /// The requested latency [µs].
    pub fn us(&self) -> u32 {
        self.us
    }
}

static PROCESS_HOLD: OnceLock<CpuDmaLatencyHold> = OnceLock::new();

/// Hold a request for the rest of the process's life (the kernel drops it at exit, also after a
/// crash). A second call keeps the first request and returns its value.
pub fn hold_for_process(us: u32) -> std::io::Result<u32> {
    if let Some(h) = PROCESS_HOLD.get() {
        return Ok(h.us());
    }
    let h = CpuDmaLatencyHold::new(us)?;
    Ok(PROCESS_HOLD.get_or_init(|| h).us())
}

/// The request this process holds for its lifetime, if any.
pub fn process_hold_us() -> Option<u32> {
    PROCESS_HOLD.get().map(CpuDmaLatencyHold::us)
}
