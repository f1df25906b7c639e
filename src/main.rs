//! `fuzzyloop`: the command-line front end. `sim` runs the paper's simulation offline;
//! `config print` shows the effective configuration.

mod plot;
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
    /// Configuration tools.
    Config {
        #[command(subcommand)]
        action: ConfigAction,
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
