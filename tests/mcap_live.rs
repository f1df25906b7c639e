//! Interop with Foxglove / PlotJuggler tooling (issue 12, part B), on real runs of the three
//! processes over iceoryx2: the MCAP log read back by an independent reader (the `mcap`
//! package from PyPI) holds every period, its schemas, and the CSV's values; `fuzzyloop live`
//! serves the Foxglove WebSocket protocol to a client speaking it (the `websockets` package)
//! during a run, and so does Foxglove's own client library (`@foxglove/ws-protocol` from npm,
//! tests/js). `.ci/run` installs the packages; without them these tests fail, naming the
//! command that installs them.

mod common;

use common::*;
use fuzzyloop_engine::LogRow;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const T: Duration = Duration::from_secs(90);

fn py_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/py")
        .join(name)
}

/// The Python module `module` (pip package `package`) must be importable: a missing one fails
/// the test with the command that installs it.
fn need_python(module: &str, package: &str) {
    let ok = Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    assert!(
        ok,
        "the Python package {package:?} is missing: run `python3 -m pip install {package}` (.ci/run does)"
    );
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap_or_else(|| panic!("not a number: {x}")))
        .collect()
}

/// The state message's values are the CSV row's (the same f64s: both print shortest
/// round-trip forms), its log time the state's publish time.
fn assert_state_is_row(m: &Value, log_time: u64, r: &LogRow<1>) {
    let t = r.timing.expect("HIL rows have timing");
    assert_eq!(m["k"].as_u64(), Some(r.k), "{m}");
    assert_eq!(m["t"].as_f64(), Some(r.t), "k = {}", r.k);
    assert_eq!(f64s(&m["q"]), r.state.q, "k = {}", r.k);
    assert_eq!(f64s(&m["qdot"]), r.state.qdot, "k = {}", r.k);
    assert_eq!(f64s(&m["friction"]), r.state.friction, "k = {}", r.k);
    assert_eq!(f64s(&m["applied_u"]), t.applied_u, "k = {}", r.k);
    assert_eq!(m["plant_flags"].as_u64(), Some(u64::from(t.plant_flags)));
    assert_eq!(m["t_tick_ns"].as_u64(), Some(t.t_tick_ns));
    assert_eq!(m["t_wake_ns"].as_u64(), Some(t.t_wake_ns));
    assert_eq!(m["t_state_pub_ns"].as_u64(), Some(t.t_state_pub_ns));
    assert_eq!(log_time, t.t_state_pub_ns, "state log time, k = {}", r.k);
}

fn assert_command_is_row(m: &Value, log_time: u64, r: &LogRow<1>) {
    let c = r.command.expect("a row with a command");
    let t = r.timing.expect("HIL rows have timing");
    assert_eq!(m["k"].as_u64(), Some(r.k), "{m}");
    assert_eq!(f64s(&m["q_d"]), c.q_d, "k = {}", r.k);
    assert_eq!(f64s(&m["qdot_d"]), c.qdot_d, "k = {}", r.k);
    assert_eq!(f64s(&m["u"]), c.u, "k = {}", r.k);
    assert_eq!(f64s(&m["compensation"]), c.compensation, "k = {}", r.k);
    assert_eq!(f64s(&m["s"]), c.s, "k = {}", r.k);
    assert_eq!(m["rho_hat"].as_f64(), Some(c.rho_hat), "k = {}", r.k);
    assert_eq!(m["eps_hat"].as_f64(), Some(c.eps_hat), "k = {}", r.k);
    assert_eq!(m["effective_gain"].as_f64(), Some(c.effective_gain));
    assert_eq!(m["t_cmd_pub_ns"].as_u64(), t.t_cmd_pub_ns);
    assert_eq!(m["ctrl_compute_ns"].as_u64(), t.ctrl_compute_ns);
    assert_eq!(
        Some(log_time),
        t.t_cmd_pub_ns,
        "command log time, k = {}",
        r.k
    );
}

#[test]
fn mcap_log_read_by_python_mcap_has_every_period_the_schemas_and_the_csv_values() {
    need_python("mcap", "mcap");
    let dir = Scratch::new("mcap");
    let inst = instance("mcap");
    // Small segments: several CSV + MCAP pairs, rotated at the same rows.
    let cfg = dir.path().join("both.toml");
    std::fs::write(&cfg, "[logging]\nformat = \"both\"\nrotate_size = 200000\n").unwrap();
    let out = dir.path().join("out");
    run_ok(
        loop_run(&bin("fuzzyloop"), &inst, "2s", &out)
            .arg("--config")
            .arg(&cfg),
        T,
    );
    let run_dir = run_dir_in(&out);
    let segments = fuzzyloop_engine::log_segments(&run_dir).unwrap();
    assert!(segments.len() >= 3, "{segments:?}");
    let mcaps: Vec<PathBuf> = segments.iter().map(|p| p.with_extension("mcap")).collect();
    for m in &mcaps {
        assert!(m.exists(), "{} missing", m.display());
    }
    // Into a file: the output is larger than a pipe holds.
    let read = dir.path().join("mcap.jsonl");
    run_ok(
        Command::new("python3")
            .arg(py_script("read_mcap.py"))
            .arg(&read)
            .args(&mcaps),
        T,
    );
    let files: Vec<Value> = std::fs::read_to_string(&read)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(files.len(), mcaps.len());

    let rows = fuzzyloop_engine::read_run_log::<1>(&run_dir).unwrap();
    let plant = read_json(&run_dir.join("plant.json"));
    let published = plant["states_published"].as_u64().unwrap();
    // Every period of the run is in the CSV (one row per k) ...
    assert_eq!(
        rows.iter().map(|r| r.k).collect::<Vec<_>>(),
        (0..published).collect::<Vec<_>>()
    );
    let mut states = Vec::new();
    let mut commands = std::collections::BTreeMap::new();
    for (f, csv) in files.iter().zip(&segments) {
        // ... each MCAP was finished (summary + footer) and read whole, with both schemas,
        assert_eq!(f["footer"], true, "{}", f["file"]);
        assert_eq!(f["truncated"], false, "{}", f["file"]);
        assert_eq!(f["whole_records"], true, "{}", f["file"]);
        for (name, props) in [("fuzzyloop.State", "q"), ("fuzzyloop.Command", "rho_hat")] {
            let s = &f["schemas"][name];
            assert_eq!(s["encoding"], "jsonschema", "{name} in {}", f["file"]);
            let schema: Value = serde_json::from_str(s["data"].as_str().unwrap()).unwrap();
            assert!(schema["properties"][props].is_object(), "{schema}");
        }
        let topics: Vec<(String, String)> = f["channels"]
            .as_object()
            .unwrap()
            .values()
            .map(|c| {
                assert_eq!(c["encoding"], "json");
                (
                    c["topic"].as_str().unwrap().to_string(),
                    c["schema"].as_str().unwrap().to_string(),
                )
            })
            .collect();
        assert!(topics.contains(&(format!("/fuzzyloop/{inst}/state"), "fuzzyloop.State".into())));
        assert!(topics.contains(&(
            format!("/fuzzyloop/{inst}/command"),
            "fuzzyloop.Command".into()
        )));
        let state_channel = f["channels"]
            .as_object()
            .unwrap()
            .iter()
            .find(|(_, c)| c["schema"] == "fuzzyloop.State")
            .map(|(id, _)| id.parse::<u64>().unwrap())
            .unwrap();
        // ... and holds the rows of its own CSV segment.
        let csv_rows = std::fs::read_to_string(csv).unwrap().lines().count() - 1;
        let mut here = 0;
        for m in f["messages"].as_array().unwrap() {
            let (ch, seq, time, payload) = (
                m[0].as_u64().unwrap(),
                m[1].as_u64().unwrap(),
                m[2].as_u64().unwrap(),
                &m[3],
            );
            assert_eq!(Some(seq), payload["k"].as_u64(), "sequence = k");
            if ch == state_channel {
                here += 1;
                states.push((time, payload.clone()));
            } else {
                assert!(
                    commands.insert(seq, (time, payload.clone())).is_none(),
                    "two commands for k = {seq}"
                );
            }
        }
        assert_eq!(here, csv_rows, "{} vs {}", f["file"], csv.display());
    }
    assert_eq!(states.len(), rows.len(), "one state message per period");
    let with_command = rows.iter().filter(|r| r.command.is_some()).count();
    assert_eq!(
        commands.len(),
        with_command,
        "one command message per row with a command"
    );
    assert!(
        with_command > rows.len() * 9 / 10,
        "{with_command} of {}",
        rows.len()
    );
    for (r, (time, m)) in rows.iter().zip(&states) {
        assert_state_is_row(m, *time, r);
        match (r.command, commands.get(&r.k)) {
            (Some(_), Some((time, m))) => assert_command_is_row(m, *time, r),
            (None, None) => {}
            (c, m) => panic!("k = {}: CSV command {c:?}, MCAP command {m:?}", r.k),
        }
    }
    // The logger accounts for the MCAP as for the CSV.
    let logger = read_json(&run_dir.join("logger.json"));
    assert_eq!(logger["mcap_rows"].as_u64(), Some(rows.len() as u64));
    assert_eq!(
        logger["mcap_segments"].as_array().map(|a| a.len()),
        Some(segments.len())
    );
    assert_eq!(services_of(&inst), Vec::<String>::new());
}

/// A free TCP port on the loopback (bound, then released for the live view).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

#[test]
fn live_view_serves_the_foxglove_protocol_with_increasing_periods_during_a_run() {
    need_python("websockets", "websockets");
    let dir = Scratch::new("live");
    let inst = instance("live");
    let port = free_port();
    let out = dir.path().join("out");
    // Two terminals, as docs/foxglove.md says: the loop, and the live view beside it.
    let live = Guarded::spawn(
        Command::new(bin("fuzzyloop"))
            .args(["live", "--instance", &inst, "--duration", "30s"])
            .args(["--port", &port.to_string()]),
    );
    let run = Guarded::spawn(&mut loop_run(&bin("fuzzyloop"), &inst, "5s", &out));
    let got = dir.path().join("client.json");
    run_ok(
        Command::new("python3")
            .arg(py_script("foxglove_client.py"))
            .arg(&got)
            .args([format!("ws://127.0.0.1:{port}"), "300".into(), "20".into()]),
        T,
    );
    let v: Value = serde_json::from_slice(&std::fs::read(&got).unwrap()).unwrap();
    assert_eq!(v["subprotocol"], "foxglove.websocket.v1");
    assert_eq!(v["hello"][0]["op"], "serverInfo", "{}", v["hello"]);
    let adv = &v["hello"][1];
    assert_eq!(adv["op"], "advertise");
    let topics: Vec<&str> = adv["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            assert_eq!(c["encoding"], "json");
            assert_eq!(c["schemaEncoding"], "jsonschema");
            let s: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
            assert_eq!(s["type"], "object");
            c["topic"].as_str().unwrap()
        })
        .collect();
    for what in ["state", "command", "status"] {
        assert!(
            topics.contains(&format!("/fuzzyloop/{inst}/{what}").as_str()),
            "{topics:?}"
        );
    }
    let got = &v["got"];
    let states = got["state"].as_array().unwrap();
    let commands = got["command"].as_array().unwrap();
    assert!(states.len() >= 300, "{} states", states.len());
    assert!(commands.len() >= 300, "{} commands", commands.len());
    assert!(!got["status"].as_array().unwrap().is_empty(), "no status");
    // messageData (opcode 1) of the client's subscription (the client's id: 100 + channel
    // id), periods strictly increasing.
    let sub_of = |what: &str| {
        adv["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == format!("/fuzzyloop/{inst}/{what}"))
            .and_then(|c| c["id"].as_u64())
            .map(|id| 100 + id)
            .unwrap()
    };
    for (list, sub) in [(states, sub_of("state")), (commands, sub_of("command"))] {
        let ks: Vec<u64> = list
            .iter()
            .map(|m| {
                assert_eq!(m["op"], 1);
                assert_eq!(m["sub"], sub);
                m["payload"]["k"].as_u64().unwrap()
            })
            .collect();
        assert!(ks.windows(2).all(|w| w[0] < w[1]), "not increasing: {ks:?}");
    }
    // The state's timestamp is its publish time; response latency and misses are there.
    for m in states {
        assert_eq!(m["time"], m["payload"]["t_state_pub_ns"]);
    }
    assert!(commands[0]["payload"]["response_ns"].as_u64().is_some());
    assert!(got["status"][0]["payload"]["misses"].as_u64().is_some());
    let o = run.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    // What the live view sent is what the logger logged for the same periods.
    let rows = fuzzyloop_engine::read_run_log::<1>(&run_dir_in(&out)).unwrap();
    let row = |m: &Value| {
        let k = m["payload"]["k"].as_u64().unwrap();
        rows.iter()
            .find(|r| r.k == k)
            .unwrap_or_else(|| panic!("k = {k} not logged"))
    };
    for m in states {
        assert_state_is_row(&m["payload"], m["time"].as_u64().unwrap(), row(m));
    }
    for m in commands {
        assert_command_is_row(&m["payload"], m["time"].as_u64().unwrap(), row(m));
    }
    live.signal(libc::SIGTERM);
    let o = live.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("fuzzyloop live: states"),
        "{}",
        stderr(&o)
    );
}

/// Foxglove's own client library (`@foxglove/ws-protocol` from npm, its `FoxgloveClient`,
/// installed into tests/js by `.ci/run`) connects to `fuzzyloop live` during a run: it takes
/// the serverInfo, the three channels with their JSON Schemas, the loop's parameters
/// (read-only), and messageData at the loop's rate with k increasing, the values the logger
/// logged.
#[test]
fn foxglove_s_own_client_reads_the_live_view_during_a_run() {
    let js = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/js");
    if !have("node") {
        return skip("node (Node.js 20, for @foxglove/ws-protocol)");
    }
    if !js.join("node_modules/@foxglove/ws-protocol").is_dir() {
        return skip("the npm package @foxglove/ws-protocol: run `npm install --prefix tests/js`");
    }
    let dir = Scratch::new("livejs");
    let inst = instance("livejs");
    let port = free_port();
    let out = dir.path().join("out");
    let live = Guarded::spawn(
        Command::new(bin("fuzzyloop"))
            .args(["live", "--instance", &inst, "--duration", "30s"])
            .args(["--port", &port.to_string()]),
    );
    let run = Guarded::spawn(&mut loop_run(&bin("fuzzyloop"), &inst, "5s", &out));
    let got = dir.path().join("client.json");
    run_ok(
        Command::new("node")
            .arg(js.join("foxglove_client.js"))
            .arg(&got)
            .args([format!("ws://127.0.0.1:{port}"), "1000".into(), "20".into()]),
        T,
    );
    let v: Value = serde_json::from_slice(&std::fs::read(&got).unwrap()).unwrap();
    assert_eq!(v["subprotocol"], "foxglove.websocket.v1", "{v}");
    assert!(
        v["serverInfo"]["name"]
            .as_str()
            .is_some_and(|n| n.contains(&inst)),
        "{}",
        v["serverInfo"]
    );
    let channels = v["channels"].as_array().unwrap();
    for what in ["state", "command", "status"] {
        let c = channels
            .iter()
            .find(|c| c["topic"] == format!("/fuzzyloop/{inst}/{what}"))
            .unwrap_or_else(|| panic!("no {what} channel: {channels:?}"));
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaEncoding"], "jsonschema");
        let s: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        assert_eq!(s["type"], "object");
        assert_eq!(s["title"], c["schemaName"]);
        assert!(!s["properties"].as_object().unwrap().is_empty());
    }
    // The loop's parameters (its effective config), read-only: a set is refused with an
    // error status and the value stays.
    let param = |list: &Value, name: &str| {
        list.as_array()
            .unwrap_or_else(|| panic!("no parameters: {v}"))
            .iter()
            .find(|p| p["name"] == name)
            .map(|p| p["value"].clone())
    };
    assert_eq!(param(&v["parameters"], "timing.period"), Some(0.001.into()));
    assert_eq!(
        param(&v["parameters"], "controller.law"),
        Some("robust".into())
    );
    assert_eq!(param(&v["afterSet"], "timing.period"), Some(0.001.into()));
    assert!(
        v["statuses"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["message"]
                .as_str()
                .is_some_and(|m| m.contains("read-only"))),
        "{}",
        v["statuses"]
    );
    let got = &v["got"];
    let states = got["state"].as_array().unwrap();
    let commands = got["command"].as_array().unwrap();
    // At the loop's rate: 1000 periods within the client's 20 s, one message per period
    // (consecutive k below).
    assert!(states.len() >= 1000, "{} states", states.len());
    assert!(commands.len() >= 1000, "{} commands", commands.len());
    assert!(!got["status"].as_array().unwrap().is_empty(), "no status");
    for list in [states, commands] {
        let ks: Vec<u64> = list
            .iter()
            .map(|m| m["payload"]["k"].as_u64().unwrap())
            .collect();
        assert!(ks.windows(2).all(|w| w[0] < w[1]), "not increasing: {ks:?}");
        // One message per period: gaps only where the view itself fell behind (loaded CI).
        let gaps = ks.windows(2).filter(|w| w[1] != w[0] + 1).count();
        assert!(gaps * 10 <= ks.len(), "{gaps} gaps in {} periods", ks.len());
    }
    let o = run.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = fuzzyloop_engine::read_run_log::<1>(&run_dir_in(&out)).unwrap();
    let row = |m: &Value| {
        let k = m["payload"]["k"].as_u64().unwrap();
        rows.iter()
            .find(|r| r.k == k)
            .unwrap_or_else(|| panic!("k = {k} not logged"))
    };
    let time = |m: &Value| m["time"].as_str().unwrap().parse::<u64>().unwrap();
    for m in states {
        assert_state_is_row(&m["payload"], time(m), row(m));
    }
    for m in commands {
        assert_command_is_row(&m["payload"], time(m), row(m));
    }
    live.signal(libc::SIGTERM);
    let o = live.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// `run --live PORT` serves the same view for the length of the run and stops it with the run.
#[test]
fn run_with_live_serves_the_view_while_it_runs() {
    need_python("websockets", "websockets");
    let dir = Scratch::new("runlive");
    let inst = instance("runlive");
    let port = free_port();
    let out = dir.path().join("out");
    let run = Guarded::spawn(
        loop_run(&bin("fuzzyloop"), &inst, "4s", &out).args(["--live", &port.to_string()]),
    );
    let got = dir.path().join("client.json");
    run_ok(
        Command::new("python3")
            .arg(py_script("foxglove_client.py"))
            .arg(&got)
            .args([format!("ws://127.0.0.1:{port}"), "100".into(), "20".into()]),
        T,
    );
    let v: Value = serde_json::from_slice(&std::fs::read(&got).unwrap()).unwrap();
    let ks: Vec<u64> = v["got"]["state"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["payload"]["k"].as_u64().unwrap())
        .collect();
    assert!(ks.len() >= 100, "{} states", ks.len());
    assert!(ks.windows(2).all(|w| w[0] < w[1]), "not increasing: {ks:?}");
    let o = run.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    // The view ended with the run: its port is free again.
    assert!(
        std::net::TcpListener::bind(("127.0.0.1", port)).is_ok(),
        "the live view still holds port {port}"
    );
    assert_eq!(services_of(&inst), Vec::<String>::new());
}

/// A SIGKILLed logger's MCAP is repaired by `run` to whole records: an independent reader
/// gets its periods 0, 1, … (whole chunks, at most the killed logger's CSV rows); the
/// restarted logger's MCAP is finished and holds exactly its CSV's rows.
#[test]
fn a_killed_loggers_mcap_is_cut_to_whole_records_and_readable() {
    use fuzzyloop_ipc::{Instance, Role};
    need_python("mcap", "mcap");
    let dir = Scratch::new("mcapkill");
    let inst = instance("mcapkill");
    let cfg = dir.path().join("both.toml");
    std::fs::write(&cfg, "[logging]\nformat = \"both\"\n").unwrap();
    let out = dir.path().join("out");
    let run = Guarded::spawn(
        loop_run(&bin("fuzzyloop"), &inst, "3s", &out)
            .arg("--config")
            .arg(&cfg),
    );
    let i = Instance::new(&inst).unwrap();
    let start = std::time::Instant::now();
    let pid = loop {
        if let (Some(p), Some(_)) = (i.running(Role::Logger), i.running(Role::Plant)) {
            break p;
        }
        assert!(start.elapsed() < T, "no logger");
        std::thread::sleep(Duration::from_millis(10));
    };
    // Past the first chunk (500 rows), inside a later one.
    std::thread::sleep(Duration::from_millis(1300));
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let o = run.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    let rd = run_dir_in(&out);
    let read = dir.path().join("mcap.jsonl");
    run_ok(
        Command::new("python3")
            .arg(py_script("read_mcap.py"))
            .arg(&read)
            .args([rd.join("log.mcap"), rd.join("log-2.mcap")]),
        T,
    );
    let files: Vec<Value> = std::fs::read_to_string(&read)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let state_ks = |f: &Value| -> Vec<u64> {
        f["messages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m[3].get("friction").is_some())
            .map(|m| m[3]["k"].as_u64().unwrap())
            .collect()
    };
    let csv_ks = |name: &str| -> Vec<u64> {
        fuzzyloop_engine::read_log::<1>(&rd.join(name))
            .unwrap()
            .iter()
            .map(|r| r.k)
            .collect()
    };
    let (killed, restarted) = (&files[0], &files[1]);
    assert_eq!(killed["whole_records"], true, "repaired to whole records");
    assert_eq!(killed["footer"], false, "a killed logger finishes nothing");
    let ks = state_ks(killed);
    let first_csv = csv_ks("log.csv");
    assert!(!ks.is_empty(), "the chunks before the kill are readable");
    assert!(
        ks.len() <= first_csv.len(),
        "{} > {}",
        ks.len(),
        first_csv.len()
    );
    assert_eq!(ks, first_csv[..ks.len()].to_vec());
    assert_eq!(restarted["footer"], true);
    assert_eq!(state_ks(restarted), csv_ks("log-2.csv"));
}
