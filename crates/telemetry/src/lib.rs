//! The JSON messages of a run and their JSON Schemas: the one encoding of the MCAP log
//! (`logging.format = "both"`, docs/log-format.md "MCAP") and of `fuzzyloop live` (the Foxglove
//! WebSocket view, docs/foxglove.md). JSON + JSON Schema because Foxglove, Lichtblick and
//! PlotJuggler all open it without a plugin or generated code.
//!
//! Messages are built from [`LogRow`] — the CSV's row — so a message's values are the CSV
//! row's values (the same `f64`s: serde_json prints the shortest round-trip form, as the CSV
//! does). Their fields and the schemas' properties are the log's column table
//! ([`LogRow::COLUMNS`]: names, units, meanings, which message) plus the few fields derived
//! here for plotting ([`DERIVED`]). Per-joint quantities are arrays of n numbers for every n,
//! so one schema fits the motor and the arm (`q[0]`, `q[1]` in a plot).

use fuzzyloop_engine::log::schema::{Access, Column};
use fuzzyloop_engine::LogRow;
use fuzzyloop_samples::LoopStatus;
use serde::ser::{SerializeMap, Serializer};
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

/// The two messages of a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Message {
    State,
    Command,
}

impl Message {
    fn has<const N: usize>(self, c: &Column<N>) -> bool {
        match self {
            Message::State => c.topics.state,
            Message::Command => c.topics.command,
        }
    }
}

/// A field the messages add to the log's columns, derived from them for plotting.
struct Derived {
    message: Message,
    name: &'static str,
    unit: &'static str,
    doc: &'static str,
    per_joint: bool,
    /// In every message of its kind.
    required: bool,
}

/// The derived fields ([`write_state`], [`write_command`] compute them).
const DERIVED: &[Derived] = &[
    Derived {
        message: Message::State,
        name: "wakeup_ns",
        unit: "ns",
        doc: "wake-up latency t_wake_ns - t_tick_ns",
        per_joint: false,
        required: false,
    },
    Derived {
        message: Message::Command,
        name: "error",
        unit: "rad",
        doc: "tracking error q - q_d",
        per_joint: true,
        required: true,
    },
    Derived {
        message: Message::Command,
        name: "response_ns",
        unit: "ns",
        doc: "t_cmd_pub_ns - t_state_pub_ns: the controller's response as seen from the samples",
        per_joint: false,
        required: false,
    },
];

/// The fields of `row`'s columns that are in message `m` and have a value, in table order.
fn columns<const N: usize, M: SerializeMap>(
    map: &mut M,
    row: &LogRow<N>,
    m: Message,
) -> Result<(), M::Error> {
    for c in LogRow::<N>::COLUMNS.iter().filter(|c| m.has(c)) {
        match c.access {
            Access::Joints { get, .. } => get(row).map(|v| map.serialize_entry(c.name, &v[..])),
            Access::Float { get, .. } => get(row).map(|v| map.serialize_entry(c.name, &v)),
            Access::Count { get, .. } => get(row).map(|v| map.serialize_entry(c.name, &v)),
            Access::Flags { get, .. } => get(row).map(|v| map.serialize_entry(c.name, &v)),
        }
        .transpose()?;
    }
    Ok(())
}

/// Append the state message of `row` (JSON) to `out`; its log time is
/// [`state_log_time`].
pub fn write_state<const N: usize>(out: &mut Vec<u8>, row: &LogRow<N>) {
    let mut ser = serde_json::Serializer::new(out);
    // Serializing plain numbers and slices into a Vec cannot fail.
    let _ = ser.serialize_map(None).and_then(|mut map| {
        columns(&mut map, row, Message::State)?;
        if let Some(t) = row.timing.as_ref() {
            map.serialize_entry("wakeup_ns", &t.t_wake_ns.saturating_sub(t.t_tick_ns))?;
        }
        map.end()
    });
}

/// Append the command message of `row` to `out`; false (nothing written) when the row has
/// no command (missed or lost: the CSV's command columns are empty then).
pub fn write_command<const N: usize>(out: &mut Vec<u8>, row: &LogRow<N>) -> bool {
    let Some(e) = row.error() else {
        return false;
    };
    let mut ser = serde_json::Serializer::new(out);
    let _ = ser.serialize_map(None).and_then(|mut map| {
        columns(&mut map, row, Message::Command)?;
        map.serialize_entry("error", &e[..])?;
        if let Some(t) = row.timing.as_ref() {
            if let Some(p) = t.t_cmd_pub_ns {
                map.serialize_entry("response_ns", &p.saturating_sub(t.t_state_pub_ns))?;
            }
        }
        map.end()
    });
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

fn joints(n: usize, what: &str) -> Value {
    json!({
        "type": "array",
        "items": {"type": "number"},
        "minItems": n,
        "maxItems": n,
        "description": format!("{what}, one per joint"),
    })
}

fn uint(what: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": what})
}

fn number(what: &str) -> Value {
    json!({"type": "number", "description": what})
}

/// A schema description: the meaning and, when it has one, the unit.
fn described(doc: &str, unit: &str) -> String {
    if unit.is_empty() {
        doc.to_string()
    } else {
        format!("{doc} [{unit}]")
    }
}

/// JSON Schema of message `m` for n joints: a property per column of the table in `m` and
/// per derived field; required are those every message of its kind has.
fn schema(m: Message, n: usize, title: &str, description: &str) -> String {
    let mut props = serde_json::Map::new();
    let mut required = Vec::new();
    // The table's names, units and meanings do not depend on n: n = 1's serves every n.
    for c in LogRow::<1>::COLUMNS.iter().filter(|c| m.has(c)) {
        let what = described(c.doc, c.unit);
        let p = match c.access {
            Access::Joints { .. } => joints(n, &what),
            Access::Float { .. } => number(&what),
            Access::Count { .. } | Access::Flags { .. } => uint(&what),
        };
        props.insert(c.name.into(), p);
        if c.always_present(m == Message::Command) {
            required.push(c.name);
        }
    }
    for d in DERIVED.iter().filter(|d| d.message == m) {
        let what = described(d.doc, d.unit);
        let p = if d.per_joint {
            joints(n, &what)
        } else {
            uint(&what)
        };
        props.insert(d.name.into(), p);
        if d.required {
            required.push(d.name);
        }
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": required,
    })
    .to_string()
}

/// JSON Schema of the state message for n joints.
pub fn state_schema(n: usize) -> String {
    schema(
        Message::State,
        n,
        STATE_SCHEMA,
        "State sample x_k of period k (docs/log-format.md: the CSV's state and timing columns)",
    )
}

/// JSON Schema of the command message for n joints.
pub fn command_schema(n: usize) -> String {
    schema(
        Message::Command,
        n,
        COMMAND_SCHEMA,
        "Command answering x_k (docs/log-format.md: the CSV's command columns)",
    )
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

    /// A row with every part (command, timing, measured with a tachometer) for n = N.
    fn full_row<const N: usize>() -> LogRow<N> {
        let mut s = StateSample::<N>::zeroed(3);
        s.flags = fuzzyloop_samples::STATE_FLAG_SENSOR_MODEL;
        s.t_wake_ns = 10;
        let mut c = CommandSample::<N>::zeroed(3);
        c.header.t_publish_ns = 20;
        c.desired_position = core::array::from_fn(|j| j as f64 + 0.5);
        LogRow::from_samples(0.001, &s, Some(&c)).with_timing(&s, Some(&c))
    }

    /// Every schema property is a column of the table in that message or a derived field, and
    /// vice versa; a message of a row with every part has every property, of its type and
    /// length, with the row's value; the required ones are in a row without optional parts.
    fn schemas_follow_the_table<const N: usize>() {
        let full = full_row::<N>();
        let mut bare = full;
        (bare.timing, bare.measured) = (None, None);
        for (m, schema) in [
            (Message::State, state_schema(N)),
            (Message::Command, command_schema(N)),
        ] {
            let schema: Value = serde_json::from_str(&schema).unwrap();
            let props = schema["properties"].as_object().unwrap();
            let mut expected: Vec<&str> = LogRow::<N>::COLUMNS
                .iter()
                .filter(|c| m.has(c))
                .map(|c| c.name)
                .chain(DERIVED.iter().filter(|d| d.message == m).map(|d| d.name))
                .collect();
            expected.sort();
            let mut names: Vec<&str> = props.keys().map(String::as_str).collect();
            names.sort();
            assert_eq!(names, expected, "{m:?}, n = {N}");
            let message = |row: &LogRow<N>| {
                let mut b = Vec::new();
                match m {
                    Message::State => write_state(&mut b, row),
                    Message::Command => assert!(write_command(&mut b, row)),
                }
                serde_json::from_slice::<Value>(&b).unwrap()
            };
            let v = message(&full);
            let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
            keys.sort();
            assert_eq!(keys, expected, "{m:?} message of a full row, n = {N}");
            for (k, p) in props {
                let x = &v[k];
                match p["type"].as_str().unwrap() {
                    "array" => {
                        assert_eq!(x.as_array().map(Vec::len), Some(N), "{k}");
                        assert!(x.as_array().unwrap().iter().all(Value::is_number), "{k}");
                    }
                    "integer" => assert!(x.is_u64(), "{k}: {x}"),
                    "number" => assert!(x.is_number(), "{k}: {x}"),
                    t => panic!("{k}: type {t}"),
                }
            }
            for c in LogRow::<N>::COLUMNS.iter().filter(|c| m.has(c)) {
                let want = match c.access {
                    Access::Joints { get, .. } => json!(get(&full).unwrap()[..]),
                    Access::Float { get, .. } => json!(get(&full).unwrap()),
                    Access::Count { get, .. } => json!(get(&full).unwrap()),
                    Access::Flags { get, .. } => json!(get(&full).unwrap()),
                };
                assert_eq!(v[c.name], want, "{}", c.name);
            }
            let v = message(&bare);
            for k in schema["required"].as_array().unwrap() {
                assert!(v.get(k.as_str().unwrap()).is_some(), "required {k} missing");
            }
        }
    }

    #[test]
    fn schemas_are_the_table_for_1_2_6_joints() {
        schemas_follow_the_table::<1>();
        schemas_follow_the_table::<2>();
        schemas_follow_the_table::<6>();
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
