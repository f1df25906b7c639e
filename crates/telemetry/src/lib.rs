//! The JSON messages of a run and their JSON Schemas: the one encoding of the MCAP log
//! (`logging.format = "both"`, docs/log-format.md "MCAP") and of `fuzzyloop live` (the Foxglove
//! WebSocket view, docs/foxglove.md). JSON + JSON Schema because Foxglove, Lichtblick and
//! PlotJuggler all open it without a plugin or generated code.
//!
//! Messages are built from [`LogRow`] — the CSV's row — so a message's values are the CSV
//! row's values (the same `f64`s: serde_json prints the shortest round-trip form, as the CSV
//! does). Their fields and the schemas' properties are the log's column table
//! ([`LogRow::COLUMNS`]: names, units, meanings, which message) plus the few fields derived
//! here for plotting. Per-joint quantities are arrays of n numbers for every n, so one schema
//! fits the motor and the arm (`q[0]`, `q[1]` in a plot).
//!
//! The schemas are made with `schemars`: the derived fields, the status message and each
//! message's name and description are `#[derive(JsonSchema)]` structs (their doc comments are
//! the descriptions); the log's columns are added from the table (its one home, which the CSV
//! and docs/log-format.md also read), each typed by schemars' schema of its Rust type.

use fuzzyloop_engine::log::schema::{Access, Column};
use fuzzyloop_engine::LogRow;
use fuzzyloop_samples::LoopStatus;
use schemars::generate::SchemaSettings;
use schemars::{JsonSchema, SchemaGenerator};
use serde::ser::{SerializeMap, Serializer};
use serde::Serialize;
use serde_json::Value;

/// MCAP / Foxglove message encoding.
pub const MESSAGE_ENCODING: &str = "json";
/// MCAP / Foxglove schema encoding.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The topic of `what` ("state", "command", "status") of an instance:
/// `/fuzzyloop/<instance>/<what>`.
pub fn topic(instance: &str, what: &str) -> String {
    format!("/fuzzyloop/{instance}/{what}")
}

/// A message's JSON Schema: its name (the schema's title, `fuzzyloop.State` …) and text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageSchema {
    /// Schema name of the MCAP schema record / the Foxglove channel.
    pub name: String,
    /// The JSON Schema (draft 2020-12).
    pub data: String,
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

/// State sample x_k of period k (docs/log-format.md: the CSV's state and timing columns).
// The fields here are those derived for plotting; the table's columns are the rest.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "fuzzyloop.State")]
struct StateDerived {
    /// wake-up latency t_wake_ns - t_tick_ns [ns]
    // Left out when the row has no timing (never null): not required.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(with = "u64")]
    wakeup_ns: Option<u64>,
}

/// Command answering x_k (docs/log-format.md: the CSV's command columns).
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "fuzzyloop.Command")]
struct CommandDerived<'a> {
    /// tracking error q - q_d [rad], one per joint
    error: &'a [f64],
    /// t_cmd_pub_ns - t_state_pub_ns: the controller's response as seen from the samples [ns]
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(with = "u64")]
    response_ns: Option<u64>,
}

/// The fields of a row's columns that are in a message and have a value, in table order.
struct Columns<'a, const N: usize>(&'a LogRow<N>, Message);

impl<const N: usize> Serialize for Columns<'_, N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let (row, m) = (self.0, self.1);
        let mut map = s.serialize_map(None)?;
        for c in LogRow::<N>::COLUMNS.iter().filter(|c| m.has(c)) {
            match c.access {
                Access::Joints { get, .. } => get(row).map(|v| map.serialize_entry(c.name, &v[..])),
                Access::Float { get, .. } => get(row).map(|v| map.serialize_entry(c.name, &v)),
                Access::Count { get, .. } => get(row).map(|v| map.serialize_entry(c.name, &v)),
                Access::Flags { get, .. } => get(row).map(|v| map.serialize_entry(c.name, &v)),
            }
            .transpose()?;
        }
        map.end()
    }
}

/// A message: the table's columns, then the derived fields.
#[derive(Serialize)]
struct Full<'a, const N: usize, D> {
    #[serde(flatten)]
    columns: Columns<'a, N>,
    #[serde(flatten)]
    derived: D,
}

/// Append the state message of `row` (JSON) to `out`; its log time is
/// [`state_log_time`].
pub fn write_state<const N: usize>(out: &mut Vec<u8>, row: &LogRow<N>) {
    let derived = StateDerived {
        wakeup_ns: row
            .timing
            .as_ref()
            .map(|t| t.t_wake_ns.saturating_sub(t.t_tick_ns)),
    };
    // Serializing plain numbers and slices into a Vec cannot fail.
    let _ = serde_json::to_writer(
        out,
        &Full {
            columns: Columns(row, Message::State),
            derived,
        },
    );
}

/// Append the command message of `row` to `out`; false (nothing written) when the row has
/// no command (missed or lost: the CSV's command columns are empty then).
pub fn write_command<const N: usize>(out: &mut Vec<u8>, row: &LogRow<N>) -> bool {
    let Some(e) = row.error() else {
        return false;
    };
    let derived = CommandDerived {
        error: &e[..],
        response_ns: row
            .timing
            .as_ref()
            .and_then(|t| t.t_cmd_pub_ns.map(|p| p.saturating_sub(t.t_state_pub_ns))),
    };
    let _ = serde_json::to_writer(
        out,
        &Full {
            columns: Columns(row, Message::Command),
            derived,
        },
    );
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

/// Live counters of the plant (the status service of fuzzyloop status).
// Latency quantiles are upper bucket edges (fuzzyloop_samples::CoarseHistogram::quantile).
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "fuzzyloop.Status")]
struct Status {
    /// status sample number
    seq: u64,
    /// periods so far
    ticks: u64,
    /// periods of the run (0 = until stopped)
    planned_ticks: u64,
    /// deadline misses so far
    misses: u64,
    /// in the safe state (u = 0)
    safe_state: bool,
    /// times the safe state was entered
    safe_state_entries: u64,
    /// command samples the plant refused
    refused_commands: u64,
    /// periods at the drive limit
    drive_limited_periods: u64,
    /// periods over the substep budget
    substep_budget_periods: u64,
    /// response latency p50, state published -> command at plant [ns]
    response_p50_ns: u64,
    /// response latency p99 [ns]
    response_p99_ns: u64,
    /// response latency max [ns]
    response_max_ns: u64,
    /// tick wake-up p50 [ns]
    wakeup_p50_ns: u64,
    /// tick wake-up p99 [ns]
    wakeup_p99_ns: u64,
    /// tick wake-up max [ns]
    wakeup_max_ns: u64,
}

impl From<&LoopStatus> for Status {
    fn from(s: &LoopStatus) -> Self {
        Self {
            seq: s.header.seq,
            ticks: s.ticks,
            planned_ticks: s.planned_ticks,
            misses: s.misses,
            safe_state: s.safe_state != 0,
            safe_state_entries: s.safe_state_entries,
            refused_commands: s.refused_commands,
            drive_limited_periods: s.drive_limited_periods,
            substep_budget_periods: s.substep_budget_periods,
            response_p50_ns: s.response.quantile(0.5),
            response_p99_ns: s.response.quantile(0.99),
            response_max_ns: s.response.max_ns,
            wakeup_p50_ns: s.wakeup.quantile(0.5),
            wakeup_p99_ns: s.wakeup.quantile(0.99),
            wakeup_max_ns: s.wakeup.max_ns,
        }
    }
}

/// The live status message (`fuzzyloop live`): the plant's counters and latency quantiles.
pub fn write_status(out: &mut Vec<u8>, s: &LoopStatus) {
    let _ = serde_json::to_writer(out, &Status::from(s));
}

/// The generator of every schema here: draft 2020-12, describing what is serialized (an
/// optional field left out is not required).
fn generator() -> SchemaGenerator {
    SchemaSettings::draft2020_12()
        .for_serialize()
        .into_generator()
}

/// The schema of a message whose derived fields are `D`: `D`'s derived schema (its name,
/// doc and fields) plus, when `m` is given, a property per column of the table in `m` (the
/// table's names, units and meanings do not depend on n: n = 1's serves every n), and every
/// per-joint array bounded to n items.
fn schema<D: JsonSchema>(m: Option<Message>, n: usize) -> MessageSchema {
    let mut g = generator();
    let mut columns = Vec::new();
    for c in LogRow::<1>::COLUMNS
        .iter()
        .filter(|c| m.is_some_and(|m| m.has(c)))
    {
        let mut p = match c.access {
            Access::Joints { .. } => g.subschema_for::<[f64]>(),
            Access::Float { .. } => g.subschema_for::<f64>(),
            Access::Count { .. } => g.subschema_for::<u64>(),
            Access::Flags { .. } => g.subschema_for::<u32>(),
        };
        let what = if c.unit.is_empty() {
            c.doc.to_string()
        } else {
            format!("{} [{}]", c.doc, c.unit)
        };
        p.insert("description".into(), what.into());
        columns.push((c.name, p, c.always_present(m == Some(Message::Command))));
    }
    let mut root = g.into_root_schema_for::<D>();
    let name = D::schema_name().into_owned();
    let obj = root.ensure_object();
    if let Some(Value::Object(props)) = obj.get_mut("properties") {
        // The table's columns first (its order), then the derived fields.
        let derived = std::mem::take(props);
        for (k, p, _) in &columns {
            props.insert((*k).into(), p.clone().into());
        }
        props.extend(derived);
        for p in props.values_mut() {
            if p["type"] == "array" {
                p["minItems"] = n.into();
                p["maxItems"] = n.into();
            }
        }
    }
    let required = obj
        .entry("required")
        .or_insert_with(|| Value::Array(Vec::new()));
    if let Value::Array(r) = required {
        let derived = std::mem::take(r);
        r.extend(
            columns
                .iter()
                .filter(|(_, _, req)| *req)
                .map(|(k, _, _)| Value::from(*k)),
        );
        r.extend(derived);
    }
    MessageSchema {
        name,
        data: serde_json::to_string(&root).unwrap_or_default(),
    }
}

/// JSON Schema of the state message for n joints.
pub fn state_schema(n: usize) -> MessageSchema {
    schema::<StateDerived>(Some(Message::State), n)
}

/// JSON Schema of the command message for n joints.
pub fn command_schema(n: usize) -> MessageSchema {
    schema::<CommandDerived>(Some(Message::Command), n)
}

/// JSON Schema of the live status message.
pub fn status_schema() -> MessageSchema {
    schema::<Status>(None, 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloop_samples::{CommandSample, StateSample};
    use serde_json::json;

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
        let schema: Value = serde_json::from_str(&state_schema(2).data).unwrap();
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
        let schema: Value = serde_json::from_str(&command_schema(2).data).unwrap();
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
            let derived = match m {
                Message::State => schemars::schema_for!(StateDerived),
                Message::Command => schemars::schema_for!(CommandDerived),
            };
            let derived: Vec<String> = derived.as_value()["properties"]
                .as_object()
                .unwrap()
                .keys()
                .cloned()
                .collect();
            assert!(!derived.is_empty());
            assert_eq!(schema.name, format!("fuzzyloop.{m:?}"));
            let schema: Value = serde_json::from_str(&schema.data).unwrap();
            assert_eq!(schema["title"], format!("fuzzyloop.{m:?}"));
            assert_eq!(
                schema["$schema"],
                "https://json-schema.org/draft/2020-12/schema"
            );
            let props = schema["properties"].as_object().unwrap();
            let mut expected: Vec<&str> = LogRow::<N>::COLUMNS
                .iter()
                .filter(|c| m.has(c))
                .map(|c| c.name)
                .chain(derived.iter().map(String::as_str))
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
        let schema: Value = serde_json::from_str(&status_schema().data).unwrap();
        for (k, _) in v.as_object().unwrap() {
            assert!(
                schema["properties"].get(k).is_some(),
                "status.{k} not in schema"
            );
        }
        let mut required: Vec<&str> = schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap())
            .collect();
        required.sort();
        let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        keys.sort();
        assert_eq!(keys, required, "every field, always");
        assert_eq!(schema["title"], "fuzzyloop.Status");
        assert_eq!(status_schema().name, "fuzzyloop.Status");
        assert_eq!(schema["properties"]["safe_state"]["type"], "boolean");
        assert_eq!(v["safe_state"], false);
        assert_eq!(v["misses"], 4);
        assert_eq!(v["planned_ticks"], 100);
    }
}
