//! Run-level settings: `[rt]` (real-time setup), `[ipc]` (shared-memory transport),
//! `[logging]`, and the bounds of every key that sets time or work in the real-time path.

use crate::duration;
use crate::error::{invalid, ConfigError};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Real-time setup (architecture.md "Timing and real-time setup").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// SCHED_FIFO priority of the plant (1..=99); 0 = normal scheduling.
    pub plant_priority: u8,
    /// SCHED_FIFO priority of the controller (1..=99); 0 = normal scheduling.
    pub controller_priority: u8,
    /// SCHED_FIFO priority of `fuzzyloop-bridge` and all its threads, Zenoh's included
    /// (1..=99); 0 = normal scheduling. On the plant's host the bridge answers in the
    /// controller's place, so it is on the deadline path; below the loop's own priorities
    /// (docs/multihost.md "Real time").
    pub bridge_priority: u8,
    /// CPU of the plant; -1 = not pinned.
    pub plant_cpu: i32,
    /// CPU of the controller; -1 = not pinned.
    pub controller_cpu: i32,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub lock_memory: bool,
    /// Fail instead of warning when an RT setting cannot be applied.
    pub require: bool,
    /// Consecutive missed commands before the plant goes to u = 0.
    pub watchdog_periods: u32,
    /// How long the plant waits for the controller before ticking [s] (number or "5s").
    #[serde(with = "duration::secs")]
    #[schemars(schema_with = "duration::schema")]
    pub connect_timeout: Duration,
    /// PM QoS: the plant and the controller each hold `/dev/cpu_dma_latency` at this many µs
    /// for their lifetime (`"off"`: no request). docs/latency.md says what each choice costs.
    pub cpu_dma_latency_us: CpuDmaLatency,
    /// How the plant waits for command k and the controller for state k (docs/latency.md).
    pub wait: WaitMode,
    /// `wait = "spin"`: the longest each side polls before falling back to the event wait [s]
    /// (number or "100us"). Also the bridge's poll (`fuzzyloop-bridge --wait spin`, its
    /// default whatever `rt.wait` is).
    #[serde(with = "duration::secs")]
    #[schemars(schema_with = "duration::schema")]
    pub spin_window: Duration,
    /// `wait = "spin"`: how long before the next tick t_{k+1} the controller ends its absolute
    /// sleep and starts polling for x_{k+1} [s] (number or "20us"). The plant's bridge
    /// (`--wait spin`) starts its poll as early.
    #[serde(with = "duration::secs")]
    #[schemars(schema_with = "duration::schema")]
    pub spin_lead: Duration,
    /// Retired (an unbounded spin at SCHED_FIFO starves the CPU's kernel threads): refused
    /// with a pointer to `wait = "spin"`. Read only to say so.
    #[serde(default, skip_serializing)]
    #[schemars(skip)]
    pub busy_wait: Option<bool>,
}

/// `rt.cpu_dma_latency_us`: off, or the latency in µs to request from the PM QoS interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CpuDmaLatency {
    /// No request: the idle governor picks any C-state (on a VM with haltpoll: halts the vCPU).
    #[default]
    Off,
    /// Hold /dev/cpu_dma_latency at this many µs (0: no deep idle at all).
    Us(u32),
}

impl CpuDmaLatency {
    /// The requested µs, if any.
    pub fn us(self) -> Option<u32> {
        match self {
            Self::Off => None,
            Self::Us(v) => Some(v),
        }
    }
}

impl std::fmt::Display for CpuDmaLatency {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Off => f.write_str("off"),
            Self::Us(v) => write!(f, "{v} us"),
        }
    }
}

impl std::str::FromStr for CpuDmaLatency {
    type Err = String;
    /// `off` or a number of µs (`0`, `10`, `10us`).
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim();
        if t.eq_ignore_ascii_case("off") {
            return Ok(Self::Off);
        }
        t.trim_end_matches("us")
            .trim()
            .parse::<u32>()
            .map(Self::Us)
            .map_err(|_| {
                format!("invalid cpu_dma_latency {s:?}: \"off\" or a whole number of µs, e.g. 0")
            })
    }
}

impl schemars::JsonSchema for CpuDmaLatency {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "CpuDmaLatency".into()
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({ "anyOf": [{ "type": "string", "enum": ["off"] }, { "type": "integer", "minimum": 0 }] })
    }
}

impl Serialize for CpuDmaLatency {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Off => s.serialize_str("off"),
            Self::Us(v) => s.serialize_u32(*v),
        }
    }
}

impl<'de> Deserialize<'de> for CpuDmaLatency {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Number(i64),
            Text(String),
        }
        match Raw::deserialize(d)? {
            Raw::Number(v) => u32::try_from(v).map(Self::Us).map_err(|_| {
                serde::de::Error::custom(format!(
                    "cpu_dma_latency_us = {v}: \"off\" or a number of µs >= 0"
                ))
            }),
            Raw::Text(t) => t.parse().map_err(serde::de::Error::custom),
        }
    }
}

/// `rt.wait`: the wait strategy of both sides of the loop.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum WaitMode {
    /// Sleep on the iceoryx2 event (no CPU while waiting; each hand-over pays an OS wake-up).
    #[default]
    Event,
    /// Poll for at most `spin_window` (the plant after publishing x_k; the controller from
    /// `spin_lead` before t_{k+1}), then the event wait.
    Spin,
}

impl RtConfig {
    /// The rule for the bridge's SCHED_FIFO priority, `rt.bridge_priority` or the bridge's
    /// `--priority` (one home for both): 0..=99, and below a real-time plant's and
    /// controller's. The bridge polls where a sample is due (docs/multihost.md "Real time"):
    /// above them it could hold the CPU that the sample needs. Err: the rule broken.
    pub fn check_bridge_priority(&self, priority: u8) -> Result<(), String> {
        if priority > 99 {
            return Err("SCHED_FIFO priorities are 1..=99 (0 = normal scheduling)".into());
        }
        for (key, prio) in [
            ("rt.plant_priority", self.plant_priority),
            ("rt.controller_priority", self.controller_priority),
        ] {
            if priority > 0 && prio > 0 && priority >= prio {
                return Err(format!(
                    "must be below {key} ({prio}): the bridge must never preempt the loop"
                ));
            }
        }
        Ok(())
    }
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            plant_priority: 80,
            controller_priority: 79,
            // Normal scheduling missed 1.9 % of the periods across an idle veth pair, FIFO 60
            // 0.05 % (docs/multihost.md "Real time").
            bridge_priority: 70,
            plant_cpu: 0,
            // Its own CPU. Sharing the plant's CPU missed fewer deadlines in `bench jitter`
            // (interleaved, idle and under --load cpu) and answered in 0.6x the time, but with
            // the live view's traffic beside the loop it missed 114-246 of 10 000 periods
            // against 9-45 on two CPUs (docs/latency.md "Placement").
            controller_cpu: 1,
            lock_memory: true,
            require: false,
            watchdog_periods: 10,
            connect_timeout: Duration::from_secs(5),
            cpu_dma_latency_us: CpuDmaLatency::Off,
            wait: WaitMode::Event,
            spin_window: Duration::from_micros(100),
            spin_lead: Duration::from_micros(20),
            busy_wait: None,
        }
    }
}

/// Shared-memory transport.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Instance name: services are `<instance>/state`, `<instance>/command`, ...
    pub instance: String,
    /// Subscriber buffer of the logger, in samples.
    pub logger_buffer: usize,
    /// Silence on the state stream after which the controller and the logger ask iceoryx2
    /// whether the plant is still alive (dead-node detection, which also sees a SIGKILL) [s]
    /// (number or "500ms").
    #[serde(with = "duration::secs")]
    #[schemars(schema_with = "duration::schema")]
    pub peer_timeout: Duration,
    /// What the controller does when its plant is gone (finished or dead).
    pub on_plant_loss: PlantLoss,
}

/// What the controller does once its plant is gone. (The logger always finishes its file and
/// exits — 1 if the plant died or another plant took over —, so that each plant run has its own
/// log; under systemd it is restarted into a new file.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PlantLoss {
    /// Finish cleanly (summary, flushed log) and exit: 0 when the plant finished its run,
    /// 1 when it died (so that systemd's `Restart=on-failure` restarts the unit).
    Exit,
    /// Stay, and start afresh (new estimates, a bumpless join) when a new plant appears. Never
    /// attaches the old run's state to the new plant.
    Wait,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            instance: "fuzzyloop".into(),
            logger_buffer: 1024,
            peer_timeout: Duration::from_millis(500),
            on_plant_loss: PlantLoss::Exit,
        }
    }
}

/// Logger output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// Parent directory of run directories.
    pub dir: String,
    /// Start a new log segment once the current one reaches this many bytes (0 = never;
    /// else at least [`MIN_ROTATE_SIZE`]). docs/log-format.md, "Segments".
    pub rotate_size: u64,
    /// Start a new log segment after this long [s] (0 = never; number or "1h").
    #[serde(with = "duration::secs")]
    #[schemars(schema_with = "duration::schema")]
    pub rotate_interval: Duration,
    /// What the logger writes: `"both"` (the CSV, which the report, plots and tools read, and,
    /// segment by segment, an MCAP file of the same rows for Foxglove / PlotJuggler) or
    /// `"csv"` (the CSV only). docs/log-format.md, "MCAP". Read it with
    /// [`LoggingConfig::log_format`].
    pub format: String,
}

/// The logger's output files (`logging.format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    /// `log.csv` segments only.
    Csv,
    /// `log.csv` and `log.mcap` segments, the same rows.
    Both,
}

impl LogFormat {
    /// The accepted values of `logging.format`.
    pub const VALUES: &'static str = "\"csv\" or \"both\" (CSV + MCAP)";

    /// Whether an MCAP file is written next to each CSV segment.
    pub fn mcap(self) -> bool {
        self == LogFormat::Both
    }
}

impl LoggingConfig {
    /// `logging.format` as a [`LogFormat`]; an error names the key, the value and the rule.
    pub fn log_format(&self) -> Result<LogFormat, ConfigError> {
        match self.format.as_str() {
            "csv" => Ok(LogFormat::Csv),
            "both" => Ok(LogFormat::Both),
            other => Err(invalid(
                "logging.format",
                other,
                format!("must be {}", LogFormat::VALUES),
            )),
        }
    }
}

/// Smallest `logging.rotate_size` (a segment must hold its header and some rows).
pub const MIN_ROTATE_SIZE: u64 = 4096;

impl Default for LoggingConfig {
    fn default() -> Self {
        Self {
            dir: "runs".into(),
            // ~15 min of the motor's log at 1 kHz per segment: bounded files under --forever.
            rotate_size: 256 << 20,
            rotate_interval: Duration::ZERO,
            // CSV + MCAP by default: a viewer (Foxglove, PlotJuggler) is what users open
            // first, and the MCAP costs the logger 1.3-1.6 % of a CPU at 1 kHz (n = 1 and
            // n = 2) and 70 % of the CSV's bytes (docs/results/log-format-cost/). The report,
            // plots and tools read the CSV, which both formats write.
            format: "both".into(),
        }
    }
}

/// The bounds of the keys that set time or work in the real-time path (one home; the values
/// are generous for any real use and small enough that nothing can hang or overflow).
pub mod bounds {
    /// The robust law's adaptation gains and bound estimates, and its δ
    /// (`controller.robust.gamma1` …, `controller.robust.delta1`, `delta2`): the law's own.
    pub use fuzzyloop_control::robust_bounds::{ADAPTATION, DELTA};
    /// timing.period [s]: 10 µs (below, no OS tick of this class is kept) … 1 s.
    pub const PERIOD_S: (f64, f64) = (10e-6, 1.0);
    /// timing.duration [s]: up to a year (`--forever` for unbounded runs).
    pub const DURATION_S: (f64, f64) = (0.0, 366.0 * 86_400.0);
    /// timing.substeps per period.
    pub const MAX_SUBSTEPS: u32 = 10_000;
    /// timing.max_substeps per second of period: 10⁷/s (10 000 at 1 ms). An RK4 substep of the
    /// motor costs ~70 ns here, so the cap is ~0.7 of the period.
    pub const SUBSTEP_RATE: f64 = 1e7;
    /// rt.watchdog_periods · timing.period [s].
    pub const WATCHDOG_S: f64 = 10.0;
    /// rt.connect_timeout, ipc.peer_timeout [s].
    pub const TIMEOUT_S: (f64, f64) = (0.0, 3600.0);
    /// ipc.logger_buffer [samples].
    pub const LOGGER_BUFFER: usize = 1 << 20;
    /// controller.max_catch_up [periods per state].
    pub const MAX_CATCH_UP: u32 = 1_000_000;
    /// rt.cpu_dma_latency_us [µs]: 0 … 100 ms (beyond, no idle state is excluded anyway).
    pub const CPU_DMA_LATENCY_US: u32 = 100_000;
    /// rt.spin_window, rt.spin_lead as a fraction of timing.period: each side spins for at
    /// most half the period, so that its CPU's kernel threads still run every period.
    pub const SPIN_FRACTION: f64 = 0.5;
}
