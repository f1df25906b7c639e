//! The wire contract (docs/interop.md) against the code: every layout row of the document, the
//! C header and the Python ctypes mirror equal `offset_of!`/`size_of` of the Rust structs for
//! n = 1, 2, 6; the type names and QoS the document gives are what the code registers with
//! iceoryx2 (read back from a real service). Fails when either side changes alone.

mod common;

use fuzzyloop_ipc::{qos, Domain, Instance, Role, Svc};
use fuzzyloop_samples::{
    type_name, CoarseHistogram, CommandSample, LoopStatus, SampleHeader, StateSample,
    SAMPLE_VERSION,
};
use iceoryx2::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

/// (field path, offset, size, Rust type) of one field.
type Field = (String, usize, usize, String);

fn field_of<T, F>(_: fn(&T) -> &F) -> (usize, String) {
    (
        core::mem::size_of::<F>(),
        core::any::type_name::<F>().into(),
    )
}

macro_rules! fields {
    ($t:ty; $($($f:ident).+),* $(,)?) => {{
        let v: Vec<Field> = vec![$({
            let (size, ty) = field_of::<$t, _>(|s| &s.$($f).+);
            (stringify!($($f).+).replace(' ', ""), core::mem::offset_of!($t, $($f).+), size, ty)
        }),*];
        v
    }};
}

fn header_fields() -> Vec<Field> {
    fields!(SampleHeader; version, dof, seq, t_publish_ns)
}

fn state_fields<const N: usize>() -> Vec<Field> {
    fields!(StateSample<N>;
        header.version, header.dof, header.seq, header.t_publish_ns, t_tick_ns, t_wake_ns,
        position, velocity, friction, applied_command, true_position, true_velocity, flags,
        reserved, misses_total, compute_ns)
}

fn command_fields<const N: usize>() -> Vec<Field> {
    fields!(CommandSample<N>;
        header.version, header.dof, header.seq, header.t_publish_ns, t_state_publish_ns,
        t_receive_ns, compute_ns, publish_index, command, desired_position, desired_velocity,
        filtered_error, compensation, robust_weight_term, robust_approximation_term,
        weight_bound_estimate, approximation_bound_estimate, effective_gain, gain_limit, flags,
        skipped_states)
}

fn status_fields() -> Vec<Field> {
    fields!(LoopStatus;
        header.version, header.dof, header.seq, header.t_publish_ns, ticks, misses, safe_state,
        safe_state_entries, refused_commands, drive_limited_periods, substep_budget_periods,
        planned_ticks, response.below, response.buckets, response.above, response.max_ns,
        wakeup.below, wakeup.buckets, wakeup.above, wakeup.max_ns)
}

/// One struct's fields for n, its size and alignment, under the document's name.
struct Layout {
    doc_name: &'static str,
    c_type: String,
    n: usize,
    fields: Vec<Field>,
    size: usize,
    align: usize,
}

fn layouts_for<const N: usize>() -> Vec<Layout> {
    vec![
        Layout {
            doc_name: "StateSample",
            c_type: format!("fuzzyloop_state_sample_n{N}_t"),
            n: N,
            fields: state_fields::<N>(),
            size: core::mem::size_of::<StateSample<N>>(),
            align: core::mem::align_of::<StateSample<N>>(),
        },
        Layout {
            doc_name: "CommandSample",
            c_type: format!("fuzzyloop_command_sample_n{N}_t"),
            n: N,
            fields: command_fields::<N>(),
            size: core::mem::size_of::<CommandSample<N>>(),
            align: core::mem::align_of::<CommandSample<N>>(),
        },
    ]
}

fn all_layouts() -> Vec<Layout> {
    let mut v = vec![
        Layout {
            doc_name: "SampleHeader",
            c_type: "fuzzyloop_sample_header_t".into(),
            n: 0,
            fields: header_fields(),
            size: core::mem::size_of::<SampleHeader>(),
            align: core::mem::align_of::<SampleHeader>(),
        },
        Layout {
            doc_name: "LoopStatus",
            c_type: "fuzzyloop_loop_status_t".into(),
            n: 0,
            fields: status_fields(),
            size: core::mem::size_of::<LoopStatus>(),
            align: core::mem::align_of::<LoopStatus>(),
        },
    ];
    v.extend(layouts_for::<1>());
    v.extend(layouts_for::<2>());
    v.extend(layouts_for::<6>());
    v
}

fn doc() -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/interop.md");
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `A`, `A + BN` or `BN` at n.
fn eval(expr: &str, n: usize) -> usize {
    expr.split('+')
        .map(|t| {
            let t = t.trim();
            match t.strip_suffix('N') {
                Some(c) => c.trim().parse::<usize>().unwrap_or(1) * n,
                None => t
                    .parse()
                    .unwrap_or_else(|e| panic!("offset expression {expr:?}: {e}")),
            }
        })
        .sum()
}

/// The document's type (`u32`, `f64[N]`, `u64[160]`) as Rust names it, and its size.
fn doc_type(t: &str, n: usize) -> (String, usize) {
    let scalar = |s: &str| match s {
        "u32" => 4,
        "u64" | "f64" => 8,
        other => panic!("unknown type {other:?} in docs/interop.md"),
    };
    match t.split_once('[') {
        Some((base, count)) => {
            let count = count.trim_end_matches(']');
            let c = if count == "N" {
                n
            } else {
                count.parse().expect("array length")
            };
            (format!("[{base}; {c}]"), scalar(base) * c)
        }
        None => (t.to_string(), scalar(t)),
    }
}

/// Rows (offset expr, field, type) and (size expr, alignment) of `<!-- layout: name -->`.
fn doc_layout(doc: &str, name: &str) -> (Vec<(String, String, String)>, String, usize) {
    let marker = format!("<!-- layout: {name} -->");
    let start = doc
        .find(&marker)
        .unwrap_or_else(|| panic!("docs/interop.md has no {marker}"));
    let mut rows = Vec::new();
    let mut lines = doc[start + marker.len()..]
        .lines()
        .skip_while(|l| l.is_empty());
    for l in lines.by_ref() {
        if !l.starts_with('|') {
            break;
        }
        let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
        if cells[0] == "offset" || cells[0].starts_with("---") {
            continue;
        }
        rows.push((
            cells[0].to_string(),
            cells[1].trim_matches('`').to_string(),
            cells[2].to_string(),
        ));
    }
    let size_line = lines
        .find(|l| l.starts_with("Size **"))
        .unwrap_or_else(|| panic!("{name}: no `Size **…** bytes, alignment A.` line"));
    let (size, rest) = size_line["Size **".len()..]
        .split_once("**")
        .expect("Size **expr**");
    let align = rest
        .trim()
        .strip_prefix("bytes, alignment ")
        .and_then(|a| a.trim_end_matches('.').parse().ok())
        .unwrap_or_else(|| panic!("{name}: bad size line {size_line:?}"));
    (rows, size.to_string(), align)
}

#[test]
fn doc_layout_tables_equal_the_rust_structs() {
    let doc = doc();
    let mut checked = 0;
    for l in all_layouts() {
        let (rows, size, align) = doc_layout(&doc, l.doc_name);
        let what = format!("{} (n = {})", l.doc_name, l.n);
        let doc_fields: Vec<Field> = rows
            .iter()
            .map(|(off, f, t)| {
                let (ty, sz) = doc_type(t, l.n);
                (f.clone(), eval(off, l.n), sz, ty)
            })
            .collect();
        for (d, r) in doc_fields.iter().zip(&l.fields) {
            assert_eq!(
                d, r,
                "{what}: docs/interop.md row (left) vs the Rust field (right)"
            );
        }
        assert_eq!(doc_fields.len(), l.fields.len(), "{what}: number of rows");
        assert_eq!(eval(&size, l.n), l.size, "{what}: documented size");
        assert_eq!(align, l.align, "{what}: documented alignment");
        // Every byte is a listed field: a field added to the struct but not to the list
        // (or the document) shows up here.
        assert_eq!(
            l.fields.iter().map(|f| f.2).sum::<usize>(),
            l.size,
            "{what}: fields do not cover the struct"
        );
        checked += doc_fields.len();
    }
    assert!(checked > 100, "only {checked} rows checked");
    assert_eq!(
        core::mem::size_of::<CoarseHistogram>() * 2 + 88,
        core::mem::size_of::<LoopStatus>()
    );
}

#[test]
fn doc_type_names_are_the_registered_ones() {
    let doc = doc();
    let v = SAMPLE_VERSION;
    assert!(doc.contains(&format!(
        "| `fuzzyloop.version` | the sample version, `{v}` |"
    )));
    for (doc_name, n, rust) in [
        ("StateSample", 1, type_name::<StateSample<1>>()),
        ("StateSample", 2, type_name::<StateSample<2>>()),
        ("StateSample", 6, type_name::<StateSample<6>>()),
        ("CommandSample", 1, type_name::<CommandSample<1>>()),
        ("CommandSample", 2, type_name::<CommandSample<2>>()),
        ("CommandSample", 6, type_name::<CommandSample<6>>()),
    ] {
        let pattern = format!("fuzzyloop/{doc_name}/v{v}/n<N>");
        assert!(
            doc.contains(&format!("Type name `{pattern}`")),
            "docs/interop.md lacks `Type name `{pattern}``"
        );
        assert!(doc.contains(&format!("| `{pattern}` |")), "services table");
        assert_eq!(pattern.replace("<N>", &n.to_string()), rust);
    }
    let status = format!("fuzzyloop/LoopStatus/v{v}");
    assert_eq!(type_name::<LoopStatus>(), status);
    assert!(doc.contains(&format!("Type name `{status}`")));
    assert!(doc.contains(&format!("| `{status}` |")));
}

/// The QoS table's value for `setting` (second column).
fn doc_qos(doc: &str, setting: &str) -> String {
    let row = format!("| `{setting}` | ");
    let line = doc
        .lines()
        .find(|l| l.starts_with(&row))
        .unwrap_or_else(|| panic!("docs/interop.md QoS table has no {setting}"));
    line[row.len()..]
        .split('|')
        .next()
        .expect("value")
        .trim()
        .to_string()
}

#[test]
fn registered_services_match_the_doc() {
    let doc = doc();
    // A private domain of this test (the loop's own rules: a 0700 directory of this user).
    let scratch = common::Scratch::new("wire");
    let root = scratch.path().join("ipc");
    {
        use std::os::unix::fs::DirBuilderExt;
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&root)
            .expect("root");
    }
    let domain = Domain::at(&root).expect("domain");
    let inst = Instance::in_domain(&common::instance("wire"), domain.clone()).expect("instance");
    let node = inst.node(Role::Monitor).expect("node");
    let logger_buffer = 1024;
    let _ports = inst
        .logger_ports::<2>(&node, logger_buffer)
        .expect("state and command services");
    let _status = inst.status_subscriber(&node).expect("status service");
    let contract = inst.contract::<2>(logger_buffer);

    let mut seen: BTreeMap<String, (String, usize, usize, [usize; 6], bool)> = BTreeMap::new();
    Svc::list(domain.iceoryx2_config(), |s| {
        let sc = &s.static_details;
        if let iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(
            ps,
        ) = sc.messaging_pattern()
        {
            let p = &ps.message_type_details().payload;
            let u = &ps.message_type_details().user_header;
            assert_eq!(u.size(), 0, "user header is ()");
            seen.insert(
                sc.name().as_str().to_string(),
                (
                    p.type_name().to_string(),
                    p.size(),
                    p.alignment(),
                    [
                        ps.max_publishers(),
                        ps.max_subscribers(),
                        ps.max_nodes(),
                        ps.history_size(),
                        ps.subscriber_max_borrowed_samples(),
                        ps.subscriber_max_buffer_size(),
                    ],
                    ps.has_safe_overflow(),
                ),
            );
        }
        CallbackProgression::Continue
    })
    .expect("list services");

    let num = |s: &str| -> usize { s.parse().unwrap_or_else(|_| panic!("{s:?} is no number")) };
    for svc in contract.services.iter().filter(|s| s.type_name.is_some()) {
        let (tn, size, align, q, overflow) = seen
            .get(&svc.name)
            .unwrap_or_else(|| panic!("{} not registered; found {seen:?}", svc.name));
        assert_eq!(Some(tn.as_str()), svc.type_name, "{}", svc.name);
        assert_eq!((*size, *align), (svc.size, svc.alignment), "{}", svc.name);
        assert_eq!(q[0], num(&doc_qos(&doc, "max_publishers")));
        assert_eq!(q[1], num(&doc_qos(&doc, "max_subscribers")));
        assert_eq!(q[2], num(&doc_qos(&doc, "max_nodes")));
        assert_eq!(q[3], num(&doc_qos(&doc, "history_size")));
        assert_eq!(q[4], num(&doc_qos(&doc, "subscriber_max_borrowed_samples")));
        assert_eq!(q[5], svc.subscriber_max_buffer_size, "{}", svc.name);
        assert_eq!(overflow.to_string(), doc_qos(&doc, "enable_safe_overflow"));
    }
    assert_eq!(
        seen[&format!("fuzzyloop/{}/state", inst.name())].0,
        "fuzzyloop/StateSample/v2/n2"
    );
    assert_eq!(seen[&format!("fuzzyloop/{}/state", inst.name())].3[5], 1024);
    assert_eq!(
        seen[&format!("fuzzyloop/{}/status", inst.name())].3[5],
        qos::STATUS_BUFFER
    );
    let buffers = doc_qos(&doc, "subscriber_max_buffer_size");
    assert!(
        buffers.contains(&format!("at least {}", qos::MIN_STREAM_BUFFER))
            && buffers.contains(&format!("`status`: {}", qos::STATUS_BUFFER)),
        "{buffers}"
    );
    // The domain values a client sets are the ones the loop uses.
    assert_eq!(contract.prefix, domain.prefix());
    assert_eq!(
        contract.root_path,
        format!("{}/", root.display()),
        "root path with a trailing slash"
    );
}

/// Line by line, so that a failure names the first field that differs.
fn assert_lines_eq(got: &str, expected: &str, what: &str) {
    for (g, e) in got.lines().zip(expected.lines()) {
        assert_eq!(g, e, "{what}");
    }
    assert_eq!(
        got.lines().count(),
        expected.lines().count(),
        "{what}: lines"
    );
}

/// `offsetof`/`sizeof` of every field by gcc against clients/c/fuzzyloop.h.
#[test]
fn c_header_layouts_equal_the_rust_structs() {
    assert!(
        common::have("gcc"),
        "gcc is needed to check clients/c/fuzzyloop.h (apt-get install gcc)"
    );
    let scratch = common::Scratch::new("c-header");
    let layouts = all_layouts();
    let mut c = String::from(
        "#include <stdio.h>\n#include \"fuzzyloop.h\"\n#define F(T, f) printf(\"%s %s %zu %zu\\n\", #T, #f, offsetof(T, f), sizeof(((T *)0)->f))\nint main(void) {\n",
    );
    for l in &layouts {
        for f in &l.fields {
            c.push_str(&format!("    F({}, {});\n", l.c_type, f.0));
        }
        c.push_str(&format!(
            "    printf(\"%s size %zu %zu\\n\", \"{t}\", sizeof({t}), _Alignof({t}));\n",
            t = l.c_type
        ));
    }
    c.push_str("    return 0;\n}\n");
    let src = scratch.path().join("layout.c");
    std::fs::write(&src, c).expect("write C");
    let exe = scratch.path().join("layout");
    let include = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/c");
    let out = Command::new("gcc")
        .args(["-std=c11", "-Wall", "-Wextra", "-pedantic", "-Werror", "-I"])
        .arg(&include)
        .arg(&src)
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("gcc");
    assert!(
        out.status.success(),
        "gcc failed on clients/c/fuzzyloop.h:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(&exe).output().expect("run layout");
    assert!(out.status.success());
    let got = String::from_utf8(out.stdout).expect("utf8");
    let mut expected = String::new();
    for l in &layouts {
        for f in &l.fields {
            expected.push_str(&format!("{} {} {} {}\n", l.c_type, f.0, f.1, f.2));
        }
        expected.push_str(&format!("{} size {} {}\n", l.c_type, l.size, l.align));
    }
    assert_lines_eq(&got, &expected, "C header (left) vs Rust (right)");
    // The type names the header spells.
    let h = std::fs::read_to_string(include.join("fuzzyloop.h")).expect("header");
    for needle in [
        "\"fuzzyloop/StateSample/v2/n\" FUZZYLOOP_STR(N)",
        "\"fuzzyloop/CommandSample/v2/n\" FUZZYLOOP_STR(N)",
        "#define FUZZYLOOP_STATUS_TYPE_NAME \"fuzzyloop/LoopStatus/v2\"",
        "#define FUZZYLOOP_SAMPLE_VERSION 2u",
    ] {
        assert!(h.contains(needle), "fuzzyloop.h lacks {needle}");
    }
    assert_eq!(type_name::<StateSample<1>>(), "fuzzyloop/StateSample/v2/n1");
}

/// The Python client's ctypes mirrors (no iceoryx2 needed for this).
#[test]
fn python_ctypes_layouts_equal_the_rust_structs() {
    let layouts = all_layouts();
    let mut py = String::from(
        "import sys, ctypes\nsys.path.insert(0, sys.argv[1])\nimport fuzzyloop_client as fl\n\
         def off(t, path):\n    o = 0\n    for p in path.split('.'):\n        d = getattr(t, p)\n        o += d.offset\n        t = dict(t._fields_)[p]\n    return o, ctypes.sizeof(t)\n",
    );
    for l in &layouts {
        let t = match l.doc_name {
            "SampleHeader" => "fl.SampleHeader".to_string(),
            "LoopStatus" => "fl.LoopStatus".to_string(),
            "StateSample" => format!("fl.state_sample({})", l.n),
            _ => format!("fl.command_sample({})", l.n),
        };
        for f in &l.fields {
            py.push_str(&format!(
                "print('{}', '{}', *off({t}, '{}'))\n",
                l.c_type, f.0, f.0
            ));
        }
        py.push_str(&format!(
            "print('{}', 'size', ctypes.sizeof({t}), ctypes.alignment({t}))\n",
            l.c_type
        ));
        if l.doc_name != "SampleHeader" {
            py.push_str(&format!("print('{}', 'name', {t}.type_name())\n", l.c_type));
        }
    }
    let client_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python");
    let out = Command::new("python3")
        .arg("-c")
        .arg(&py)
        .arg(&client_dir)
        .output()
        .expect("python3 is needed for the Python client");
    assert!(
        out.status.success(),
        "python3 failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut expected = String::new();
    for l in &layouts {
        for f in &l.fields {
            expected.push_str(&format!("{} {} {} {}\n", l.c_type, f.0, f.1, f.2));
        }
        expected.push_str(&format!("{} size {} {}\n", l.c_type, l.size, l.align));
        let name = match (l.doc_name, l.n) {
            ("SampleHeader", _) => continue,
            ("LoopStatus", _) => type_name::<LoopStatus>().to_string(),
            ("StateSample", 1) => type_name::<StateSample<1>>().into(),
            ("StateSample", 2) => type_name::<StateSample<2>>().into(),
            ("StateSample", 6) => type_name::<StateSample<6>>().into(),
            ("CommandSample", 1) => type_name::<CommandSample<1>>().into(),
            ("CommandSample", 2) => type_name::<CommandSample<2>>().into(),
            ("CommandSample", 6) => type_name::<CommandSample<6>>().into(),
            other => panic!("{other:?}"),
        };
        expected.push_str(&format!("{} name {name}\n", l.c_type));
    }
    assert_lines_eq(
        &String::from_utf8_lossy(&out.stdout),
        &expected,
        "Python ctypes (left) vs Rust (right)",
    );
}

/// The flag bits of the document's "State flags" / "Command flags" tables, in order.
fn doc_flags(doc: &str, heading: &str) -> Vec<(String, u32)> {
    let start = doc
        .find(heading)
        .unwrap_or_else(|| panic!("docs/interop.md has no {heading:?}"));
    doc[start..]
        .lines()
        .skip_while(|l| !l.starts_with("| bit |"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (
                cells[2].trim_matches('`').to_string(),
                cells[1].parse().expect("a flag bit"),
            )
        })
        .collect()
}

/// Every flag bit is the same in the document, the Rust constants, the C header and the Python
/// client (a flag added to one of them alone fails here).
#[test]
fn flag_bits_agree_everywhere() {
    use fuzzyloop_samples::*;
    let rust_state: Vec<(String, u32)> = [
        ("COMMAND_MISSED", STATE_FLAG_COMMAND_MISSED),
        ("SAFE_STATE", STATE_FLAG_SAFE_STATE),
        ("DRIVE_LIMITED", STATE_FLAG_DRIVE_LIMITED),
        ("COMMAND_REFUSED", STATE_FLAG_COMMAND_REFUSED),
        ("SUBSTEP_BUDGET", STATE_FLAG_SUBSTEP_BUDGET),
        ("PLANT_FAULT", STATE_FLAG_PLANT_FAULT),
        ("VELOCITY_NOT_SENT", STATE_FLAG_VELOCITY_NOT_SENT),
        ("SENSOR_MODEL", STATE_FLAG_SENSOR_MODEL),
        ("FOREIGN_COMMAND", STATE_FLAG_FOREIGN_COMMAND),
        ("END_OF_RUN", STATE_FLAG_END_OF_RUN),
        ("TICK_OVERDUE", STATE_FLAG_TICK_OVERDUE),
    ]
    .iter()
    .map(|(n, b)| (n.to_string(), *b))
    .collect();
    let rust_command: Vec<(String, u32)> = [
        ("SATURATED", COMMAND_FLAG_SATURATED),
        ("OVER_GAIN_LIMIT", COMMAND_FLAG_OVER_GAIN_LIMIT),
        ("SAFE_ANSWER", COMMAND_FLAG_SAFE_ANSWER),
        ("ADAPTATION_FROZEN", COMMAND_FLAG_ADAPTATION_FROZEN),
        ("EXTERNAL_LAW", COMMAND_FLAG_EXTERNAL_LAW),
    ]
    .iter()
    .map(|(n, b)| (n.to_string(), *b))
    .collect();
    let d = doc();
    assert_eq!(
        doc_flags(&d, "State flags"),
        rust_state,
        "doc vs Rust: state"
    );
    assert_eq!(
        doc_flags(&d, "Command flags"),
        rust_command,
        "doc vs Rust: command"
    );
    // The C header's #defines.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let h = std::fs::read_to_string(root.join("clients/c/fuzzyloop.h")).expect("fuzzyloop.h");
    let c_flags = |prefix: &str| -> Vec<(String, u32)> {
        h.lines()
            .filter_map(|l| l.strip_prefix("#define "))
            .filter_map(|l| l.strip_prefix(prefix))
            .map(|l| {
                let mut it = l.split_whitespace();
                let name = it.next().unwrap_or_default().to_string();
                let v = it.next().unwrap_or_default().trim_end_matches('u');
                (name, v.parse().expect("a flag value"))
            })
            .collect()
    };
    assert_eq!(
        c_flags("FUZZYLOOP_STATE_FLAG_"),
        rust_state,
        "C vs Rust: state"
    );
    assert_eq!(
        c_flags("FUZZYLOOP_COMMAND_FLAG_"),
        rust_command,
        "C vs Rust: command"
    );
    // The Python client's dicts (insertion order is the document's).
    let out = Command::new("python3")
        .arg("-c")
        .arg(
            "import sys\nsys.path.insert(0, sys.argv[1])\nimport fuzzyloop_client as fl\n\
             for n, b in fl.STATE_FLAGS.items(): print('state', n, b)\n\
             for n, b in fl.COMMAND_FLAGS.items(): print('command', n, b)\n",
        )
        .arg(root.join("clients/python"))
        .output()
        .expect("python3 is needed for the Python client");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut expected = String::new();
    for (kind, flags) in [("state", &rust_state), ("command", &rust_command)] {
        for (n, b) in flags {
            expected.push_str(&format!("{kind} {n} {b}\n"));
        }
    }
    assert_lines_eq(
        &String::from_utf8_lossy(&out.stdout),
        &expected,
        "Python flags (left) vs Rust (right)",
    );
}
