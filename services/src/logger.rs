//! fuzzyloop-logger: records every state and command sample of an instance to
//! `<run-dir>/log.csv` (header + one row per period, joined by sequence number) and counts
//! what it lost by sequence gaps. Normal priority, never in the loop's way: the publishers
//! overwrite its oldest samples rather than wait for it. Flushes, fsyncs and exits cleanly on
//! SIGTERM/SIGINT or when the plant is gone.

use crate::common::{self as service, ServiceArgs};
use crate::segments::{Rotation, SegmentWriter};
use crate::summary::{self, LoggerSummary};
use anyhow::{Context, Result};
use clap::Parser;
use fuzzyloop_config::Config;
use fuzzyloop_engine::{log_header, write_log_row, LogRow};
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_samples::{CommandSample, StateSample};
use std::collections::BTreeMap;
use std::io::Write;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "fuzzyloop-logger",
    version = fuzzyloop_ipc::BUILD_ID,
    about = "Records every state and command sample of a fuzzyloop instance"
)]
struct Cli {
    #[command(flatten)]
    common: ServiceArgs,
    /// Exit this long after the plant is gone and everything was drained (s).
    #[arg(long, default_value_t = 0.5)]
    peer_grace: f64,
}

/// The `fuzzyloop-logger` process: `args` is its command line, program name first.
pub fn main(args: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    service::role_main::<Cli>(args)
}

impl service::RoleMain for Cli {
    const NAME: &'static str = "fuzzyloop-logger";
    fn service_args(&self) -> &ServiceArgs {
        &self.common
    }
    fn run_n<const N: usize>(&self, cfg: &Config) -> Result<()> {
        run_n::<N>(self, cfg)
    }
}

/// Loss accounting of one stream by sequence numbers.
#[derive(Default, Debug)]
struct Stream {
    received: u64,
    lost: u64,
    next: u64,
    out_of_order: u64,
    restarts: u64,
}

impl Stream {
    /// Account sample number `seq` of the sender's own count.
    fn see(&mut self, seq: u64) {
        self.received += 1;
        if seq == 0 && self.next > 0 {
            // The sender restarted (e.g. systemd restarted the controller): a new count.
            self.restarts += 1;
            self.next = 1;
        } else if seq >= self.next {
            self.lost += seq - self.next;
            self.next = seq + 1;
        } else {
            self.out_of_order += 1;
        }
    }
}

fn write_row<const N: usize>(
    w: &mut impl Write,
    period: f64,
    s: &StateSample<N>,
    c: Option<&CommandSample<N>>,
) -> std::io::Result<()> {
    // No command for this state (missed or lost): the controller columns stay empty.
    write_log_row(w, &LogRow::from_samples(period, s, c).with_timing(s, c))
}

fn run_n<const N: usize>(cli: &Cli, cfg: &Config) -> Result<()> {
    let run_dir = cli.common.run_dir();
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create run directory {}", run_dir.display()))?;
    let term = service::termination_flag()?;
    let instance = Instance::new(&cfg.ipc.instance)?;
    let node = instance.node(Role::Logger)?;
    let ports = instance.logger_ports::<N>(&node, cfg.ipc.logger_buffer)?;

    // Numbered segments, never overwritten, rotated by logging.rotate_size / rotate_interval
    // (crate::segments): a restarted logger starts a new segment after the last one.
    let mut w = SegmentWriter::open(
        &run_dir,
        &log_header::<N>(true),
        Rotation::from_config(&cfg.logging),
    )?;
    let log_path = w.path().to_path_buf();
    let notify = service::SdNotify::from_env();
    service::mark_ready(&run_dir, "logger", &notify)?;
    let mut watchdog = service::WatchdogFeeder::new(&notify);
    tracing::info!(
        "logger of instance {:?} writing {}",
        instance.name(),
        log_path.display()
    );

    let period = cfg.timing.period;
    let mut states = Stream::default();
    let mut commands = Stream::default();
    let mut pending_states: BTreeMap<u64, StateSample<N>> = BTreeMap::new();
    let mut pending_cmds: BTreeMap<u64, CommandSample<N>> = BTreeMap::new();
    let mut rows_without_command = 0u64;
    let mut seen_plant = false;
    let mut idle_since = std::time::Instant::now();
    let mut write_error: Option<String> = None;
    let mut refused_header = 0u64;

    'main: loop {
        let mut got = false;
        while let Some(s) = ports.try_receive_state()? {
            // Another layout's sample is never logged as ours (counted).
            if s.header.check::<N>().is_err() {
                refused_header += 1;
                continue;
            }
            states.see(s.header.seq);
            pending_states.insert(s.header.seq, s);
            got = true;
        }
        while let Some(c) = ports.try_receive_command()? {
            if c.header.check::<N>().is_err() {
                refused_header += 1;
                continue;
            }
            commands.see(c.publish_index);
            pending_cmds.insert(c.header.seq, c);
            got = true;
        }
        // Rows are complete when their command is in, or when the state is old enough that
        // its command can no longer come (the loop is 1 period deep; 100 periods of slack).
        let newest = pending_states.keys().next_back().copied().unwrap_or(0);
        if got {
            seen_plant = true;
            idle_since = std::time::Instant::now();
        }
        // Stop on SIGTERM/SIGINT, or once the plant is gone and everything was drained;
        // either way every pending state is written first.
        let finish = service::terminated(&term)
            || (seen_plant
                && !got
                && ports.state_publishers() == 0
                && idle_since.elapsed().as_secs_f64() > cli.peer_grace);
        while let Some((&k, _)) = pending_states.iter().next() {
            let cmd = pending_cmds.remove(&k);
            if cmd.is_none() && !finish && k.saturating_add(100) > newest {
                break;
            }
            let s = pending_states
                .remove(&k)
                .unwrap_or_else(|| unreachable!("key just seen"));
            if cmd.is_none() {
                rows_without_command += 1;
            }
            if let Err(e) = w.row(|w| write_row(w, period, &s, cmd.as_ref())) {
                write_error = Some(format!(
                    "writing {} failed at period {k}: {e}",
                    w.path().display()
                ));
                break 'main;
            }
        }
        // Commands whose state was lost can never be joined.
        if let Some(&oldest) = pending_states.keys().next() {
            pending_cmds.retain(|&k, _| k >= oldest);
        }
        if finish {
            break;
        }
        watchdog.feed(fuzzyloop_rt::now_ns());
        std::thread::sleep(Duration::from_millis(2));
    }
    // Flush and fsync; after a write error the segment is cut back to its last whole row.
    let closed = w.close(write_error.is_some());
    let rows = closed.rows;
    if let Some(e) = closed.error {
        write_error = Some(match write_error {
            Some(w) => format!("{w}; {e}"),
            None => e,
        });
    }
    let summary = LoggerSummary {
        role: "logger".into(),
        instance: instance.name().into(),
        build: fuzzyloop_ipc::build_id().into(),
        dof: N,
        log: log_path.display().to_string(),
        segments: closed
            .segments
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
        rows,
        rows_without_command,
        states_received: states.received,
        states_lost: states.lost,
        states_out_of_order: states.out_of_order,
        commands_received: commands.received,
        commands_lost: commands.lost,
        controller_restarts: commands.restarts,
        commands_unjoined: pending_cmds.len() as u64,
        refused_header,
        error: write_error.clone(),
    };
    // On a full disk the summary may not fit either: say so, but report the log error first.
    let path = match summary::write(&run_dir, "logger", &summary) {
        Ok(p) => p.display().to_string(),
        Err(e) if write_error.is_some() => format!("summary not written: {e:#}"),
        Err(e) => return Err(e.context("writing logger summary")),
    };
    eprintln!(
        "logger: {rows} rows to {}; states received {} lost {}, commands received {} lost {} ({path})",
        log_path.display(),
        states.received,
        states.lost,
        commands.received,
        commands.lost,
    );
    if let Some(e) = write_error {
        anyhow::bail!(
            "{e}; the log is complete up to the last full row; free disk space and rerun"
        );
    }
    Ok(())
}
