//! The log's columns, the one home of their names, order, units and meanings (issue 20,
//! item 4). The CSV header, writer and reader ([`super`]), the MCAP's JSON messages and their
//! JSON Schemas (`fuzzyloop_telemetry`) and docs/log-format.md's column tables (checked by a
//! test) are all made from [`LogRow::COLUMNS`]: adding a column is one entry here (and its
//! field in [`LogRow`]).

use super::{CommandColumns, LogRow, MeasuredColumns, StateColumns, TimingColumns};

/// Which header a column is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    /// Every log: the simulator's columns.
    Core,
    /// With the sensor model on (`q_meas`, `qdot_meas`).
    Measured,
    /// The logger's log only (CLOCK_MONOTONIC times, flags, applied u).
    Timing,
}

/// Which sample a column's value comes from (docs/log-format.md's "from").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The plant's state sample x_k.
    State,
    /// The command sample answering x_k.
    Command,
}

/// When a field of the column may be empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Empty {
    /// Never (the reader refuses a row with it empty).
    Never,
    /// Exactly when the row has no command (missed or lost).
    WithoutCommand,
    /// On its own (an optional value of the row).
    Allowed,
}

/// The JSON messages of the MCAP log a column is a field of (`fuzzyloop_telemetry`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topics {
    /// In the state message.
    pub state: bool,
    /// In the command message.
    pub command: bool,
}

const STATE: Topics = Topics {
    state: true,
    command: false,
};
const COMMAND: Topics = Topics {
    state: false,
    command: true,
};
const BOTH: Topics = Topics {
    state: true,
    command: true,
};

/// How a column's value is read from and stored into a row; the variant is its type.
#[derive(Clone, Copy)]
pub enum Access<const N: usize> {
    /// n floats: one CSV column per joint (`q` for n = 1, `q_1 … q_n` otherwise), a JSON array.
    Joints {
        /// The value, None when the row has none.
        get: fn(&LogRow<N>) -> Option<&[f64; N]>,
        /// Store a value (None: the row has none).
        set: fn(&mut LogRow<N>, Option<[f64; N]>),
    },
    /// One float.
    Float {
        /// The value, None when the row has none.
        get: fn(&LogRow<N>) -> Option<f64>,
        /// Store a value.
        set: fn(&mut LogRow<N>, Option<f64>),
    },
    /// One count or CLOCK_MONOTONIC time [ns].
    Count {
        /// The value, None when the row has none.
        get: fn(&LogRow<N>) -> Option<u64>,
        /// Store a value.
        set: fn(&mut LogRow<N>, Option<u64>),
    },
    /// `STATE_FLAG_*` bits.
    Flags {
        /// The value, None when the row has none.
        get: fn(&LogRow<N>) -> Option<u32>,
        /// Store a value.
        set: fn(&mut LogRow<N>, Option<u32>),
    },
}

/// One column (per-joint ones: n CSV columns) of the log of n = N.
#[derive(Clone, Copy)]
pub struct Column<const N: usize> {
    /// Name in the CSV header (the base name of a per-joint column) and in the JSON messages.
    pub name: &'static str,
    /// Unit ("" when dimensionless).
    pub unit: &'static str,
    /// What it is (docs/log-format.md's "meaning", the JSON Schema's description).
    pub doc: &'static str,
    /// Which header has it.
    pub group: Group,
    /// Where its value comes from.
    pub source: Source,
    /// When its fields may be empty.
    pub empty: Empty,
    /// The MCAP messages it is in.
    pub topics: Topics,
    /// Its type, getter and setter.
    pub access: Access<N>,
}

impl<const N: usize> Column<N> {
    /// Whether the header of a log with `timing`, `measured` columns has it.
    pub fn in_header(&self, timing: bool, measured: bool) -> bool {
        match self.group {
            Group::Core => true,
            Group::Measured => measured,
            Group::Timing => timing,
        }
    }

    /// CSV fields it spans: n for a per-joint column, else 1.
    pub fn width(&self) -> usize {
        match self.access {
            Access::Joints { .. } => N,
            _ => 1,
        }
    }

    /// Name of its field `j` (0-based) in the CSV header: `q` for n = 1, `q_{j+1}` otherwise.
    pub fn field_name(&self, j: usize) -> String {
        if self.width() == 1 {
            self.name.to_string()
        } else {
            format!("{}_{}", self.name, j + 1)
        }
    }

    /// Whether every row of a log with it has a value in it (the JSON Schema's `required`,
    /// for the command message when `with_command`).
    pub fn always_present(&self, with_command: bool) -> bool {
        self.group == Group::Core
            && match self.empty {
                Empty::Never => true,
                Empty::WithoutCommand => with_command,
                Empty::Allowed => false,
            }
    }
}

/// The part of `r` a column of that part reads (None when the row has none).
fn cmd<const N: usize>(r: &LogRow<N>) -> Option<&CommandColumns<N>> {
    r.command.as_ref()
}
fn tim<const N: usize>(r: &LogRow<N>) -> Option<&TimingColumns<N>> {
    r.timing.as_ref()
}
fn mea<const N: usize>(r: &LogRow<N>) -> Option<&MeasuredColumns<N>> {
    r.measured.as_ref()
}
// The setters write into parts the reader created whole ([`LogRow::blank`]); a part the row
// does not have is left alone.
fn cmd_mut<const N: usize>(r: &mut LogRow<N>) -> Option<&mut CommandColumns<N>> {
    r.command.as_mut()
}
fn tim_mut<const N: usize>(r: &mut LogRow<N>) -> Option<&mut TimingColumns<N>> {
    r.timing.as_mut()
}
fn mea_mut<const N: usize>(r: &mut LogRow<N>) -> Option<&mut MeasuredColumns<N>> {
    r.measured.as_mut()
}

/// A per-joint column of the state (never empty).
macro_rules! state_joints {
    ($name:literal, $unit:literal, $doc:literal, $field:ident) => {
        Column {
            name: $name,
            unit: $unit,
            doc: $doc,
            group: Group::Core,
            source: Source::State,
            empty: Empty::Never,
            topics: STATE,
            access: Access::Joints {
                get: |r| Some(&r.state.$field),
                set: |r, v| {
                    if let Some(v) = v {
                        r.state.$field = v;
                    }
                },
            },
        }
    };
}

/// A per-joint column of the command (empty without one).
macro_rules! command_joints {
    ($name:literal, $unit:literal, $doc:literal, $field:ident) => {
        Column {
            name: $name,
            unit: $unit,
            doc: $doc,
            group: Group::Core,
            source: Source::Command,
            empty: Empty::WithoutCommand,
            topics: COMMAND,
            access: Access::Joints {
                get: |r| cmd(r).map(|c| &c.$field),
                set: |r, v| {
                    if let (Some(c), Some(v)) = (cmd_mut(r), v) {
                        c.$field = v;
                    }
                },
            },
        }
    };
}

/// A scalar column of the command (empty without one).
macro_rules! command_float {
    ($name:literal, $unit:literal, $doc:literal, $field:ident) => {
        Column {
            name: $name,
            unit: $unit,
            doc: $doc,
            group: Group::Core,
            source: Source::Command,
            empty: Empty::WithoutCommand,
            topics: COMMAND,
            access: Access::Float {
                get: |r| cmd(r).map(|c| c.$field),
                set: |r, v| {
                    if let (Some(c), Some(v)) = (cmd_mut(r), v) {
                        c.$field = v;
                    }
                },
            },
        }
    };
}

/// A CLOCK_MONOTONIC time or duration of the timing columns; with `optional`, of an `Option`
/// field (empty without a command).
macro_rules! timing_ns {
    ($name:literal, $doc:literal, $field:ident, $topics:expr, $source:expr) => {
        Column {
            name: $name,
            unit: "ns",
            doc: $doc,
            group: Group::Timing,
            source: $source,
            empty: Empty::Never,
            topics: $topics,
            access: Access::Count {
                get: |r| tim(r).map(|t| t.$field),
                set: |r, v| {
                    if let (Some(t), Some(v)) = (tim_mut(r), v) {
                        t.$field = v;
                    }
                },
            },
        }
    };
    ($name:literal, $doc:literal, $field:ident, $topics:expr, $source:expr, optional) => {
        Column {
            name: $name,
            unit: "ns",
            doc: $doc,
            group: Group::Timing,
            source: $source,
            empty: Empty::Allowed,
            topics: $topics,
            access: Access::Count {
                get: |r| tim(r).and_then(|t| t.$field),
                set: |r, v| {
                    if let Some(t) = tim_mut(r) {
                        t.$field = v;
                    }
                },
            },
        }
    };
}

impl<const N: usize> LogRow<N> {
    /// The columns of the log of n = N, in CSV order (each header is those of its groups,
    /// in this order).
    pub const COLUMNS: &'static [Column<N>] = &[
        Column {
            name: "k",
            unit: "",
            doc: "period number (the plant's sequence number; 0 at the first tick)",
            group: Group::Core,
            source: Source::State,
            empty: Empty::Never,
            topics: BOTH,
            access: Access::Count {
                get: |r| Some(r.k),
                set: |r, v| r.k = v.unwrap_or(r.k),
            },
        },
        Column {
            name: "t",
            unit: "s",
            doc: "t_k = k·Ts, the nominal time of the period (not a clock reading)",
            group: Group::Core,
            source: Source::State,
            empty: Empty::Never,
            topics: BOTH,
            access: Access::Float {
                get: |r| Some(r.t),
                set: |r, v| r.t = v.unwrap_or(r.t),
            },
        },
        command_joints!("q_d", "rad", "desired position q_d(t_k)", q_d),
        command_joints!("qdot_d", "rad/s", "desired velocity q̇_d(t_k)", qdot_d),
        state_joints!(
            "q",
            "rad",
            "position q_k (the emulator's truth; with the sensor model on, what was sent is `q_meas`)",
            q
        ),
        state_joints!("qdot", "rad/s", "velocity q̇_k (the emulator's truth)", qdot),
        command_joints!(
            "u",
            "N·m",
            "the law's output for x_k, after its output limit",
            u
        ),
        state_joints!(
            "friction",
            "N·m",
            "the emulator's friction F(x_k) (the paper's motor: LuGre, eq. (5.4))",
            friction
        ),
        command_joints!(
            "compensation",
            "N·m",
            "W0 ξ + u_W + u_ε of the robust law; 0 for the baseline",
            compensation
        ),
        command_joints!("s", "rad/s", "filtered error s (4.1)", s),
        command_float!("rho_hat", "", "ρ̂_k (4.21)", rho_hat),
        command_float!("eps_hat", "", "ε̂_k (4.22)", eps_hat),
        command_float!(
            "effective_gain",
            "",
            "linearised loop gain at s = 0 (paper.md §4)",
            effective_gain
        ),
        Column {
            name: "q_meas",
            unit: "rad",
            doc: "the position the sensor sent (what the controller saw)",
            group: Group::Measured,
            source: Source::State,
            empty: Empty::Never,
            topics: STATE,
            access: Access::Joints {
                get: |r| mea(r).map(|m| &m.q),
                set: |r, v| {
                    if let (Some(m), Some(v)) = (mea_mut(r), v) {
                        m.q = v;
                    }
                },
            },
        },
        Column {
            name: "qdot_meas",
            unit: "rad/s",
            doc: "the velocity the sensor sent (empty without a tachometer, `plant.sensor.velocity = \"none\"`)",
            group: Group::Measured,
            source: Source::State,
            empty: Empty::Allowed,
            topics: STATE,
            access: Access::Joints {
                get: |r| mea(r).and_then(|m| m.qdot.as_ref()),
                set: |r, v| {
                    if let Some(m) = mea_mut(r) {
                        m.qdot = v;
                    }
                },
            },
        },
        timing_ns!(
            "t_tick_ns",
            "scheduled tick t_k of the plant's absolute timer",
            t_tick_ns,
            STATE,
            Source::State
        ),
        timing_ns!(
            "t_wake_ns",
            "when the plant actually woke for t_k (wake-up latency = `t_wake_ns − t_tick_ns`)",
            t_wake_ns,
            STATE,
            Source::State
        ),
        timing_ns!(
            "t_state_pub_ns",
            "when the plant published x_k",
            t_state_pub_ns,
            BOTH,
            Source::State
        ),
        timing_ns!(
            "t_ctrl_recv_ns",
            "when the controller had x_k in hand (empty without a command)",
            t_ctrl_recv_ns,
            COMMAND,
            Source::Command,
            optional
        ),
        timing_ns!(
            "t_cmd_pub_ns",
            "when the controller published the command (empty without a command)",
            t_cmd_pub_ns,
            COMMAND,
            Source::Command,
            optional
        ),
        timing_ns!(
            "ctrl_compute_ns",
            "the law's compute time for x_k, a duration (empty without a command)",
            ctrl_compute_ns,
            COMMAND,
            Source::Command,
            optional
        ),
        Column {
            name: "plant_flags",
            unit: "bits",
            doc: "`STATE_FLAG_*` bits of x_k (docs/log-format.md, \"`plant_flags` bits\")",
            group: Group::Timing,
            source: Source::State,
            empty: Empty::Never,
            topics: STATE,
            access: Access::Flags {
                get: |r| tim(r).map(|t| t.plant_flags),
                set: |r, v| {
                    if let (Some(t), Some(v)) = (tim_mut(r), v) {
                        t.plant_flags = v;
                    }
                },
            },
        },
        Column {
            name: "applied_u",
            unit: "N·m",
            doc: "the u the plant applied over [t_{k−1}, t_k) (held, zero in the safe state, clamped at the drive limit)",
            group: Group::Timing,
            source: Source::State,
            empty: Empty::Never,
            topics: STATE,
            access: Access::Joints {
                get: |r| tim(r).map(|t| &t.applied_u),
                set: |r, v| {
                    if let (Some(t), Some(v)) = (tim_mut(r), v) {
                        t.applied_u = v;
                    }
                },
            },
        },
    ];

    /// The columns of the header of a log with `timing`, `measured` columns, in order.
    pub fn columns(timing: bool, measured: bool) -> impl Iterator<Item = &'static Column<N>> {
        Self::COLUMNS
            .iter()
            .filter(move |c| c.in_header(timing, measured))
    }

    /// A row of zeros with the parts of a log with `timing`, `measured` columns and a
    /// command, for the reader's setters to fill.
    pub(super) fn blank(timing: bool, measured: bool) -> Self {
        let z = [0.0; N];
        Self {
            k: 0,
            t: 0.0,
            state: StateColumns {
                q: z,
                qdot: z,
                friction: z,
            },
            measured: measured.then_some(MeasuredColumns { q: z, qdot: None }),
            command: Some(CommandColumns {
                q_d: z,
                qdot_d: z,
                u: z,
                compensation: z,
                s: z,
                rho_hat: 0.0,
                eps_hat: 0.0,
                effective_gain: 0.0,
            }),
            timing: timing.then_some(TimingColumns {
                t_tick_ns: 0,
                t_wake_ns: 0,
                t_state_pub_ns: 0,
                t_ctrl_recv_ns: None,
                t_cmd_pub_ns: None,
                ctrl_compute_ns: None,
                plant_flags: 0,
                applied_u: z,
            }),
        }
    }
}

/// docs/log-format.md's table of the columns of `group`:
/// `| column | unit | from | MCAP | meaning |`, MCAP being the message(s) with the field.
pub fn markdown_table<const N: usize>(group: Group) -> String {
    let mut out =
        String::from("| column | unit | from | MCAP | meaning |\n|---|---|---|---|---|\n");
    for c in LogRow::<N>::COLUMNS.iter().filter(|c| c.group == group) {
        let unit = if c.unit.is_empty() { "–" } else { c.unit };
        let from = match c.source {
            Source::State => "state",
            Source::Command => "command",
        };
        let mcap = match (c.topics.state, c.topics.command) {
            (true, true) => "both",
            (true, false) => "state",
            (false, true) => "command",
            (false, false) => "–",
        };
        out += &format!("| `{}` | {unit} | {from} | {mcap} | {} |\n", c.name, c.doc);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::{log_header_with, read_log, write_log_row};
    use fuzzyloop_samples::{
        CommandSample, StateSample, STATE_FLAG_SENSOR_MODEL, STATE_FLAG_VELOCITY_NOT_SENT,
    };

    /// Rows of every shape a log of n = N has (with and without command, timing, measured
    /// columns, tachometer), with a distinct value in every field.
    fn rows<const N: usize>(timing: bool, measured: bool) -> Vec<LogRow<N>> {
        let mut out = Vec::new();
        for k in 0..4u64 {
            let x = k as f64 + 0.5;
            let mut s = StateSample::<N>::zeroed(k);
            s.header.t_publish_ns = 1_000 * k + 5;
            s.t_tick_ns = 1_000 * k;
            s.t_wake_ns = 1_000 * k + 1;
            s.true_position = core::array::from_fn(|j| x + j as f64 / 7.0);
            s.true_velocity = core::array::from_fn(|j| -x - j as f64 / 3.0);
            s.friction = core::array::from_fn(|j| 1e-9 * (x + j as f64));
            s.applied_command = core::array::from_fn(|j| 2.0 * x + j as f64);
            s.position = core::array::from_fn(|j| x + 0.1 + j as f64);
            s.velocity = core::array::from_fn(|j| x + 0.2 + j as f64);
            if measured {
                s.flags |= STATE_FLAG_SENSOR_MODEL;
                if k == 2 {
                    s.flags |= STATE_FLAG_VELOCITY_NOT_SENT;
                }
            }
            let mut c = CommandSample::<N>::zeroed(k);
            c.header.t_publish_ns = 1_000 * k + 9;
            c.t_receive_ns = 1_000 * k + 6;
            c.compute_ns = 3;
            c.desired_position = core::array::from_fn(|j| x * 3.0 + j as f64);
            c.desired_velocity = core::array::from_fn(|j| x * 4.0 + j as f64);
            c.command = core::array::from_fn(|j| x * 5.0 + j as f64);
            c.compensation = core::array::from_fn(|j| x * 6.0 + j as f64);
            c.filtered_error = core::array::from_fn(|j| x * 7.0 + j as f64);
            c.weight_bound_estimate = x / 3.0;
            c.approximation_bound_estimate = x / 9.0;
            c.effective_gain = x * 11.0;
            let c = (k != 1).then_some(&c);
            let r = LogRow::from_samples(1e-3, &s, c);
            out.push(if timing { r.with_timing(&s, c) } else { r });
        }
        out
    }

    /// The header, the writer's rows and the reader all follow the table: every column's
    /// fields are where the table puts them, and a written log reads back equal.
    fn agree<const N: usize>() {
        for (timing, measured) in [(false, false), (true, false), (false, true), (true, true)] {
            let header = log_header_with::<N>(timing, measured);
            let names: Vec<&str> = header.split(',').collect();
            let cols: Vec<_> = LogRow::<N>::columns(timing, measured).collect();
            let expected: Vec<String> = cols
                .iter()
                .flat_map(|c| (0..c.width()).map(|j| c.field_name(j)))
                .collect();
            assert_eq!(names, expected, "n = {N}, {timing} {measured}");
            let rows = rows::<N>(timing, measured);
            let mut text = format!("{header}\n");
            for r in &rows {
                let mut line = Vec::new();
                write_log_row(&mut line, r).unwrap();
                let line = String::from_utf8(line).unwrap();
                let fields: Vec<&str> = line.trim_end().split(',').collect();
                assert_eq!(fields.len(), names.len(), "{line}");
                // Each field is the table's getter's value of its column, empty when None.
                let mut at = 0;
                for c in &cols {
                    for j in 0..c.width() {
                        let want = match c.access {
                            Access::Joints { get, .. } => get(r).map(|v| v[j].to_string()),
                            Access::Float { get, .. } => get(r).map(|v| v.to_string()),
                            Access::Count { get, .. } => get(r).map(|v| v.to_string()),
                            Access::Flags { get, .. } => get(r).map(|v| v.to_string()),
                        };
                        assert_eq!(fields[at], want.unwrap_or_default(), "{}", names[at]);
                        at += 1;
                    }
                }
                text += &line;
            }
            let dir = std::env::temp_dir().join(format!(
                "fuzzyloop-schema-{}-{N}-{timing}-{measured}",
                std::process::id()
            ));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join("log.csv");
            std::fs::write(&path, &text).unwrap();
            let back = read_log::<N>(&path).unwrap();
            let _ = std::fs::remove_dir_all(&dir);
            assert_eq!(back, rows, "n = {N}, {timing} {measured}");
            assert!(back[1].command.is_none() && back[0].command.is_some());
            if measured {
                assert!(back[2].measured.is_some_and(|m| m.qdot.is_none()));
            }
        }
    }

    #[test]
    fn header_writer_and_reader_follow_the_table() {
        agree::<1>();
        agree::<2>();
        agree::<6>();
    }

    /// The table as JSON: clients/python ships it (`fuzzyloop_client/columns.json`, the
    /// units and meanings of `fuzzyloop_client.read_run`), so it must be this table.
    fn columns_json() -> String {
        let cols: Vec<serde_json::Value> = LogRow::<1>::COLUMNS
            .iter()
            .map(|c| {
                let kind = match c.access {
                    Access::Joints { .. } | Access::Float { .. } => "float",
                    Access::Count { .. } => "count",
                    Access::Flags { .. } => "flags",
                };
                let group = match c.group {
                    Group::Core => "core",
                    Group::Measured => "measured",
                    Group::Timing => "timing",
                };
                let empty = match c.empty {
                    Empty::Never => "never",
                    Empty::WithoutCommand => "without_command",
                    Empty::Allowed => "allowed",
                };
                serde_json::json!({
                    "name": c.name,
                    "unit": c.unit,
                    "per_joint": matches!(c.access, Access::Joints { .. }),
                    "type": kind,
                    "group": group,
                    "empty": empty,
                    "doc": c.doc,
                })
            })
            .collect();
        let doc = serde_json::json!({
            "generated_from": "crates/engine/src/log/schema.rs LogRow::COLUMNS",
            "columns": cols,
        });
        serde_json::to_string_pretty(&doc).unwrap() + "\n"
    }

    #[test]
    fn the_python_clients_columns_are_the_table() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../clients/python/fuzzyloop_client/columns.json");
        let want = columns_json();
        if std::env::var_os("FUZZYLOOP_BLESS").is_some() {
            std::fs::write(&path, &want).unwrap();
        }
        let got = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            got == want,
            "{} is not LogRow::COLUMNS; regenerate it: FUZZYLOOP_BLESS=1 cargo test --release \
             -p fuzzyloop-engine the_python_clients_columns",
            path.display()
        );
    }

    #[test]
    fn names_are_unique_and_the_docs_tables_are_the_table() {
        let names: Vec<String> = LogRow::<2>::columns(true, true)
            .flat_map(|c| (0..c.width()).map(|j| c.field_name(j)))
            .collect();
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "{names:?}");
        let doc = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/log-format.md"),
        )
        .unwrap();
        for g in [Group::Core, Group::Measured, Group::Timing] {
            let table = markdown_table::<1>(g);
            assert!(
                doc.contains(&table),
                "docs/log-format.md lacks the table of {g:?} columns (paste it):\n{table}"
            );
        }
    }
}
