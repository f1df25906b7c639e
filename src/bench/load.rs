//! The background load of both halves of a round: a bounded stress-ng, ended on drop.

use anyhow::{bail, Context, Result};
use std::process::{Child, Command, Stdio};

/// Background load during both halves of a round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Load {
    None,
    Cpu,
    Mem,
    Io,
}

pub(super) fn have(cmd: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {cmd} >/dev/null 2>&1")])
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// A bounded stress-ng load, ended on drop.
pub(super) struct LoadGuard(Option<Child>);

impl Drop for LoadGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

pub(super) fn start_load(load: Load, seconds: f64) -> Result<LoadGuard> {
    if load == Load::None {
        return Ok(LoadGuard(None));
    }
    if !have("stress-ng") {
        bail!("--load needs stress-ng: apt-get install stress-ng");
    }
    let timeout = format!("{}s", seconds.ceil() as u64 + 5);
    let args: Vec<&str> = match load {
        Load::Cpu => vec!["--cpu", "2"],
        Load::Mem => vec!["--vm", "2", "--vm-bytes", "512M"],
        Load::Io => vec!["--hdd", "1", "--hdd-bytes", "256M", "--io", "1"],
        Load::None => unreachable!(),
    };
    let child = Command::new("stress-ng")
        .args(&args)
        .args(["--timeout", &timeout, "--quiet"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("cannot start stress-ng")?;
    Ok(LoadGuard(Some(child)))
}
