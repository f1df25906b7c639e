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
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{log_header_with, write_log_row, LogRow, MeasuredColumns};
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_samples::{CommandSample, StateSample, STATE_FLAG_VELOCITY_NOT_SENT};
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
    fn run_n<const N: usize>(&self, cfg: &ValidConfig) -> Result<()> {
        run_n::<N>(self, cfg)
    }
}

/// Loss accounting of one stream by sequence numbers, bound to one sender.
#[derive(Default, Debug)]
struct Stream {
    received: u64,
    lost: u64,
    /// The next seq expected; None before the first sample (a logger that starts late has not
    /// lost what was published before it: `first` says where it began).
    next: Option<u64>,
    first: Option<u64>,
    out_of_order: u64,
    restarts: u64,
    sender: Option<fuzzyloop_ipc::SenderId>,
}

impl Stream {
    /// Account sample number `seq` of `sender`'s own count; false if it is at or before one
    /// already seen (a replay or a duplicate: not to be logged). A new sender (the stream
    /// admits one publisher at a time, so the old one is gone: a restarted peer) starts a new
    /// count.
    fn see(&mut self, seq: u64, sender: fuzzyloop_ipc::SenderId) -> bool {
        self.received += 1;
        if self.sender.is_some_and(|s| s != sender) {
            self.restarts += 1;
            self.next = None;
        }
        self.sender = Some(sender);
        match self.next {
            None => {
                self.first.get_or_insert(seq);
                self.next = Some(seq.saturating_add(1));
                true
            }
            Some(next) if seq >= next => {
                self.lost += seq - next;
                self.next = Some(seq.saturating_add(1));
                true
            }
            Some(_) => {
                self.out_of_order += 1;
                false
            }
        }
    }
}

/// The row of period `s.header.seq`, as the CSV and the MCAP write it.
fn log_row<const N: usize>(
    period: f64,
    measured: bool,
    s: &StateSample<N>,
    c: Option<&CommandSample<N>>,
) -> LogRow<N> {
    // No command for this state (missed or lost): the controller columns stay empty.
    let mut r = LogRow::from_samples(period, s, c).with_timing(s, c);
    // The columns follow the header written at the start, whatever a sample claims.
    r.measured = measured.then(|| MeasuredColumns {
        q: s.position,
        qdot: (s.flags & STATE_FLAG_VELOCITY_NOT_SENT == 0).then_some(s.velocity),
    });
    r
}

fn write_row<const N: usize>(
    w: &mut impl Write,
    row: &mut Vec<u8>,
    r: &LogRow<N>,
) -> std::io::Result<()> {
    // The row is formatted whole and handed over in one write_all, so the BufWriter's flushes
    // fall on row boundaries: a logger killed at any instant leaves whole rows on disk (up to
    // a write(2) cut by the kill itself, which the supervisor repairs: `repair_log`).
    row.clear();
    write_log_row(row, r)?;
    w.write_all(row)
}

/// Cut a log left by a logger that died back to its last complete row; returns the number
/// of complete data rows. For the supervisor, after the logger's death. Its MCAP, if there
/// is one, is cut back to its last whole record (`crate::mcap_log::repair_mcap`).
pub fn repair_log(path: &std::path::Path) -> std::io::Result<u64> {
    // Not through a symlink (the repair truncates: never a link's target), regular only.
    let (f, _) = fuzzyloop_engine::safe_file::open_regular(path, true)?;
    let mcap = crate::mcap_log::mcap_path(path);
    if mcap.exists() {
        crate::mcap_log::repair_mcap(&mcap)?;
    }
    crate::segments::truncate_to_last_row(&f)
}

/// The summary name of the logger writing `log`: `logger` for log.csv, `logger-<i>` for
/// log-<i>.csv (each logger of a run, first or restarted, keeps its own).
pub fn summary_name(log: &std::path::Path) -> String {
    log.file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.strip_prefix("log"))
        .map(|rest| format!("logger{rest}"))
        .unwrap_or_else(|| "logger".into())
}

fn run_n<const N: usize>(cli: &Cli, cfg: &ValidConfig) -> Result<()> {
    let run_dir = cli.common.run_dir();
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create run directory {}", run_dir.display()))?;
    let term = service::termination_flag()?;
    let instance = Instance::new(&cfg.ipc.instance)?;
    let node = instance.node(Role::Logger)?;
    let ports = instance.logger_ports::<N>(&node, cfg.ipc.logger_buffer)?;

    // The measured columns exist when the plant's sensor model is on (the same config).
    let measured = cfg.plant.sensor_params()?.is_active();
    // Numbered segments, never overwritten, rotated by logging.rotate_size / rotate_interval
    // (crate::segments): a restarted logger starts a new segment after the last one.
    let mut w = SegmentWriter::open(
        &run_dir,
        &log_header_with::<N>(true, measured),
        Rotation::from_config(&cfg.logging),
    )?;
    // logging.format = "both": an MCAP of the same rows beside each segment (crate::mcap_log).
    if cfg.logging.log_format()?.mcap() {
        w = w.with_mcap(instance.name(), N)?;
    }
    let log_path = w.path().to_path_buf();
    let notify = service::SdNotify::from_env();
    service::mark_ready(&run_dir, "logger", &notify)?;
    let mut watchdog = service::WatchdogFeeder::new(&notify);
    tracing::info!(
        "logger of instance {:?} writing {}",
        instance.name(),
        log_path.display()
    );

    // The rows' t = k·Ts in f64 seconds.
    let period = cfg.timing.period.as_secs_f64();
    let mut states = Stream::default();
    let mut commands = Stream::default();
    let mut pending_states: BTreeMap<u64, StateSample<N>> = BTreeMap::new();
    let mut pending_cmds: BTreeMap<u64, CommandSample<N>> = BTreeMap::new();
    let mut rows_without_command = 0u64;
    let mut seen_plant = false;
    let mut idle_since = std::time::Instant::now();
    let mut write_error: Option<String> = None;
    let mut refused_header = 0u64;
    let mut refused_commands = 0u64;
    let mut row_buf: Vec<u8> = Vec::with_capacity(1024);
    let mut last_state_seq: Option<u64> = None;
    let mut plant_lost: Option<String> = None;
    let mut plant_ended = false;
    let mut last_liveness_check = std::time::Instant::now();

    let mut fresh_cmds: Vec<(CommandSample<N>, fuzzyloop_ipc::SenderId)> =
        Vec::with_capacity(cfg.ipc.logger_buffer.max(16));
    'main: loop {
        let mut got = false;
        // Commands first, then states: a command's state was published before the command, so
        // every command read here finds its state in the drain below.
        fresh_cmds.clear();
        while let Some(c) = ports.try_receive_command()? {
            fresh_cmds.push(c);
        }
        while let Some((s, from)) = ports.try_receive_state()? {
            // Another layout's sample is never logged as ours (counted).
            if s.header.check::<N>().is_err() {
                refused_header += 1;
                continue;
            }
            if states.sender.is_some_and(|b| b != from) {
                // A new plant (the stream's one publisher changed): this log is of the old
                // run. Its states never join the old run's rows.
                plant_lost = Some(format!(
                    "a new plant started on instance {:?} while this logger recorded the previous one; exiting so that a fresh logger records the new run in its own file",
                    instance.name()
                ));
                break;
            }
            // Only the next periods are logged: a replayed or duplicated seq is refused.
            if !states.see(s.header.seq, from) {
                continue;
            }
            last_state_seq = Some(s.header.seq);
            plant_ended = s.flags & fuzzyloop_samples::STATE_FLAG_END_OF_RUN != 0;
            pending_states.insert(s.header.seq, s);
            got = true;
        }
        for &(c, from) in &fresh_cmds {
            if c.header.check::<N>().is_err() {
                refused_header += 1;
                continue;
            }
            // A command answers a state it has seen: it quotes that state's publication time,
            // which no one can know before the state is out. So none for a period no state has
            // reached, none that quotes another state, and one per period.
            // Counted by its publish_index first: a command refused below is received, not lost.
            commands.see(c.publish_index, from);
            let answers = pending_states
                .get(&c.header.seq)
                .is_some_and(|s| s.header.t_publish_ns == c.t_state_publish_ns);
            if !answers || pending_cmds.contains_key(&c.header.seq) {
                refused_commands += 1;
                continue;
            }
            // No NaN into the log from a peer (an external law's diagnostics become 0).
            let Ok(c) = c.for_log() else {
                refused_commands += 1;
                continue;
            };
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
        let silent = idle_since.elapsed().as_secs_f64();
        if seen_plant
            && !got
            && !plant_ended
            && idle_since.elapsed() > cfg.ipc.peer_timeout
            && last_liveness_check.elapsed() > cfg.ipc.peer_timeout
        {
            // Silence: did the plant die? (A SIGKILL leaves its ports registered, so the
            // publisher count alone never drops.)
            last_liveness_check = std::time::Instant::now();
            // Dead, or already cleaned up by a peer (gone without its END_OF_RUN state).
            let peer = instance.peer(&node, Role::Plant);
            if peer != fuzzyloop_ipc::Peer::Alive {
                plant_lost = Some(format!(
                    "the plant of instance {:?} died (no state for {silent:.1} s and {})",
                    instance.name(),
                    if peer == fuzzyloop_ipc::Peer::Dead {
                        "iceoryx2 reports its process dead"
                    } else {
                        "its node is gone without an end-of-run state"
                    }
                ));
            }
        }
        let finish = term.requested()
            || plant_lost.is_some()
            || (seen_plant && !got && plant_ended && silent > cli.peer_grace);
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
            let r = log_row(period, measured, &s, cmd.as_ref());
            if let Err(e) = w
                .row(|w| write_row(w, &mut row_buf, &r))
                .and_then(|()| w.mcap_row(&r))
            {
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
        mcap_segments: closed
            .mcap_segments
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
        mcap_rows: closed.mcap_rows,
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
        refused_stale_states: states.out_of_order,
        refused_commands,
        first_state_seq: states.first,
        last_state_seq,
        error: write_error.clone(),
    };
    // On a full disk the summary may not fit either: say so, but report the log error first.
    let path = match summary::write(&run_dir, &summary_name(&log_path), &summary) {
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
    if let Some(e) = plant_lost {
        anyhow::bail!("{e}; the log is complete up to the plant's last state");
    }
    Ok(())
}
