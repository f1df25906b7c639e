//! The command line: clap's structs and the dispatch of each command, behind [`main`], which
//! `src/main.rs` calls.

use crate::{
    bench, bench_controllers, bench_ipc, bench_multihost, deploy, external, interop, live, outdir,
    replay, report, run, sim,
};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use fuzzyloop_config::{LawKind, ValidConfig};
use fuzzyloop_services::common::{self as service, parse_duration, ConfigArgs};
use std::ffi::OsString;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "fuzzyloop",
    version = fuzzyloop_ipc::BUILD_ID,
    about = "Robust fuzzy control (Tang & Velez-Diaz 2003) as a real-time IPC test bench"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `--controller` of `sim`: a registered law, `both` (the paper's comparison: baseline and
/// robust) or `all` (every registered law).
fn sim_laws_parser() -> impl clap::builder::TypedValueParser<Value = SimLaws> {
    use clap::builder::TypedValueParser;
    let names = LawKind::ALL.iter().map(|l| l.name()).chain(["both", "all"]);
    clap::builder::PossibleValuesParser::new(names).try_map(|s| {
        let laws = match s.as_str() {
            "both" => vec![LawKind::Baseline, LawKind::Robust],
            "all" => LawKind::ALL.to_vec(),
            name => vec![LawKind::from_name(name).ok_or("unknown law")?],
        };
        Ok::<_, &str>(SimLaws { name: s, laws })
    })
}

/// `sim` without `--controller`: the paper's pair (baseline and robust), and the config's own
/// law beside them when it is another one (a PID config is simulated with its PID).
fn default_sim_laws(configured: LawKind) -> SimLaws {
    let mut laws = vec![LawKind::Baseline, LawKind::Robust];
    if laws.contains(&configured) {
        return SimLaws {
            name: "both".into(),
            laws,
        };
    }
    laws.push(configured);
    SimLaws {
        name: format!("both-{}", configured.name()),
        laws,
    }
}

/// The controller of a supervised run: fuzzyloop's, with a registered law, or the user's own
/// process.
#[derive(Clone, Copy, Debug, PartialEq)]
enum RunLaw {
    /// fuzzyloop's controller with this law.
    Law(LawKind),
    /// Your own controller process (docs/interop.md "Writing a controller"): `run` starts
    /// plant + logger and waits for it.
    External,
}

/// `--controller` of `run`: a registered law (`controller.law` names, from the registry) or
/// `external`.
fn run_law_parser() -> impl clap::builder::TypedValueParser<Value = RunLaw> {
    use clap::builder::TypedValueParser;
    let names = LawKind::ALL.iter().map(|l| l.name()).chain(["external"]);
    clap::builder::PossibleValuesParser::new(names).try_map(|s| match s.as_str() {
        "external" => Ok(RunLaw::External),
        name => LawKind::from_name(name)
            .map(RunLaw::Law)
            .ok_or("unknown law"),
    })
}

/// The plant of a supervised run, when it is not fuzzyloop's emulator.
#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum RunPlant {
    /// Your own plant process (a real drive, your simulator; docs/interop.md "Writing a
    /// plant"): `run` starts controller + logger and waits for it.
    External,
}

/// The laws `sim` runs (one value of `--controller`, kept for the output folder's name).
#[derive(Clone, Debug)]
struct SimLaws {
    name: String,
    laws: Vec<LawKind>,
}

#[derive(Subcommand)]
enum Command {
    /// Offline simulation of paper.md §5: CSV, PNG plots (Figs 1-4) and a summary.
    Sim {
        /// Run configuration (TOML); built-in paper defaults when absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Which law(s) to run: a law, both (baseline and robust) or all [default: both,
        /// and the config's controller.law when it is another one].
        #[arg(long, value_parser = sim_laws_parser())]
        controller: Option<SimLaws>,
        /// Output directory, used only if new or empty (unless --clean) [default: a new
        /// folder sim-out/<UTC time>-<law>/ per invocation, linked as sim-out/latest].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Skip the PNG plots.
        #[arg(long)]
        no_plots: bool,
        /// Into a non-empty --out: first remove the files sim writes there (<law>.csv,
        /// <law>_*.png, summary.json), nothing else.
        #[arg(long)]
        clean: bool,
    },
    /// Start plant, controller and logger as three processes over iceoryx2, supervise, report.
    #[command(
        mut_arg("duration", |a| {
            a.env("FUZZYLOOP_DURATION").help(
                "Run length (overrides timing.duration), e.g. 10s. Without the flag, \
                 $FUZZYLOOP_DURATION if set",
            )
        }),
        after_help = EXIT_CODES
    )]
    Run {
        /// --config, --instance, --duration (the processes' own loading and overrides).
        #[command(flatten)]
        config: ConfigArgs,
        /// Parent directory of run directories [default: logging.dir of the config, "runs"].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Law (overrides controller.law), or `external`: your own controller process.
        #[arg(long, value_parser = run_law_parser())]
        controller: Option<RunLaw>,
        /// `external`: your own plant process, driven by fuzzyloop's controller.
        #[arg(long, value_enum, conflicts_with = "controller")]
        plant: Option<RunPlant>,
        /// With an external controller or plant: how long to wait for it (exit 1 after).
        #[arg(long, value_name = "DUR", default_value = "30s", value_parser = parse_duration)]
        peer_timeout: std::time::Duration,
        /// Fail instead of running best effort when RT settings are refused.
        #[arg(long)]
        require_rt: bool,
        /// Skip the PNG plots.
        #[arg(long)]
        no_plots: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Print the report as JSON (the content of <run dir>/report.json) instead of text.
        #[arg(long)]
        json: bool,
        /// Fail (exit 3) with more deadline misses than N.
        #[arg(long, value_name = "N")]
        max_misses: Option<u64>,
        /// Fail (exit 3) with more safe-state entries than N.
        #[arg(long, value_name = "N")]
        max_safe_state_entries: Option<u64>,
        /// Fail (exit 3) when the tracking RMS error after 2 s exceeds RAD (or there is none).
        #[arg(long, value_name = "RAD", value_parser = parse_non_negative)]
        max_rms: Option<f64>,
        /// Fail (exit 3) when the response latency p99 exceeds DUR (e.g. 500us).
        #[arg(long, value_name = "DUR", value_parser = parse_duration)]
        max_response_p99: Option<std::time::Duration>,
        /// Fail (exit 3) when the logger lost more than N samples (states + commands).
        #[arg(long, value_name = "N")]
        max_lost_samples: Option<u64>,
        /// Allow up to N plant faults (periods the model could not advance) [default: 0: a run
        /// with a plant fault exits 3].
        #[arg(long, value_name = "N")]
        max_plant_faults: Option<u64>,
        /// Also serve the Foxglove live view on ws://127.0.0.1:PORT while the run lasts
        /// (`fuzzyloop live` as a separate, non-real-time process; default port 8765).
        #[arg(long, value_name = "PORT", num_args = 0..=1, default_missing_value = "8765")]
        live: Option<u16>,
    },
    /// Re-run a recorded run offline from its directory (config, the log's schedule of misses,
    /// refusals and safe state, sensor seed, drive delay) and check it against the log period
    /// by period; with --controller, --set or --no-misses a what-if, with --sweep a grid of
    /// what-ifs (docs/replay.md).
    #[command(after_help = REPLAY_EXIT_CODES)]
    Replay {
        /// The run directory (of `fuzzyloop run`: config.toml, log.csv, log-2.csv, ...).
        run_dir: PathBuf,
        /// What-if: another law (a `controller.law` value: robust, baseline, ...).
        #[arg(long, value_name = "LAW")]
        controller: Option<String>,
        /// What-if: set any config key (dotted path, TOML value), e.g. controller.robust.gamma1=2;
        /// repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// What-if: the same periods without a miss, a refusal or a late answer.
        #[arg(long)]
        no_misses: bool,
        /// Replay once per point of a grid: KEY=START:STOP:COUNT (evenly spaced, ends
        /// included); repeatable, the keys form a grid. Spread over the CPUs.
        #[arg(long, value_name = "KEY=START:STOP:COUNT")]
        sweep: Vec<String>,
        /// The what-if's (or sweep's) directory [default: RUN_DIR/whatif-<options> or
        /// RUN_DIR/sweep-<keys>]; its own files in it are replaced.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Skip the PNG figures.
        #[arg(long)]
        no_plots: bool,
    },
    /// Compare two recorded runs (or a run and its what-if): per-joint table (RMS, max error,
    /// max |u|, safe-state periods) on stdout and as JSON, overlay figures.
    Compare {
        /// First run directory (drawn blue; its misses are marked).
        run_a: PathBuf,
        /// Second run directory (drawn red).
        run_b: PathBuf,
        /// Output directory for comparison.json and the figures [default:
        /// compare-<A>-<B>]; its own files in it are replaced.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Skip the PNG figures.
        #[arg(long)]
        no_plots: bool,
    },
    /// Benchmarks: loop jitter vs cyclictest, IPC latency.
    Bench {
        #[command(subcommand)]
        which: BenchKind,
    },
    /// Install the executable (+ fuzzyloop-plant etc. symlinks), the systemd units and a
    /// default config.
    InstallUnits {
        /// The executable goes to PREFIX/bin.
        #[arg(long, default_value = "/usr/local")]
        prefix: PathBuf,
        /// Unit directory.
        #[arg(long, default_value = "/etc/systemd/system")]
        unit_dir: PathBuf,
        /// Config directory.
        #[arg(long, default_value = "/etc/fuzzyloop")]
        config_dir: PathBuf,
        /// Instance whose default config is written.
        #[arg(long, default_value = "fuzzyloop")]
        instance: String,
        /// Do not create the `fuzzyloop` system user.
        #[arg(long)]
        no_user: bool,
    },
    /// Live counters of a running loop (ticks, misses, latency), whoever started it.
    Status {
        /// Instance name.
        #[arg(long, default_value = "fuzzyloop")]
        instance: String,
        /// JSON output (with --watch: one object per line).
        #[arg(long)]
        json: bool,
        /// How long to wait for a status sample.
        #[arg(long, default_value = "2s", value_parser = parse_duration)]
        timeout: std::time::Duration,
        /// Print the status again every --interval until Ctrl-C or the plant stops.
        #[arg(long, conflicts_with = "list")]
        watch: bool,
        /// Time between two statuses of --watch.
        #[arg(long, default_value = "1s", value_parser = parse_duration, requires = "watch")]
        interval: std::time::Duration,
        /// List the instances running on this machine (iceoryx2 service discovery).
        #[arg(long, conflicts_with = "instance")]
        list: bool,
        /// Look only into this iceoryx2 domain (root directory) [default: your own
        /// ($FUZZYLOOP_IPC_ROOT or /tmp/fuzzyloop-<uid>) and the units' /run/fuzzyloop/ipc].
        #[arg(long, value_name = "DIR")]
        ipc_root: Option<PathBuf>,
    },
    /// The wire contract of an instance for third-party clients, as JSON (docs/interop.md):
    /// the iceoryx2 root path and prefix of its domain, each service's name, type name, size
    /// and QoS.
    Interop {
        /// Instance name.
        #[arg(long, default_value = "fuzzyloop")]
        instance: String,
        /// Run configuration (TOML) for n and ipc.logger_buffer; paper defaults when absent.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Foxglove WebSocket view of a running loop (ws://BIND:PORT): q, q_d, u, s, rho_hat,
    /// eps_hat, response latency and misses live, for Foxglove, Lichtblick or any client of the
    /// Foxglove WebSocket protocol (docs/foxglove.md). Give it the run's --config and --instance.
    Live {
        /// --config (the run's: n and the buffer sizes), --instance, --duration (stop after;
        /// default: until Ctrl-C).
        #[command(flatten)]
        config: ConfigArgs,
        /// TCP port.
        #[arg(long, default_value_t = 8765)]
        port: u16,
        /// Address to listen on (127.0.0.1: this machine only; any other needs --token).
        #[arg(long, default_value = "127.0.0.1")]
        bind: String,
        /// A secret every client must present (ws://HOST:PORT/?token=TOKEN or
        /// `Authorization: Bearer TOKEN`); required for a non-loopback --bind.
        #[arg(long, env = "FUZZYLOOP_LIVE_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// A browser origin allowed to connect besides pages served from the loopback
        /// (e.g. https://app.foxglove.dev); repeatable. Non-browser clients send none.
        #[arg(long, value_name = "ORIGIN")]
        allow_origin: Vec<String>,
        /// Connections served at once (more get HTTP 503).
        #[arg(long, value_name = "N", default_value_t = live::DEFAULT_MAX_CLIENTS)]
        max_clients: usize,
    },
    /// Shell completion script for SHELL on stdout (e.g. `fuzzyloop completions bash >
    /// /etc/bash_completion.d/fuzzyloop`).
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Man pages (roff): fuzzyloop.1 on stdout, or one page per command into --out DIR.
    Man {
        /// Write fuzzyloop.1, fuzzyloop-run.1, ... into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Configuration tools.
    Config {
        #[command(subcommand)]
        action: ConfigAction,
    },
    /// The plant emulator process (what `fuzzyloop run` and the units start as
    /// `fuzzyloop-plant`); `fuzzyloop plant --help` for its options.
    #[command(disable_help_flag = true)]
    Plant {
        /// The plant's own options (--config, --instance, --duration, --run-dir, ...).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
    /// The controller process (`fuzzyloop-controller`); `fuzzyloop controller --help`.
    #[command(disable_help_flag = true)]
    Controller {
        /// The controller's own options.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
    /// The logger process (`fuzzyloop-logger`); `fuzzyloop logger --help`.
    #[command(disable_help_flag = true)]
    Logger {
        /// The logger's own options.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
    /// Plant and controller on two hosts over Zenoh: runs `fuzzyloop-bridge` (a separate
    /// executable, beside this one or on PATH: `cargo build --release -p fuzzyloop-bridge`);
    /// `fuzzyloop bridge --help`, docs/multihost.md.
    // Hidden until the README's command table lists it (it is at its word limit, and
    // .ci/readme-commands runs every listed command, which needs the bridge built).
    #[command(disable_help_flag = true, hide = true)]
    Bridge {
        /// The bridge's own options (--side, --instance, --listen, --connect, ...).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
}

/// `fuzzyloop bridge`: exec the bridge, which lives in its own executable so that this one
/// never compiles Zenoh.
fn exec_bridge(args: Vec<OsString>) -> Result<()> {
    use std::os::unix::process::CommandExt;
    const BRIDGE: &str = "fuzzyloop-bridge";
    let beside = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join(BRIDGE)))
        .filter(|p| p.is_file());
    let program = beside.unwrap_or_else(|| PathBuf::from(BRIDGE));
    let e = std::process::Command::new(&program).args(args).exec();
    anyhow::bail!(
        "cannot run {}: {e} (build it: cargo build --release -p fuzzyloop-bridge; install it beside fuzzyloop)",
        program.display()
    )
}

/// `--wait` of `bench jitter` (rt.wait).
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum WaitArg {
    Event,
    Spin,
}

impl From<WaitArg> for fuzzyloop_config::WaitMode {
    fn from(w: WaitArg) -> Self {
        match w {
            WaitArg::Event => Self::Event,
            WaitArg::Spin => Self::Spin,
        }
    }
}

#[derive(Subcommand)]
enum BenchKind {
    /// The three-process loop and cyclictest, interleaved, same period/priority/CPU.
    Jitter {
        /// Run configuration (TOML); built-in paper defaults when absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Length of each half of a round.
        #[arg(long, default_value = "60s", value_parser = parse_duration)]
        duration: std::time::Duration,
        /// Loop period (1ms, 100us, ...).
        #[arg(long, default_value = "1ms", value_parser = parse_duration)]
        period: std::time::Duration,
        /// Rounds of (loop, cyclictest).
        #[arg(long, default_value_t = 3)]
        rounds: u32,
        /// Background load on both cores during both halves (stress-ng).
        #[arg(long, value_enum, default_value = "none")]
        load: bench::Load,
        /// PM QoS choices, each run by the loop and by cyclictest under the same hold:
        /// comma-separated `off` or µs (e.g. `off,0`); default: the config's
        /// rt.cpu_dma_latency_us.
        #[arg(long, value_delimiter = ',')]
        cpu_dma_latency: Vec<fuzzyloop_config::CpuDmaLatency>,
        /// Wait strategies of the loop, comma-separated (`event,spin`); default: the config's
        /// rt.wait.
        #[arg(long, value_delimiter = ',', value_enum)]
        wait: Vec<WaitArg>,
        /// Where the JSON, Markdown and PNG go, used only if new or empty (unless --append)
        /// [default: a new folder bench-out/<UTC time>-jitter/ per invocation, linked as
        /// bench-out/latest].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Into a non-empty --out: add this bench's files (named by time stamp) beside the
        /// others, e.g. `--out docs/results --append`.
        #[arg(long)]
        append: bool,
    },
    /// One-way and round-trip latency over iceoryx2 between two processes (busy-wait, event)
    /// and between two threads (floor).
    Ipc {
        /// Round trips per case.
        #[arg(long, default_value_t = 20000)]
        iterations: u64,
        /// PM QoS choices, each case run under each (`off` or µs, comma-separated); a value
        /// needs root.
        #[arg(long, value_delimiter = ',', default_value = "off,0")]
        cpu_dma_latency: Vec<fuzzyloop_config::CpuDmaLatency>,
        /// The target/release directory of an iceoryx2 checkout with its benchmarks built
        /// (`cargo build --release -p benchmark-event -p benchmark-publish-subscribe`): run
        /// them under the same PM QoS and put their figures beside these.
        #[arg(long)]
        iceoryx2_bench_dir: Option<PathBuf>,
        /// Where the JSON and Markdown go, used only if new or empty (unless --append)
        /// [default: a new folder bench-out/<UTC time>-ipc/ per invocation, linked as
        /// bench-out/latest].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Into a non-empty --out: add this bench's files (named by time stamp).
        #[arg(long)]
        append: bool,
    },
    /// fuzzyloop's controller beside external controllers (your processes), interleaved under
    /// the same config: the plant's response p50/p99 and the misses of each (docs/interop.md
    /// "Measuring an external controller").
    Controllers {
        /// Run configuration (TOML); built-in paper defaults when absent. The external
        /// controllers get it as `--config F`.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Length of each run.
        #[arg(long, default_value = "30s", value_parser = parse_duration)]
        duration: std::time::Duration,
        /// Rounds (each runs every controller once, in the order given).
        #[arg(long, default_value_t = 3)]
        rounds: u32,
        /// `builtin`, or `LABEL=COMMAND` (split at spaces; started with `--instance NAME
        /// --config F` appended), e.g. `rust=target/release/examples/pd_controller`; repeat.
        #[arg(long = "controller", value_name = "builtin|LABEL=COMMAND", value_parser = bench_controllers::parse_contender, required = true)]
        controllers: Vec<bench_controllers::Contender>,
        /// Where the JSON and Markdown go; must be empty or new unless --append [default: a
        /// new folder bench-out/<UTC time>-controllers].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Into a non-empty --out: add this bench's files (named by time stamp).
        #[arg(long)]
        append: bool,
    },
    /// The loop across two hosts over Zenoh, like for like (docs/multihost.md "Benchmark"):
    /// per added delay and loss, Zenoh's own ping/pong and the two-host loop over one veth
    /// link (scripts/netns-pair), against the same loop local; then where the loop breaks.
    /// Needs root.
    Multihost {
        /// Run configuration (TOML); built-in paper defaults when absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Length of each run (the local ones and each point's).
        #[arg(long, default_value = "10s", value_parser = parse_duration)]
        duration: std::time::Duration,
        /// Added one-way delays (each way), comma-separated.
        #[arg(long, value_delimiter = ',', default_values = ["0us", "100us", "300us", "500us"], value_parser = fuzzyloop_config::parse_duration)]
        delays: Vec<std::time::Duration>,
        /// Loss per direction [%], comma-separated.
        #[arg(long, value_delimiter = ',', default_values = ["0", "1"])]
        loss: Vec<f64>,
        /// Zenoh ping/pong round trips per point (at the loop's period).
        #[arg(long, default_value_t = 2000)]
        ping: u64,
        /// Sweep this many times, one round after the other; each point's figures are then
        /// the median over the rounds (each round's runs are in the JSON).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
        rounds: u32,
        /// The loop is broken when it misses more than this share of its ticks [%].
        #[arg(long, default_value_t = 1.0)]
        break_misses: f64,
        /// Bisect the break point (at the smallest loss) to this resolution.
        #[arg(long, default_value = "25us", value_parser = parse_duration)]
        break_resolution: std::time::Duration,
        /// Largest delay the break search tries.
        #[arg(long, default_value = "2ms", value_parser = parse_duration)]
        break_max: std::time::Duration,
        /// No break search: the sweep only.
        #[arg(long)]
        no_break_search: bool,
        /// How the delay is made: tc netem, or fuzzyloop-netdelay's NFQUEUE emulation where
        /// the kernel has no netem (auto), or always.
        #[arg(long, value_enum, default_value = "auto")]
        delay_via: bench_multihost::DelayVia,
        /// scripts/netns-pair [default: the one of the checkout this executable was built
        /// in, else ./scripts/netns-pair].
        #[arg(long, env = "FUZZYLOOP_NETNS_PAIR")]
        netns_pair: Option<PathBuf>,
        /// Where the JSON, Markdown, PNG and the runs go; must be empty or new unless
        /// --append [default: a new folder bench-out/<UTC time>-multihost].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Into a non-empty --out: add this bench's files (named by time stamp).
        #[arg(long)]
        append: bool,
    },
    /// The echo side of `bench ipc` (started by it).
    #[command(hide = true)]
    IpcPeer {
        #[arg(long)]
        instance: String,
        #[arg(long, value_enum)]
        mode: bench_ipc::Mode,
        #[arg(long)]
        iterations: u64,
        /// CPU of the echo peer.
        #[arg(long, default_value_t = 1)]
        cpu: usize,
        /// SCHED_FIFO priority of the echo peer (where permitted).
        #[arg(long, default_value_t = 80)]
        priority: u8,
    },
}

#[derive(Subcommand)]
enum ConfigAction {
    /// Print the effective configuration as TOML (feeding it back gives the same run).
    Print {
        /// Run configuration (TOML); built-in paper defaults when absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Write each table's and key's meaning, unit and bound above it as a TOML comment.
        #[arg(long)]
        explain: bool,
    },
    /// The key reference: every key with its type, default, unit, bound and the paper's
    /// symbol and equation, from the parameter structs' doc comments (docs/config.md).
    Keys {
        /// Only the keys at or under this table or key (`controller.robust`, `plant.motor`).
        prefix: Option<String>,
        /// As the Markdown table of docs/config.md.
        #[arg(long)]
        markdown: bool,
    },
    /// Validate a configuration file and print its warnings.
    Check {
        /// Run configuration (TOML).
        config: PathBuf,
    },
}

/// Exit status of the CLI, as of the three processes (`fuzzyloop_services::common::exit_with`).
const EXIT_CODES: &str = "Exit status: 0 when the run completed and the report was printed \
(and passed its --max-... thresholds); 2 for a bad configuration (file or override, the key \
is named) or command line; 3 when the run completed but breached a --max-... threshold (the \
message names it and the measured value), had plant faults beyond --max-plant-faults (0 by \
default), or ended before its planned ticks while a threshold was set; 130 / 143 when SIGINT / \
SIGTERM to `run` ended the run (the report of what ran is printed and written first); 1 for \
anything else (a process failed, or the loop ended early without `run` being asked to stop: \
the report says which signal and sender ended it).";

const REPLAY_EXIT_CODES: &str = "Exit status of a replay without what-if options: 0 when every \
period of the run is in the log and reproduced bit for bit; 3 when a period differs (the first \
period and field are printed); 4 when the log lost rows or was truncated (reproduced up to the \
first loss, which is printed). A what-if or sweep exits 0 when it ran. 2 for a bad --set, \
--sweep or command line (the key is named); 1 for anything else (no run directory, an \
unreadable log).";

/// `fuzzyloop man`: the page of the whole command on stdout, or one page per visible
/// subcommand (`fuzzyloop-run.1`, `fuzzyloop-bench-jitter.1`, ...) into `out`.
fn man(out: Option<PathBuf>) -> Result<()> {
    // Without the `help` subcommands: clap_mangen would list a fuzzyloop-help(1) (and
    // fuzzyloop-bench-help(1) ...) it never writes; `--help` is in every page.
    fn without_help(cmd: clap::Command) -> clap::Command {
        cmd.disable_help_subcommand(true)
            .mut_subcommands(without_help)
    }
    let cmd = without_help(<Cli as clap::CommandFactory>::command());
    let Some(dir) = out else {
        let mut buf = Vec::new();
        clap_mangen::Man::new(cmd).render(&mut buf)?;
        use std::io::Write;
        std::io::stdout().write_all(&buf)?;
        return Ok(());
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    clap_mangen::generate_to(cmd, &dir)
        .with_context(|| format!("cannot write man pages into {}", dir.display()))?;
    let mut pages: Vec<_> = std::fs::read_dir(&dir)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "1"))
        .collect();
    pages.sort();
    for p in pages {
        println!("{}", p.display());
    }
    Ok(())
}

/// A bench's output folder: without --out a new one under bench-out/; an explicit one new or
/// empty, or anything with --append.
fn prepare_bench_out(out: Option<PathBuf>, command: &str, append: bool) -> Result<PathBuf> {
    let Some(out) = out else {
        let kind = command.trim_start_matches("bench ");
        let stamp = outdir::utc_stamp(std::time::SystemTime::now());
        return outdir::new_in(Path::new("bench-out"), &format!("{stamp}-{kind}"));
    };
    let policy = if append {
        outdir::NonEmpty::Append
    } else {
        outdir::NonEmpty::Refuse {
            option: "--append (adds this bench's time-stamped files beside them), or leave out --out (a new folder under bench-out/)",
        }
    };
    outdir::prepare(&out, command, policy)?;
    Ok(out)
}

/// What a valid config asks of this machine that it does not have: a CPU to pin to beyond
/// the online ones (the run then stays unpinned, or fails with --require-rt).
fn machine_warnings(cfg: &ValidConfig) -> Vec<String> {
    let online = fuzzyloop_rt::online_cpus();
    [
        ("rt.plant_cpu", cfg.rt.plant_cpu),
        ("rt.controller_cpu", cfg.rt.controller_cpu),
    ]
    .into_iter()
    .filter(|(_, cpu)| usize::try_from(*cpu).is_ok_and(|c| c >= online))
    .map(|(key, cpu)| {
        format!(
            "`{key}` = {cpu}: this machine has {online} CPU(s) online (0..{}); a run leaves \
             that process unpinned (with --require-rt it fails): choose a CPU below {online} \
             or -1 (unpinned)",
            online - 1
        )
    })
    .collect()
}

/// A threshold given as a plain number that must be >= 0.
fn parse_non_negative(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a number >= 0")),
    }
}

/// The config of a subcommand that takes only `--config` (the one loader of the CLI and the
/// processes: file or defaults, validated, warnings logged).
fn load_config(config: Option<PathBuf>) -> Result<ValidConfig> {
    ConfigArgs {
        config,
        ..ConfigArgs::default()
    }
    .load()
}

/// The executable's `main`: a role when started under a role's name (or as `fuzzyloop plant|
/// controller|logger`), otherwise the CLI. Exit status: 0, 2 for a bad configuration, 1 for any
/// other error, and per command as its `--help` says (`run`, `replay`).
pub fn main() -> std::process::ExitCode {
    let args: Vec<OsString> = std::env::args_os().collect();
    // Multi-call: started under a role's name, be that role (its own command line).
    let called_as = args
        .first()
        .map(Path::new)
        .and_then(Path::file_name)
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    if let Some((_, role_main)) = fuzzyloop_services::ROLES
        .iter()
        .find(|(name, _)| *name == called_as)
    {
        return role_main(args);
    }
    use fuzzyloop_services::{controller, logger, plant};
    let (program, role_main, role_args): (&str, fuzzyloop_services::RoleMain, _) =
        match Cli::parse_from(args).command {
            Command::Plant { args } => ("fuzzyloop plant", plant::main, args),
            Command::Controller { args } => ("fuzzyloop controller", controller::main, args),
            Command::Logger { args } => ("fuzzyloop logger", logger::main, args),
            command => {
                // `fuzzyloop … | head` ends quietly as other tools do, instead of a panic on
                // the closed pipe. The roles keep ignoring SIGPIPE (they write files).
                // Stays libc (issue 26): no crate sets a disposition safely (rustix's
                // runtime::sigaction and nix's signal are unsafe too; std's
                // `unix_sigpipe` attribute is unstable).
                // SAFETY: setting a signal's disposition to its default at start-up.
                unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
                // Config warnings are logged as the processes log them (stderr).
                service::init_tracing();
                // As the processes: a bad config exits 2, any other error 1.
                return service::exit_with(real_main(command));
            }
        };
    // The role's own parser sees `fuzzyloop plant` as its program name (usage lines).
    role_main(
        std::iter::once(OsString::from(program))
            .chain(role_args)
            .collect(),
    )
}

fn real_main(command: Command) -> Result<()> {
    match command {
        Command::Sim {
            config,
            controller,
            out,
            no_plots,
            clean,
        } => {
            let cfg = load_config(config)?;
            let controller = controller.unwrap_or_else(|| default_sim_laws(cfg.controller.law));
            let laws: &[LawKind] = &controller.laws;
            let out = match out {
                Some(out) => {
                    let policy = if clean {
                        outdir::NonEmpty::Clean { owned: &sim::owns }
                    } else {
                        outdir::NonEmpty::Refuse {
                            option: "--clean (removes only the files sim writes), or leave out --out (a new folder under sim-out/)",
                        }
                    };
                    for p in outdir::prepare(&out, "sim", policy)? {
                        println!("removed {}", p.display());
                    }
                    out
                }
                None => {
                    let stamp = outdir::utc_stamp(std::time::SystemTime::now());
                    outdir::new_in(
                        Path::new("sim-out"),
                        &format!("{stamp}-{}", controller.name),
                    )?
                }
            };
            sim::run(&cfg, laws, &out, !no_plots).context("sim failed")
        }
        Command::Run {
            config,
            out,
            controller,
            plant,
            peer_timeout,
            require_rt,
            no_plots,
            quiet,
            json,
            max_misses,
            max_safe_state_entries,
            max_rms,
            max_response_p99,
            max_lost_samples,
            max_plant_faults,
            live,
        } => {
            let law = controller.and_then(|c| match c {
                RunLaw::Law(law) => Some(law),
                RunLaw::External => None,
            });
            let external = match (controller, plant) {
                (Some(RunLaw::External), _) => Some(external::External::Controller),
                (_, Some(RunPlant::External)) => Some(external::External::Plant),
                _ => None,
            };
            let mut cfg = config.load()?;
            if external == Some(external::External::Controller) {
                // The plant waits this long for its controller (rt.connect_timeout).
                cfg = cfg.modified(|c| c.rt.connect_timeout = peer_timeout)?.0;
            }
            if let Some(law) = law.filter(|l| *l != cfg.controller.law) {
                // The warnings depend on the law (the robust law's gain limit).
                let (changed, warnings) = cfg.modified(|c| c.controller.law = law)?;
                for w in warnings {
                    tracing::warn!("{w}");
                }
                cfg = changed;
            }
            let live_view = live
                .map(|port| live::spawn_beside_run(&config, port, quiet || json))
                .transpose()?;
            let result = run::run(run::RunOptions {
                config: cfg,
                out,
                require_rt,
                plots: !no_plots,
                // The JSON on stdout is for a program: no progress bar beside it.
                quiet: quiet || json,
                report: true,
                json,
                thresholds: report::Thresholds {
                    max_misses,
                    max_safe_state_entries,
                    max_rms,
                    // The report's thresholds are in seconds (report.json).
                    max_response_p99: max_response_p99.map(fuzzyloop_config::to_seconds),
                    max_lost_samples,
                    max_plant_faults,
                },
                external,
                peer_timeout,
            });
            if let Some(v) = live_view {
                v.stop();
            }
            result.map(|_| ())
        }
        Command::Replay {
            run_dir,
            controller,
            set,
            no_misses,
            sweep,
            out,
            no_plots,
        } => replay::run(replay::ReplayOptions {
            run_dir,
            controller,
            set,
            no_misses,
            sweep,
            out,
            plots: !no_plots,
        }),
        Command::Compare {
            run_a,
            run_b,
            out,
            no_plots,
        } => replay::compare(&run_a, &run_b, out, !no_plots),
        Command::Bench {
            which:
                BenchKind::Jitter {
                    config,
                    duration,
                    period,
                    rounds,
                    load,
                    cpu_dma_latency,
                    wait,
                    out,
                    append,
                },
        } => {
            let cfg = load_config(config)?;
            if rounds == 0 {
                anyhow::bail!("--rounds must be >= 1");
            }
            let out = prepare_bench_out(out, "bench jitter", append)?;
            bench::jitter(bench::JitterOptions {
                config: cfg,
                duration,
                period,
                rounds,
                load,
                out,
                cpu_dma_latency,
                waits: wait.into_iter().map(Into::into).collect(),
            })
            .map(|_| ())
        }
        Command::Bench {
            which:
                BenchKind::Ipc {
                    iterations,
                    cpu_dma_latency,
                    iceoryx2_bench_dir,
                    out,
                    append,
                },
        } => {
            if iterations == 0 {
                anyhow::bail!("--iterations must be >= 1");
            }
            let out = prepare_bench_out(out, "bench ipc", append)?;
            bench_ipc::run(
                iterations,
                &cpu_dma_latency,
                iceoryx2_bench_dir.as_deref(),
                out,
            )
            .map(|_| ())
        }
        Command::Bench {
            which:
                BenchKind::Controllers {
                    config,
                    duration,
                    rounds,
                    controllers,
                    out,
                    append,
                },
        } => {
            let cfg = load_config(config)?;
            if rounds == 0 {
                anyhow::bail!("--rounds must be >= 1");
            }
            let out = prepare_bench_out(out, "bench controllers", append)?;
            bench_controllers::controllers(bench_controllers::ControllersOptions {
                config: cfg,
                duration,
                rounds,
                contenders: controllers,
                out,
            })
            .map(|_| ())
        }
        Command::Bench {
            which:
                BenchKind::Multihost {
                    config,
                    duration,
                    delays,
                    loss,
                    ping,
                    rounds,
                    break_misses,
                    break_resolution,
                    break_max,
                    no_break_search,
                    delay_via,
                    netns_pair,
                    out,
                    append,
                },
        } => {
            let cfg = load_config(config)?;
            let out = prepare_bench_out(out, "bench multihost", append)?;
            bench_multihost::multihost(bench_multihost::MultihostOptions {
                config: cfg,
                duration,
                delays,
                losses: loss,
                ping,
                rounds,
                break_misses_pct: break_misses,
                break_resolution: (!no_break_search).then_some(break_resolution),
                break_max,
                netns_pair,
                delay_via,
                out,
            })
            .map(|_| ())
        }
        Command::Bench {
            which:
                BenchKind::IpcPeer {
                    instance,
                    mode,
                    iterations,
                    cpu,
                    priority,
                },
        } => bench_ipc::peer(&instance, mode, iterations, cpu, priority),
        Command::InstallUnits {
            prefix,
            unit_dir,
            config_dir,
            instance,
            no_user,
        } => deploy::install(&deploy::InstallOptions {
            prefix,
            unit_dir,
            config_dir,
            instance,
            create_user: !no_user,
        }),
        Command::Status {
            list: true,
            json,
            ipc_root,
            ..
        } => deploy::list(json, ipc_root.as_deref()),
        Command::Status {
            instance,
            json,
            timeout,
            watch,
            interval,
            list: false,
            ipc_root,
        } => deploy::status(
            &instance,
            json,
            timeout,
            watch.then_some(interval),
            ipc_root.as_deref(),
        ),
        Command::Interop { instance, config } => {
            let cfg = load_config(config)?;
            println!(
                "{}",
                serde_json::to_string_pretty(&interop::contract_json(&cfg, &instance)?)?
            );
            Ok(())
        }
        Command::Live {
            config,
            port,
            bind,
            token,
            allow_origin,
            max_clients,
        } => {
            let duration = config.duration;
            // --duration is how long the view runs, not the loop's length.
            let cfg = ConfigArgs {
                duration: None,
                ..config
            }
            .load()?;
            live::live(live::LiveOptions {
                config: cfg,
                port,
                bind,
                duration,
                token,
                allow_origins: allow_origin,
                max_clients,
            })
        }
        Command::Completions { shell } => {
            let mut cmd = <Cli as clap::CommandFactory>::command();
            clap_complete::generate(shell, &mut cmd, "fuzzyloop", &mut std::io::stdout());
            Ok(())
        }
        Command::Man { out } => man(out),
        Command::Config {
            action: ConfigAction::Print { config, explain },
        } => {
            let cfg = load_config(config)?;
            let text = cfg.to_toml_string();
            if explain {
                print!("{}", fuzzyloop_config::reference::explain(&text));
            } else {
                print!("{text}");
            }
            Ok(())
        }
        Command::Config {
            action: ConfigAction::Keys { prefix, markdown },
        } => {
            use fuzzyloop_config::reference;
            let keys = reference::keys_under(prefix.as_deref().unwrap_or(""));
            if keys.is_empty() {
                // A usage error (exit 2), naming what exists.
                let tables: Vec<String> = reference::keys()
                    .into_iter()
                    .filter(|k| k.is_table() && !k.key.contains('.'))
                    .map(|k| k.key)
                    .collect();
                return Err(fuzzyloop_services::common::ExitStatusError {
                    code: 2,
                    message: format!(
                        "no key is called or starts with `{}`; the tables are {}",
                        prefix.unwrap_or_default(),
                        tables.join(", ")
                    ),
                }
                .into());
            }
            if markdown {
                print!("{}", reference::markdown(&keys));
            } else {
                print!("{}", reference::text(&keys));
            }
            Ok(())
        }
        Command::Config {
            action: ConfigAction::Check { config },
        } => {
            let cfg = load_config(Some(config.clone()))?;
            // The file's rules hold anywhere; what depends on this machine is checked here
            // (the run would say it only once started).
            let machine = machine_warnings(&cfg);
            for w in &machine {
                eprintln!("warning: {w}");
            }
            if machine.is_empty() {
                println!("{}: valid", config.display());
            } else {
                println!(
                    "{}: valid, but {} warning(s) for this machine (above)",
                    config.display(),
                    machine.len()
                );
            }
            Ok(())
        }
        Command::Bridge { args } => exec_bridge(args),
        Command::Plant { .. } | Command::Controller { .. } | Command::Logger { .. } => {
            unreachable!("roles are dispatched in main")
        }
    }
}
