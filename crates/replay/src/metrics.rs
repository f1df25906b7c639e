//! The comparison table of two runs (recorded, what-if, or two recordings): per joint the
//! tracking error's RMS and max after 2 s (the paper's figures of merit, paper.md §6), max |u|,
//! and the periods in the safe state and missed.

use fuzzyloop_engine::LogRow;
use fuzzyloop_samples::{STATE_FLAG_COMMAND_MISSED, STATE_FLAG_SAFE_STATE};
use serde::Serialize;

/// Start of the error's window [s] (the transient of the first 2 s is left out, as in
/// `RunSummary`).
pub const ERROR_WINDOW_START_S: f64 = 2.0;

/// Figures of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Rows.
    pub periods: u64,
    /// Per joint: RMS of q − q_d over t ≥ 2 s [rad]; None without such a row.
    pub rms_error_rad: Vec<Option<f64>>,
    /// Per joint: max |q − q_d| over t ≥ 2 s [rad].
    pub max_error_rad: Vec<f64>,
    /// Per joint: max |u| over the run [Nm].
    pub max_abs_u_nm: Vec<f64>,
    /// Periods flagged SAFE_STATE.
    pub safe_state_periods: u64,
    /// Periods flagged COMMAND_MISSED.
    pub missed_periods: u64,
}

impl Metrics {
    /// Figures of a run's rows (a log's or a replay's).
    pub fn of<const N: usize>(rows: &[LogRow<N>]) -> Self {
        let mut sq = [0.0; N];
        let mut n = [0u64; N];
        let mut m = Metrics {
            periods: rows.len() as u64,
            rms_error_rad: vec![None; N],
            max_error_rad: vec![0.0; N],
            max_abs_u_nm: vec![0.0; N],
            safe_state_periods: 0,
            missed_periods: 0,
        };
        for r in rows {
            if let Some(t) = &r.timing {
                m.safe_state_periods += u64::from(t.plant_flags & STATE_FLAG_SAFE_STATE != 0);
                m.missed_periods += u64::from(t.plant_flags & STATE_FLAG_COMMAND_MISSED != 0);
            }
            let Some(c) = &r.command else { continue };
            for j in 0..N {
                m.max_abs_u_nm[j] = m.max_abs_u_nm[j].max(c.u[j].abs());
                if r.t >= ERROR_WINDOW_START_S - 1e-9 {
                    let e = r.state.q[j] - c.q_d[j];
                    sq[j] += e * e;
                    n[j] += 1;
                    m.max_error_rad[j] = m.max_error_rad[j].max(e.abs());
                }
            }
        }
        for j in 0..N {
            m.rms_error_rad[j] = (n[j] > 0).then(|| (sq[j] / n[j] as f64).sqrt());
        }
        m
    }

    /// max |u| over all joints.
    pub fn max_abs_u(&self) -> f64 {
        self.max_abs_u_nm.iter().copied().fold(0.0, f64::max)
    }
}

/// The two runs side by side, one row per figure and joint, as text.
pub fn table(a_label: &str, a: &Metrics, b_label: &str, b: &Metrics) -> String {
    let joints = a.rms_error_rad.len().max(b.rms_error_rad.len());
    let w = a_label.len().max(b_label.len()).max(12);
    let mut out = format!("{:<28} {a_label:>w$} {b_label:>w$} {:>9}\n", "", "b/a");
    let ratio = |x: f64, y: f64| {
        if x > 0.0 {
            format!("{:>9.3}", y / x)
        } else {
            format!("{:>9}", "-")
        }
    };
    let jn = |j: usize| {
        if joints == 1 {
            String::new()
        } else {
            format!(" joint {}", j + 1)
        }
    };
    let opt = |v: Option<f64>| v.map_or("none".to_string(), |v| format!("{v:.4e}"));
    for j in 0..joints {
        let (x, y) = (
            a.rms_error_rad.get(j).copied().flatten(),
            b.rms_error_rad.get(j).copied().flatten(),
        );
        out += &format!(
            "{:<28} {:>w$} {:>w$} {}\n",
            format!("RMS error t>=2s [rad]{}", jn(j)),
            opt(x),
            opt(y),
            match (x, y) {
                (Some(x), Some(y)) => ratio(x, y),
                _ => format!("{:>9}", "-"),
            }
        );
    }
    for j in 0..joints {
        let (x, y) = (
            a.max_error_rad.get(j).copied().unwrap_or(0.0),
            b.max_error_rad.get(j).copied().unwrap_or(0.0),
        );
        out += &format!(
            "{:<28} {:>w$.4e} {:>w$.4e} {}\n",
            format!("max error t>=2s [rad]{}", jn(j)),
            x,
            y,
            ratio(x, y)
        );
    }
    for j in 0..joints {
        let (x, y) = (
            a.max_abs_u_nm.get(j).copied().unwrap_or(0.0),
            b.max_abs_u_nm.get(j).copied().unwrap_or(0.0),
        );
        out += &format!(
            "{:<28} {:>w$.4} {:>w$.4} {}\n",
            format!("max |u| [Nm]{}", jn(j)),
            x,
            y,
            ratio(x, y)
        );
    }
    out += &format!(
        "{:<28} {:>w$} {:>w$}\n",
        "safe-state periods", a.safe_state_periods, b.safe_state_periods
    );
    out += &format!(
        "{:<28} {:>w$} {:>w$}\n",
        "missed periods", a.missed_periods, b.missed_periods
    );
    out
}

/// The two runs as JSON: `{"a": {label, …metrics}, "b": {…}}`.
pub fn table_json(a_label: &str, a: &Metrics, b_label: &str, b: &Metrics) -> serde_json::Value {
    let side = |label: &str, m: &Metrics| {
        let mut v = serde_json::to_value(m).unwrap_or_default();
        v["label"] = serde_json::json!(label);
        v
    };
    serde_json::json!({ "a": side(a_label, a), "b": side(b_label, b) })
}
