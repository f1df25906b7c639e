//! `fuzzyloop`: the command-line front end, and the one executable of all three processes.
//! Started as `fuzzyloop-plant`, `fuzzyloop-controller` or `fuzzyloop-logger` (argv[0], as
//! `fuzzyloop run` and the systemd units do), it runs that role; `fuzzyloop plant|controller|
//! logger [ARGS]` does the same for a human. Otherwise: `run` supervises the three processes,
//! `sim` runs the paper's simulation offline, `config print` shows the effective configuration.

mod bench;
mod bench_ipc;
mod deploy;
mod plot;
mod report;
mod run;
mod sim;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_services::common::{self as service, parse_duration, ConfigArgs};
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// Counts system-allocator calls and serves the loop's small allocations from a pre-faulted
/// pool while a real-time loop has armed it; otherwise it delegates to `System`, so the CLI's
/// own commands are unaffected.
#[global_allocator]
static ALLOC: fuzzyloop_rt::CountingAllocator = fuzzyloop_rt::CountingAllocator;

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

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum ControllerChoice {
    Robust,
    Baseline,
    Both,
}

/// The law of a supervised run (one per run).
#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum RunLaw {
    Robust,
    Baseline,
}

#[derive(Subcommand)]
enum Command {
    /// Offline simulation of paper.md §5: CSV, PNG plots (Figs 1-4) and a summary.
    Sim {
        /// Run configuration (TOML); built-in paper defaults when absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Which law(s) to run.
        #[arg(long, value_enum, default_value = "both")]
        controller: ControllerChoice,
        /// Output directory.
        #[arg(long, default_value = "sim-out")]
        out: PathBuf,
        /// Skip the PNG plots.
        #[arg(long)]
        no_plots: bool,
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
        /// Parent directory of run directories.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        /// Law (overrides controller.law).
        #[arg(long, value_enum)]
        controller: Option<RunLaw>,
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
        /// Fail (exit 3) when the controller response p99 exceeds DUR (e.g. 500us).
        #[arg(long, value_name = "DUR", value_parser = parse_duration)]
        max_response_p99: Option<f64>,
        /// Fail (exit 3) when the logger lost more than N samples (states + commands).
        #[arg(long, value_name = "N")]
        max_lost_samples: Option<u64>,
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
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// How long to wait for a status sample.
        #[arg(long, default_value = "2s", value_parser = parse_duration)]
        timeout: f64,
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
        duration: f64,
        /// Loop period (1ms, 100us, ...).
        #[arg(long, default_value = "1ms", value_parser = parse_duration)]
        period: f64,
        /// Rounds of (loop, cyclictest).
        #[arg(long, default_value_t = 3)]
        rounds: u32,
        /// Background load on both cores during both halves (stress-ng).
        #[arg(long, value_enum, default_value = "none")]
        load: bench::Load,
        /// Where the JSON, Markdown and PNG go.
        #[arg(long, default_value = "docs/results")]
        out: PathBuf,
    },
    /// One-way and round-trip latency over iceoryx2 between two processes (busy-wait, event)
    /// and between two threads (floor).
    Ipc {
        /// Round trips per case.
        #[arg(long, default_value_t = 20000)]
        iterations: u64,
        /// Where the JSON and Markdown go.
        #[arg(long, default_value = "docs/results")]
        out: PathBuf,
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
    },
}

#[derive(Subcommand)]
enum ConfigAction {
    /// Print the effective configuration as TOML (feeding it back gives the same run).
    Print {
        /// Run configuration (TOML); built-in paper defaults when absent.
        #[arg(long)]
        config: Option<PathBuf>,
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
message names it and the measured value); 130 / 143 when SIGINT / SIGTERM ended the run (the \
report of what ran is printed and written first); 1 for anything else (a process failed).";

/// A threshold given as a plain number that must be >= 0.
fn parse_non_negative(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a number >= 0")),
    }
}

/// The config of a subcommand that takes only `--config` (the one loader of the CLI and the
/// processes: file or defaults, validated, warnings logged).
fn load_config(config: Option<PathBuf>) -> Result<Config> {
    ConfigArgs {
        config,
        ..ConfigArgs::default()
    }
    .load()
}

fn main() -> std::process::ExitCode {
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
        } => {
            let cfg = load_config(config)?;
            let laws: &[LawKind] = match controller {
                ControllerChoice::Robust => &[LawKind::Robust],
                ControllerChoice::Baseline => &[LawKind::Baseline],
                ControllerChoice::Both => &[LawKind::Baseline, LawKind::Robust],
            };
            sim::run(&cfg, laws, &out, !no_plots).context("sim failed")
        }
        Command::Run {
            config,
            out,
            controller,
            require_rt,
            no_plots,
            quiet,
            json,
            max_misses,
            max_safe_state_entries,
            max_rms,
            max_response_p99,
            max_lost_samples,
        } => {
            let law = controller.map(|c| match c {
                RunLaw::Robust => LawKind::Robust,
                RunLaw::Baseline => LawKind::Baseline,
            });
            let mut cfg = config.load()?;
            if let Some(law) = law.filter(|l| *l != cfg.controller.law) {
                // The warnings depend on the law (the robust law's gain limit).
                cfg.controller.law = law;
                for w in cfg.validate()? {
                    tracing::warn!("{w}");
                }
            }
            run::run(run::RunOptions {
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
                    max_response_p99,
                    max_lost_samples,
                },
            })
            .map(|_| ())
        }
        Command::Bench {
            which:
                BenchKind::Jitter {
                    config,
                    duration,
                    period,
                    rounds,
                    load,
                    out,
                },
        } => {
            let cfg = load_config(config)?;
            if rounds == 0 {
                anyhow::bail!("--rounds must be >= 1");
            }
            bench::jitter(bench::JitterOptions {
                config: cfg,
                duration,
                period,
                rounds,
                load,
                out,
            })
            .map(|_| ())
        }
        Command::Bench {
            which: BenchKind::Ipc { iterations, out },
        } => {
            if iterations == 0 {
                anyhow::bail!("--iterations must be >= 1");
            }
            bench_ipc::run(iterations, out).map(|_| ())
        }
        Command::Bench {
            which:
                BenchKind::IpcPeer {
                    instance,
                    mode,
                    iterations,
                },
        } => bench_ipc::peer(&instance, mode, iterations),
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
            instance,
            json,
            timeout,
        } => deploy::status(&instance, json, std::time::Duration::from_secs_f64(timeout)),
        Command::Config {
            action: ConfigAction::Print { config },
        } => {
            let cfg = load_config(config)?;
            print!("{}", cfg.to_toml_string());
            Ok(())
        }
        Command::Config {
            action: ConfigAction::Check { config },
        } => {
            load_config(Some(config.clone()))?;
            println!("{}: valid", config.display());
            Ok(())
        }
        Command::Plant { .. } | Command::Controller { .. } | Command::Logger { .. } => {
            unreachable!("roles are dispatched in main")
        }
    }
}
