//! The log of a run, one row per period: the state sample x_k joined with command k by seq
//! (paper.md §5 step 4). One writer (the simulator and the logger) and one reader (`run`'s
//! report, plots, tests). Floats are written in Rust's shortest round-trip form, so reading
//! back is exact and a HIL log can be compared with the simulator's as text. The columns are
//! [`schema`]'s table.

use fuzzyloop_samples::{
    CommandSample, StateSample, STATE_FLAG_SENSOR_MODEL, STATE_FLAG_VELOCITY_NOT_SENT,
};
use std::io::Write;

/// The state half of a row (from the plant's sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateColumns<const N: usize> {
    /// q_k [rad]
    pub q: [f64; N],
    /// q̇_k [rad/s]
    pub qdot: [f64; N],
    /// F(x_k), eq. (5.4) [Nm]
    pub friction: [f64; N],
}

/// What the sensor sent (only with the sensor model on, `STATE_FLAG_SENSOR_MODEL`): the
/// controller saw these, the state columns are the emulator's truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredColumns<const N: usize> {
    /// Measured q_k [rad] (`q_meas`).
    pub q: [f64; N],
    /// Measured q̇_k [rad/s] (`qdot_meas`); None (empty) when the plant sends no velocity.
    pub qdot: Option<[f64; N]>,
}

/// The controller half of a row (from the command sample answering x_k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandColumns<const N: usize> {
    /// q_d(t_k) [rad]
    pub q_d: [f64; N],
    /// q̇_d(t_k) [rad/s]
    pub qdot_d: [f64; N],
    /// u_k after the law's limit [Nm]
    pub u: [f64; N],
    /// W0 ξ + u_W + u_ε [Nm]
    pub compensation: [f64; N],
    /// s (4.1)
    pub s: [f64; N],
    /// ρ̂_k
    pub rho_hat: f64,
    /// ε̂_k
    pub eps_hat: f64,
    /// Linearised loop gain at s = 0 (paper.md §4)
    pub effective_gain: f64,
}

/// Timing and flags of a HIL row (CLOCK_MONOTONIC ns; absent in the simulator's log).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingColumns<const N: usize> {
    /// Scheduled tick t_k.
    pub t_tick_ns: u64,
    /// Plant wake-up for t_k.
    pub t_wake_ns: u64,
    /// State published.
    pub t_state_pub_ns: u64,
    /// Controller had the state (None without a command).
    pub t_ctrl_recv_ns: Option<u64>,
    /// Command published (None without a command).
    pub t_cmd_pub_ns: Option<u64>,
    /// Law compute time (None without a command).
    pub ctrl_compute_ns: Option<u64>,
    /// STATE_FLAG_* of x_k.
    pub plant_flags: u32,
    /// u applied over [t_{k−1}, t_k) [Nm].
    pub applied_u: [f64; N],
}

/// One period of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow<const N: usize> {
    /// k
    pub k: u64,
    /// t_k = k·Ts [s]
    pub t: f64,
    /// x_k (the emulator's truth: the tracking error is of the true q).
    pub state: StateColumns<N>,
    /// The measurement, when the sensor model is on.
    pub measured: Option<MeasuredColumns<N>>,
    /// Command k, if it was logged.
    pub command: Option<CommandColumns<N>>,
    /// Timing (HIL logs only).
    pub timing: Option<TimingColumns<N>>,
}

impl<const N: usize> LogRow<N> {
    /// Row of period `s.header.seq` from the state and (if any) the command answering it;
    /// without timing columns (the simulator's log).
    pub fn from_samples(period: f64, s: &StateSample<N>, c: Option<&CommandSample<N>>) -> Self {
        let k = s.header.seq;
        Self {
            k,
            t: k as f64 * period,
            state: StateColumns {
                q: s.true_position,
                qdot: s.true_velocity,
                friction: s.friction,
            },
            measured: (s.flags & STATE_FLAG_SENSOR_MODEL != 0).then_some(MeasuredColumns {
                q: s.position,
                qdot: (s.flags & STATE_FLAG_VELOCITY_NOT_SENT == 0).then_some(s.velocity),
            }),
            command: c.map(|c| CommandColumns {
                q_d: c.desired_position,
                qdot_d: c.desired_velocity,
                u: c.command,
                compensation: c.compensation,
                s: c.filtered_error,
                rho_hat: c.weight_bound_estimate,
                eps_hat: c.approximation_bound_estimate,
                effective_gain: c.effective_gain,
            }),
            timing: None,
        }
    }

    /// The same with the timing columns (the logger's log).
    pub fn with_timing(mut self, s: &StateSample<N>, c: Option<&CommandSample<N>>) -> Self {
        self.timing = Some(TimingColumns {
            t_tick_ns: s.t_tick_ns,
            t_wake_ns: s.t_wake_ns,
            t_state_pub_ns: s.header.t_publish_ns,
            t_ctrl_recv_ns: c.map(|c| c.t_receive_ns),
            t_cmd_pub_ns: c.map(|c| c.header.t_publish_ns),
            ctrl_compute_ns: c.map(|c| c.compute_ns),
            plant_flags: s.flags,
            applied_u: s.applied_command,
        });
        self
    }

    /// Tracking error q_k − q_d(t_k) per joint, when the row has a command.
    pub fn error(&self) -> Option<[f64; N]> {
        self.command
            .map(|c| core::array::from_fn(|j| self.state.q[j] - c.q_d[j]))
    }
}

pub mod schema;
use schema::{Access, Empty};

/// The CSV header: the simulator's columns, then the timing columns when `timing`.
pub fn log_header<const N: usize>(timing: bool) -> String {
    log_header_with::<N>(timing, false)
}

/// The CSV header: the simulator's columns, the measured columns (`q_meas`, `qdot_meas`)
/// when `measured` (the sensor model is on), then the timing columns when `timing`. Without
/// a sensor model the columns are those of [`log_header`], so the paper run's CSV is unchanged.
/// The columns are [`LogRow::COLUMNS`].
pub fn log_header_with<const N: usize>(timing: bool, measured: bool) -> String {
    let mut cols = Vec::new();
    for c in LogRow::<N>::columns(timing, measured) {
        cols.extend((0..c.width()).map(|j| c.field_name(j)));
    }
    cols.join(",")
}

/// Write one row and its newline (the columns of [`log_header_with`] with
/// `row.timing.is_some()`, `row.measured.is_some()`). Allocation-free: `write!` of numbers
/// into `w` (the logger's is a pre-sized buffer).
pub fn write_log_row<const N: usize>(w: &mut impl Write, row: &LogRow<N>) -> std::io::Result<()> {
    let mut first = true;
    // Each field after the first is preceded by its comma; an absent value is an empty field.
    let mut sep = |w: &mut dyn Write| -> std::io::Result<()> {
        if !std::mem::take(&mut first) {
            w.write_all(b",")?;
        }
        Ok(())
    };
    for c in LogRow::<N>::columns(row.timing.is_some(), row.measured.is_some()) {
        match c.access {
            Access::Joints { get, .. } => {
                let v = get(row);
                for j in 0..N {
                    sep(w)?;
                    if let Some(v) = v {
                        write!(w, "{}", v[j])?;
                    }
                }
            }
            Access::Float { get, .. } => {
                sep(w)?;
                if let Some(v) = get(row) {
                    write!(w, "{v}")?;
                }
            }
            Access::Count { get, .. } => {
                sep(w)?;
                if let Some(v) = get(row) {
                    write!(w, "{v}")?;
                }
            }
            Access::Flags { get, .. } => {
                sep(w)?;
                if let Some(v) = get(row) {
                    write!(w, "{v}")?;
                }
            }
        }
    }
    writeln!(w)
}

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LogReadError {
    /// The run directory could not be listed.
    #[error("cannot list run directory {path}: {source}")]
    Dir {
        /// The directory.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The run directory holds no log segment.
    #[error("{path} holds no log (log.csv)")]
    NoLog {
        /// The directory.
        path: String,
    },
    /// The file could not be opened or read.
    #[error("cannot read log {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The reader's error.
        source: csv::Error,
    },
    /// The header is not that of a log of n = N.
    #[error("{path} is not a fuzzyloop log of n = {dof}: expected the columns `{expected}`")]
    Header {
        /// The file.
        path: String,
        /// n the reader expected.
        dof: usize,
        /// The expected header.
        expected: String,
    },
    /// A field does not parse.
    #[error("{path}, row {row}, column `{column}`: {value:?} is not a number")]
    Field {
        /// The file.
        path: String,
        /// 1-based data row.
        row: u64,
        /// Column name.
        column: String,
        /// The text.
        value: String,
    },
}

/// Read a log of n = N written by [`write_log_row`] (with or without timing columns).
pub fn read_log<const N: usize>(path: &std::path::Path) -> Result<Vec<LogRow<N>>, LogReadError> {
    let p = path.display().to_string();
    let io = |source| LogReadError::Io {
        path: p.clone(),
        source,
    };
    // Not followed through a symlink, regular files only, read to the size at open
    // (crate::safe_file: a `log-9.csv -> /dev/zero` is refused, not read without end).
    let file = crate::safe_file::open_bounded(path)
        .map_err(|e| io(csv::Error::from(std::io::Error::from(e))))?;
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(file);
    let header = r
        .headers()
        .map_err(io)?
        .iter()
        .collect::<Vec<_>>()
        .join(",");
    let Some((timing, measured)) = [(true, false), (false, false), (true, true), (false, true)]
        .into_iter()
        .find(|&(t, m)| header == log_header_with::<N>(t, m))
    else {
        return Err(LogReadError::Header {
            path: p.clone(),
            dof: N,
            expected: log_header::<N>(true),
        });
    };
    let columns: Vec<_> = LogRow::<N>::columns(timing, measured).collect();
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let rec = rec.map_err(io)?;
        let mut f = Fields {
            fields: rec.iter(),
            path: &p,
            row: i as u64 + 1,
            has_command: true,
        };
        let mut row = LogRow::<N>::blank(timing, measured);
        for c in &columns {
            match c.access {
                Access::Joints { set, .. } => {
                    let mut out = [0.0; N];
                    let mut present = true;
                    for (j, o) in out.iter_mut().enumerate() {
                        match f.next(c, j)? {
                            Some(v) => *o = v,
                            None => present = false,
                        }
                    }
                    set(&mut row, present.then_some(out));
                }
                Access::Float { set, .. } => set(&mut row, f.next(c, 0)?),
                Access::Count { set, .. } => set(&mut row, f.next(c, 0)?),
                Access::Flags { set, .. } => set(&mut row, f.next(c, 0)?),
            }
        }
        if !f.has_command {
            row.command = None;
        }
        rows.push(row);
    }
    Ok(rows)
}

/// The reader's cursor over the fields of one CSV record.
struct Fields<'a, I> {
    fields: I,
    path: &'a str,
    /// 1-based data row.
    row: u64,
    /// False once a field that is empty exactly without a command was empty.
    has_command: bool,
}

impl<'a, I: Iterator<Item = &'a str>> Fields<'a, I> {
    /// Field `j` of column `c`: None when empty (an error where `c` allows no empty field),
    /// else its value (an error when it does not parse).
    fn next<const N: usize, T: std::str::FromStr>(
        &mut self,
        c: &schema::Column<N>,
        j: usize,
    ) -> Result<Option<T>, LogReadError> {
        let v = self.fields.next().unwrap_or("");
        let err = || LogReadError::Field {
            path: self.path.to_string(),
            row: self.row,
            column: c.field_name(j),
            value: v.to_string(),
        };
        if v.is_empty() {
            match c.empty {
                Empty::Never => return Err(err()),
                Empty::WithoutCommand => self.has_command = false,
                Empty::Allowed => {}
            }
            return Ok(None);
        }
        v.parse().map(Some).map_err(|_| err())
    }
}

/// Figures of merit of a run (paper.md §6), over the rows that have a command.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct RunSummary {
    /// Periods in the run.
    pub periods: u64,
    /// Rows with t_k ≥ 2 s and a command (the RMS is over these).
    pub periods_after_2s: u64,
    /// RMS over joints and t_k ≥ 2 s of q_k − q_d(t_k) [rad]; None when the run has none.
    #[serde(with = "crate::nonfinite::option", default)]
    pub rms_error_after_2s: Option<f64>,
    /// For n > 1: the same RMS per joint [rad] (over the same rows, so
    /// `rms_error_after_2s`² is their mean square); empty for n = 1 and when the run has
    /// no row after 2 s.
    #[serde(
        with = "crate::nonfinite::vec",
        default,
        skip_serializing_if = "Vec::is_empty"
    )]
    pub rms_error_after_2s_per_joint: Vec<f64>,
    /// max |q_k − q_d(t_k)| over t_k ≥ 2 s [rad].
    #[serde(with = "crate::nonfinite")]
    pub max_error_after_2s: f64,
    /// max |u| over the run [Nm].
    #[serde(with = "crate::nonfinite")]
    pub max_abs_command: f64,
    /// max |u| over t_k ≥ 1 s [Nm].
    #[serde(with = "crate::nonfinite")]
    pub max_abs_command_after_1s: f64,
    /// ρ̂ of the last row with a command.
    #[serde(with = "crate::nonfinite")]
    pub final_rho_hat: f64,
    /// ε̂ of the last row with a command.
    #[serde(with = "crate::nonfinite")]
    pub final_eps_hat: f64,
    /// Largest linearised gain at s = 0.
    #[serde(with = "crate::nonfinite")]
    pub max_effective_gain: f64,
}

impl RunSummary {
    /// Summary of a sequence of rows.
    pub fn from_rows<const N: usize>(rows: &[LogRow<N>]) -> Self {
        let mut s = RunSummary {
            periods: rows.len() as u64,
            ..Default::default()
        };
        let mut sq = 0.0;
        let mut sq_joint = [0.0; N];
        let mut n = 0usize;
        for r in rows {
            let Some(c) = &r.command else { continue };
            for (j, sq_j) in sq_joint.iter_mut().enumerate() {
                let e = r.state.q[j] - c.q_d[j];
                if r.t >= 2.0 - 1e-9 {
                    sq += e * e;
                    *sq_j += e * e;
                    n += 1;
                    s.max_error_after_2s = s.max_error_after_2s.max(e.abs());
                }
                s.max_abs_command = s.max_abs_command.max(c.u[j].abs());
                if r.t >= 1.0 - 1e-9 {
                    s.max_abs_command_after_1s = s.max_abs_command_after_1s.max(c.u[j].abs());
                }
            }
            if r.t >= 2.0 - 1e-9 {
                s.periods_after_2s += 1;
            }
            s.max_effective_gain = s.max_effective_gain.max(c.effective_gain);
            s.final_rho_hat = c.rho_hat;
            s.final_eps_hat = c.eps_hat;
        }
        s.rms_error_after_2s = (n > 0).then(|| (sq / n as f64).sqrt());
        if N > 1 && n > 0 {
            let rows_after_2s = s.periods_after_2s as f64;
            s.rms_error_after_2s_per_joint = sq_joint
                .iter()
                .map(|q| (q / rows_after_2s).sqrt())
                .collect();
        }
        s
    }
}

/// File name of segment `i` (1-based) of a run directory's log: `log.csv`, then `log-2.csv`,
/// `log-3.csv`, … A logger never reuses a name: it rotates to the next one (`logging.rotate_*`)
/// and a logger restarted in the same run directory starts after the last one that exists.
/// docs/log-format.md describes the segments.
pub fn log_segment_name(i: u32) -> String {
    if i <= 1 {
        "log.csv".to_string()
    } else {
        format!("log-{i}.csv")
    }
}

/// The segment number of a file name of [`log_segment_name`]'s form.
pub fn log_segment_number(name: &str) -> Option<u32> {
    if name == "log.csv" {
        return Some(1);
    }
    let n: u32 = name
        .strip_prefix("log-")?
        .strip_suffix(".csv")?
        .parse()
        .ok()?;
    // "log-1.csv" and "log-02.csv" are not names we write.
    (n >= 2 && log_segment_name(n) == name).then_some(n)
}

/// The log segments of a run directory, in order (segment number, not name order).
pub fn log_segments(dir: &std::path::Path) -> std::io::Result<Vec<std::path::PathBuf>> {
    let mut found = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        if let Some(n) = e.file_name().to_str().and_then(log_segment_number) {
            found.push((n, e.path()));
        }
    }
    found.sort();
    Ok(found.into_iter().map(|(_, p)| p).collect())
}

/// The whole log of a run directory: every segment of [`log_segments`] read with
/// [`read_log`] and joined in order (each segment has its own header).
pub fn read_run_log<const N: usize>(dir: &std::path::Path) -> Result<Vec<LogRow<N>>, LogReadError> {
    let segments = log_segments(dir).map_err(|e| LogReadError::Dir {
        path: dir.display().to_string(),
        source: e,
    })?;
    if segments.is_empty() {
        return Err(LogReadError::NoLog {
            path: dir.display().to_string(),
        });
    }
    let mut rows = Vec::new();
    for s in segments {
        rows.extend(read_log::<N>(&s)?);
    }
    Ok(rows)
}

#[cfg(test)]
mod segment_tests {
    use super::*;

    #[test]
    fn segment_names_round_trip_and_order_by_number() {
        for i in 1..=12 {
            assert_eq!(log_segment_number(&log_segment_name(i)), Some(i));
        }
        for bad in [
            "log-1.csv",
            "log-02.csv",
            "log-x.csv",
            "log.csv.tmp",
            "mylog.csv",
        ] {
            assert_eq!(log_segment_number(bad), None, "{bad}");
        }
        let dir = std::env::temp_dir().join(format!("fuzzyloop-seg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let header = log_header::<1>(false);
        // log-10.csv sorts before log-2.csv by name; the reader must go by number.
        for (i, k) in [(1u32, 0u64), (2, 1), (10, 3), (3, 2)] {
            let row = format!("{k},{},1,0,1,0,0,0,0,0,0,0,1\n", k as f64 * 1e-3);
            std::fs::write(dir.join(log_segment_name(i)), format!("{header}\n{row}")).unwrap();
        }
        std::fs::write(dir.join("log-x.csv"), "junk").unwrap();
        let rows = read_run_log::<1>(&dir).unwrap();
        assert_eq!(rows.iter().map(|r| r.k).collect::<Vec<_>>(), [0, 1, 2, 3]);
        let _ = std::fs::remove_dir_all(&dir);
        assert!(matches!(
            read_run_log::<1>(&dir),
            Err(LogReadError::Dir { .. })
        ));
    }
}
