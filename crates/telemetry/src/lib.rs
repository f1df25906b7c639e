//! The JSON messages of a run and their JSON Schemas: the one encoding of the MCAP log
//! (`logging.format = "both"`, docs/log-format.md "MCAP") and of `fuzzyloop live` (the Foxglove
//! WebSocket view, docs/foxglove.md). JSON + JSON Schema because Foxglove, Lichtblick and
//! PlotJuggler all open it without a plugin or generated code.
//!
//! Messages are built from [`LogRow`] — the CSV's row — so a message's values are the CSV
//! row's values (the same `f64`s: serde_json prints the shortest round-trip form, as the CSV
//! does). Per-joint quantities are arrays of n numbers for every n, so one schema fits the
//! motor and the arm (`q[0]`, `q[1]` in a plot).

use fuzzyloop_engine::LogRow;
use fuzzyloop_samples::LoopStatus;
use serde::Serialize;
use serde_json::{json, Value};

/// Schema name of the state message (one per period, from the plant's state sample x_k).
pub const STATE_SCHEMA: &str = "fuzzyloop.State";
/// Schema name of the command message (one per period with a command).
pub const COMMAND_SCHEMA: &str = "fuzzyloop.Command";
/// Schema name of the live status message (`fuzzyloop live` only).
pub const STATUS_SCHEMA: &str = "fuzzyloop.Status";
/// MCAP / Foxglove message encoding.
pub const MESSAGE_ENCODING: &str = "json";
/// MCAP / Foxglove schema encoding.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The topic of `what` ("state", "command", "status") of an instance:
/// `/fuzzyloop/<instance>/<what>`.
pub fn topic(instance: &str, what: &str) -> String {
    format!("/fuzzyloop/{instance}/{what}")
}

/// The state message of a row (docs/log-format.md, "MCAP": field = CSV column).
#[derive(Serialize)]
struct StateMsg<'a> {
    k: u64,
    t: f64,
    q: &'a [f64],
    qdot: &'a [f64],
    friction: &'a [f64],
    #[serde(skip_serializing_if = "Option::is_none")]
    q_meas: Option<&'a [f64]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    qdot_meas: Option<&'a [f64]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    applied_u: Option<&'a [f64]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    plant_flags: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    t_tick_ns: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    t_wake_ns: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    t_state_pub_ns: Option<u64>,
    /// Wake-up latency t_wake − t_tick [ns], derived for plotting.
    #[serde(skip_serializing_if = "Option::is_none")]
    wakeup_ns: Option<u64>,
}

/// The command message of a row.
#[derive(Serialize)]
struct CommandMsg<'a> {
    k: u64,
    t: f64,
    q_d: &'a [f64],
    qdot_d: &'a [f64],
    u: &'a [f64],
    compensation: &'a [f64],
    s: &'a [f64],
    /// q − q_d per joint (derived: the tracking error a user plots first).
    error: &'a [f64],
    rho_hat: f64,
    eps_hat: f64,
    effective_gain: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    t_state_pub_ns: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    t_ctrl_recv_ns: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    t_cmd_pub_ns: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ctrl_compute_ns: Option<u64>,
    /// t_cmd_pub − t_state_pub [ns]: the controller's response as seen from the samples.
    #[serde(skip_serializing_if = "Option::is_none")]
    response_ns: Option<u64>,
}

/// Append the state message of `row` (JSON) to `out`; its log time is
/// [`state_log_time`].
pub fn write_state<const N: usize>(out: &mut Vec<u8>, row: &LogRow<N>) {
    let t = row.timing.as_ref();
    let m = StateMsg {
        k: row.k,
        t: row.t,
        q: &row.state.q,
        qdot: &row.state.qdot,
        friction: &row.state.friction,
        q_meas: row.measured.as_ref().map(|m| &m.q[..]),
        qdot_meas: row
            .measured
            .as_ref()
            .and_then(|m| m.qdot.as_ref().map(|v| &v[..])),
        applied_u: t.map(|t| &t.applied_u[..]),
        plant_flags: t.map(|t| t.plant_flags),
        t_tick_ns: t.map(|t| t.t_tick_ns),
        t_wake_ns: t.map(|t| t.t_wake_ns),
        t_state_pub_ns: t.map(|t| t.t_state_pub_ns),
        wakeup_ns: t.map(|t| t.t_wake_ns.saturating_sub(t.t_tick_ns)),
    };
    // Serializing plain numbers and slices into a Vec cannot fail.
    let _ = serde_json::to_writer(out, &m);
}

/// Append the command message of `row` to `out`; false (nothing written) when the row has
/// no command (missed or lost: the CSV's command columns are empty then).
pub fn write_command<const N: usize>(out: &mut Vec<u8>, row: &LogRow<N>) -> bool {
    let (Some(c), Some(e)) = (row.command.as_ref(), row.error()) else {
        return false;
    };
    let t = row.timing.as_ref();
    let m = CommandMsg {
        k: row.k,
        t: row.t,
        q_d: &c.q_d,
        qdot_d: &c.qdot_d,
        u: &c.u,
        compensation: &c.compensation,
        s: &c.s,
        error: &e,
        rho_hat: c.rho_hat,
        eps_hat: c.eps_hat,
        effective_gain: c.effective_gain,
        t_state_pub_ns: t.map(|t| t.t_state_pub_ns),
        t_ctrl_recv_ns: t.and_then(|t| t.t_ctrl_recv_ns),
        t_cmd_pub_ns: t.and_then(|t| t.t_cmd_pub_ns),
        ctrl_compute_ns: t.and_then(|t| t.ctrl_compute_ns),
        response_ns: t.and_then(|t| Some(t.t_cmd_pub_ns?.saturating_sub(t.t_state_pub_ns))),
    };
    let _ = serde_json::to_writer(out, &m);
    true
}

/// Log time of the state message [ns]: the state's publish time (CLOCK_MONOTONIC), or the
/// nominal t_k for a row without timing (the simulator's).
pub fn state_log_time<const N: usize>(row: &LogRow<N>) -> u64 {
    row.timing
        .map_or((row.t * 1e9) as u64, |t| t.t_state_pub_ns)
}

/// Log time of the command message [ns]: the command's publish time, else the state's.
pub fn command_log_time<const N: usize>(row: &LogRow<N>) -> u64 {
    row.timing
        .and_then(|t| t.t_cmd_pub_ns)
        .unwrap_or_else(|| state_log_time(row))
}

/// The live status message (`fuzzyloop live`): the plant's counters and latency quantiles
/// (upper bucket edges, [`fuzzyloop_samples::CoarseHistogram::quantile`]) [ns].
pub fn write_status(out: &mut Vec<u8>, s: &LoopStatus) {
    let m = json!({
        "seq": s.header.seq,
        "ticks": s.ticks,
        "planned_ticks": s.planned_ticks,
        "misses": s.misses,
        "safe_state": s.safe_state != 0,
        "safe_state_entries": s.safe_state_entries,
        "refused_commands": s.refused_commands,
        "drive_limited_periods": s.drive_limited_periods,
        "substep_budget_periods": s.substep_budget_periods,
        "response_p50_ns": s.response.quantile(0.5),
        "response_p99_ns": s.response.quantile(0.99),
        "response_max_ns": s.response.max_ns,
        "wakeup_p50_ns": s.wakeup.quantile(0.5),
        "wakeup_p99_ns": s.wakeup.quantile(0.99),
        "wakeup_max_ns": s.wakeup.max_ns,
    });
    let _ = serde_json::to_writer(out, &m);
}

fn joints(n: usize, unit: &str, what: &str) -> Value {
    json!({
        "type": "array",
        "items": {"type": "number"},
        "minItems": n,
        "maxItems": n,
        "description": format!("{what} [{unit}], one per joint"),
    })
}

fn uint(what: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": what})
}

fn number(what: &str) -> Value {
    json!({"type": "number", "description": what})
}

/// JSON Schema of the state message for n joints.
pub fn state_schema(n: usize) -> String {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": STATE_SCHEMA,
        "description": "State sample x_k of period k (docs/log-format.md: the CSV's state and timing columns)",
        "type": "object",
        "properties": {
            "k": uint("period number (the plant's sequence number)"),
            "t": number("t_k = k*Ts [s], nominal"),
            "q": joints(n, "rad", "position q_k (the emulator's truth)"),
            "qdot": joints(n, "rad/s", "velocity"),
            "friction": joints(n, "N m", "LuGre friction F(x_k), eq. (5.4)"),
            "q_meas": joints(n, "rad", "measured position (sensor model on only)"),
            "qdot_meas": joints(n, "rad/s", "measured velocity (sensor model with tachometer only)"),
            "applied_u": joints(n, "N m", "u applied over [t_{k-1}, t_k)"),
            "plant_flags": uint("STATE_FLAG_* bits (docs/log-format.md)"),
            "t_tick_ns": uint("scheduled tick, CLOCK_MONOTONIC [ns]"),
            "t_wake_ns": uint("plant wake-up, CLOCK_MONOTONIC [ns]"),
            "t_state_pub_ns": uint("state published, CLOCK_MONOTONIC [ns]"),
            "wakeup_ns": uint("wake-up latency t_wake_ns - t_tick_ns [ns]"),
        },
        "required": ["k", "t", "q", "qdot", "friction"],
    })
    .to_string()
}

/// JSON Schema of the command message for n joints.
pub fn command_schema(n: usize) -> String {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": COMMAND_SCHEMA,
        "description": "Command answering x_k (docs/log-format.md: the CSV's command columns)",
        "type": "object",
        "properties": {
            "k": uint("period number of the state it answers"),
            "t": number("t_k [s]"),
            "q_d": joints(n, "rad", "desired position q_d(t_k)"),
            "qdot_d": joints(n, "rad/s", "desired velocity"),
            "u": joints(n, "N m", "the law's output after its limit"),
            "compensation": joints(n, "N m", "W0 xi + u_W + u_eps of the robust law"),
            "s": joints(n, "rad/s", "filtered error s, eq. (4.1)"),
            "error": joints(n, "rad", "tracking error q - q_d"),
            "rho_hat": number("rho_hat_k, eq. (4.21)"),
            "eps_hat": number("eps_hat_k, eq. (4.22)"),
            "effective_gain": number("linearised loop gain at s = 0"),
            "t_state_pub_ns": uint("state published, CLOCK_MONOTONIC [ns]"),
            "t_ctrl_recv_ns": uint("controller had the state [ns]"),
            "t_cmd_pub_ns": uint("command published [ns]"),
            "ctrl_compute_ns": uint("law compute time [ns]"),
            "response_ns": uint("t_cmd_pub_ns - t_state_pub_ns [ns]"),
        },
        "required": ["k", "t", "q_d", "qdot_d", "u", "compensation", "s", "error", "rho_hat", "eps_hat", "effective_gain"],
    })
    .to_string()
}

/// JSON Schema of the live status message.
pub fn status_schema() -> String {
    let mut props = serde_json::Map::new();
    for (k, what) in [
        ("seq", "status sample number"),
        ("ticks", "periods so far"),
        ("planned_ticks", "periods of the run (0 = until stopped)"),
        ("misses", "deadline misses so far"),
        ("safe_state_entries", "times the safe state was entered"),
        ("refused_commands", "command samples the plant refused"),
        ("drive_limited_periods", "periods at the drive limit"),
        ("substep_budget_periods", "periods over the substep budget"),
        (
            "response_p50_ns",
            "response latency p50, state published -> command at plant [ns]",
        ),
        ("response_p99_ns", "response latency p99 [ns]"),
        ("response_max_ns", "response latency max [ns]"),
        ("wakeup_p50_ns", "tick wake-up p50 [ns]"),
        ("wakeup_p99_ns", "tick wake-up p99 [ns]"),
        ("wakeup_max_ns", "tick wake-up max [ns]"),
    ] {
        props.insert(k.into(), uint(what));
    }
    props.insert(
        "safe_state".into(),
        json!({"type": "boolean", "description": "in the safe state (u = 0)"}),
    );
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": STATUS_SCHEMA,
        "description": "Live counters of the plant (the status service of fuzzyloop status)",
        "type": "object",
        "properties": props,
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloop_samples::{CommandSample, StateSample};

    fn row() -> LogRow<2> {
        let mut s = StateSample::<2>::zeroed(7);
        s.header.t_publish_ns = 1_000_500;
        s.t_tick_ns = 1_000_000;
        s.t_wake_ns = 1_000_100;
        s.true_position = [0.1, -1e-5];
        s.flags = 3;
        let mut c = CommandSample::<2>::zeroed(7);
        c.header.t_publish_ns = 1_000_900;
        c.desired_position = [0.3, 0.2];
        c.weight_bound_estimate = 0.481;
        LogRow::from_samples(0.001, &s, Some(&c)).with_timing(&s, Some(&c))
    }

    /// Every field a message carries is declared in its schema, and the values are the row's.
    #[test]
    fn messages_match_schema_and_row() {
        let r = row();
        let mut b = Vec::new();
        write_state(&mut b, &r);
        let v: Value = serde_json::from_slice(&b).unwrap();
        let schema: Value = serde_json::from_str(&state_schema(2)).unwrap();
        for (k, _) in v.as_object().unwrap() {
            assert!(
                schema["properties"].get(k).is_some(),
                "state.{k} not in schema"
            );
        }
        assert_eq!(v["k"], 7);
        assert_eq!(v["q"][1].as_f64(), Some(-1e-5));
        assert_eq!(v["wakeup_ns"], 100);
        assert_eq!(v["plant_flags"], 3);
        assert_eq!(state_log_time(&r), 1_000_500);

        b.clear();
        assert!(write_command(&mut b, &r));
        let v: Value = serde_json::from_slice(&b).unwrap();
        let schema: Value = serde_json::from_str(&command_schema(2)).unwrap();
        for (k, _) in v.as_object().unwrap() {
            assert!(
                schema["properties"].get(k).is_some(),
                "command.{k} not in schema"
            );
        }
        for k in schema["required"].as_array().unwrap() {
            assert!(v.get(k.as_str().unwrap()).is_some(), "required {k} missing");
        }
        assert_eq!(v["rho_hat"].as_f64(), Some(0.481));
        assert_eq!(v["error"][0].as_f64(), Some(0.1 - 0.3));
        assert_eq!(v["response_ns"], 400);
        assert_eq!(command_log_time(&r), 1_000_900);

        let mut no_cmd = r;
        no_cmd.command = None;
        b.clear();
        assert!(!write_command(&mut b, &no_cmd));
        assert!(b.is_empty());
    }

    #[test]
    fn status_message_matches_schema() {
        let mut s = LoopStatus::new::<1>(100);
        s.misses = 4;
        let mut b = Vec::new();
        write_status(&mut b, &s);
        let v: Value = serde_json::from_slice(&b).unwrap();
        let schema: Value = serde_json::from_str(&status_schema()).unwrap();
        for (k, _) in v.as_object().unwrap() {
            assert!(
                schema["properties"].get(k).is_some(),
                "status.{k} not in schema"
            );
        }
        assert_eq!(v["misses"], 4);
        assert_eq!(v["planned_ticks"], 100);
    }
}
