//! `fuzzyloop`: the command-line front end. `sim` runs the paper's simulation offline;
//! `config print` shows the effective configuration.

mod bench;
mod bench_ipc;
mod deploy;
mod plot;
mod run;
mod sim;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use fuzzyloop_config::{Config, LawKind};
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "fuzzyloop",
    version,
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
    Run {
        /// Run configuration (TOML); built-in paper defaults when absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run length (overrides timing.duration), e.g. 10s.
        #[arg(long, value_parser = fuzzyloop::service::parse_duration)]
        duration: Option<f64>,
        /// Parent directory of run directories.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        /// Instance name (overrides ipc.instance).
        #[arg(long)]
        instance: Option<String>,
        /// Law (overrides controller.law).
        #[arg(long, value_enum)]
        controller: Option<ControllerChoice>,
        /// Fail instead of running best effort when RT settings are refused.
        #[arg(long)]
        require_rt: bool,
        /// Skip the PNG plots.
        #[arg(long)]
        no_plots: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Benchmarks: loop jitter vs cyclictest, IPC latency.
    Bench {
        #[command(subcommand)]
        which: BenchKind,
    },
    /// Install the binaries, the systemd units and a default config.
    InstallUnits {
        /// Binaries go to PREFIX/bin.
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
        #[arg(long, default_value = "2s", value_parser = fuzzyloop::service::parse_duration)]
        timeout: f64,
    },
    /// Configuration tools.
    Config {
        #[command(subcommand)]
        action: ConfigAction,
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
        #[arg(long, default_value = "60s", value_parser = fuzzyloop::service::parse_duration)]
        duration: f64,
        /// Loop period (1ms, 100us, ...).
        #[arg(long, default_value = "1ms", value_parser = fuzzyloop::service::parse_duration)]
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

/// Load a config (or the defaults), printing warnings to stderr.
pub fn load_config(path: Option<&Path>) -> Result<Config> {
    let Some(path) = path else {
        return Ok(Config::default());
    };
    let (cfg, warnings) = Config::load(path)?;
    for w in warnings {
        eprintln!("warning: {w}");
    }
    Ok(cfg)
}

fn main() -> std::process::ExitCode {
    match real_main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn real_main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Sim {
            config,
            controller,
            out,
            no_plots,
        } => {
            let cfg = load_config(config.as_deref())?;
            let laws: &[LawKind] = match controller {
                ControllerChoice::Robust => &[LawKind::Robust],
                ControllerChoice::Baseline => &[LawKind::Baseline],
                ControllerChoice::Both => &[LawKind::Baseline, LawKind::Robust],
            };
            sim::run(&cfg, laws, &out, !no_plots).context("sim failed")
        }
        Command::Run {
            config,
            duration,
            out,
            instance,
            controller,
            require_rt,
            no_plots,
            quiet,
        } => {
            let mut cfg = load_config(config.as_deref())?;
            if let Some(d) = duration {
                cfg.timing.duration = d;
            }
            if let Some(i) = instance {
                cfg.ipc.instance = i;
            }
            match controller {
                Some(ControllerChoice::Robust) => cfg.controller.law = LawKind::Robust,
                Some(ControllerChoice::Baseline) => cfg.controller.law = LawKind::Baseline,
                Some(ControllerChoice::Both) => {
                    anyhow::bail!("run takes one law: --controller robust or baseline")
                }
                None => {}
            }
            cfg.validate()?;
            run::run(run::RunOptions {
                config: cfg,
                out,
                require_rt,
                plots: !no_plots,
                quiet,
                report: true,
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
            let cfg = load_config(config.as_deref())?;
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
            let cfg = load_config(config.as_deref())?;
            print!("{}", cfg.to_toml_string());
            Ok(())
        }
        Command::Config {
            action: ConfigAction::Check { config },
        } => {
            load_config(Some(&config))?;
            println!("{}: valid", config.display());
            Ok(())
        }
    }
}
