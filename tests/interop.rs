//! The shipped Python client (clients/python, iceoryx2's own Python bindings) against a real
//! loop: `fuzzyloop run` for 3 s in a private domain, `examples/record_csv.py` subscribed to
//! it meanwhile; every state and command the client received equals the logger's row of the
//! same period, field by field, and they are consecutive (docs/interop.md).
//!
//! Needs `python3 -m pip install iceoryx2==0.10.0` (.ci/run installs it); without it the test
//! fails saying so.

mod common;

use common::{bin, loop_run, run_dir_in, run_ok, Guarded, Scratch};
use fuzzyloop_samples::STATE_FLAG_END_OF_RUN;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const PIP: &str = "python3 -m pip install iceoryx2==0.10.0";

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python")
}

fn require_bindings() {
    let out = Command::new("python3")
        .args(["-c", "import iceoryx2, sys; sys.exit(0)"])
        .output();
    match out {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "the Python client needs iceoryx2's Python bindings: run `{PIP}` ({})",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ),
        Err(e) => panic!("python3 is needed for the Python client ({e}); then `{PIP}`"),
    }
}

/// A recorded CSV: header and rows as column → text.
fn read_csv(path: &Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(String::from)
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "row {l}");
            header
                .iter()
                .cloned()
                .zip(cells.into_iter().map(String::from))
                .collect()
        })
        .collect()
}

fn f(row: &HashMap<String, String>, col: &str) -> f64 {
    let v = &row[col];
    v.parse()
        .unwrap_or_else(|e| panic!("{col} = {v:?} is no float: {e}"))
}

fn u(row: &HashMap<String, String>, col: &str) -> u64 {
    let v = &row[col];
    v.parse()
        .unwrap_or_else(|e| panic!("{col} = {v:?} is no integer: {e}"))
}

#[test]
fn python_client_receives_the_logged_states_and_commands() {
    require_bindings();
    let scratch = Scratch::new("interop");
    // A private domain (as tests/faults.rs does): the loop and the client find each other only
    // through $FUZZYLOOP_IPC_ROOT, as a user's client would.
    let root = scratch.path().join("ipc");
    let out = scratch.path().join("runs");
    let rec = scratch.path().join("rec.csv");
    let inst = common::instance("py");

    // The domain the client computes is the one `fuzzyloop interop` reports.
    let mut interop = Command::new(bin("fuzzyloop"));
    interop
        .args(["interop", "--instance", &inst])
        .env("FUZZYLOOP_IPC_ROOT", &root);
    let contract: serde_json::Value =
        serde_json::from_slice(&run_ok(&mut interop, Duration::from_secs(30)).stdout)
            .expect("interop JSON");
    let py_domain = run_ok(
        Command::new("python3")
            .arg("-c")
            .arg("import sys; sys.path.insert(0, sys.argv[1]); import fuzzyloop_client as fl; d = fl.Domain.from_env(); print(d.root_path); print(d.prefix)")
            .arg(client_dir())
            .env("FUZZYLOOP_IPC_ROOT", &root),
        Duration::from_secs(30),
    );
    let py_domain = String::from_utf8_lossy(&py_domain.stdout).into_owned();
    let mut py_lines = py_domain.lines();
    assert_eq!(
        py_lines.next(),
        contract["iceoryx2"]["global.root_path"].as_str(),
        "root path"
    );
    assert_eq!(
        py_lines.next(),
        contract["iceoryx2"]["global.prefix"].as_str(),
        "prefix"
    );

    let mut client = Command::new("python3");
    client
        .arg(client_dir().join("examples/record_csv.py"))
        .args(["--instance", &inst, "--dof", "1", "--open-timeout", "30"])
        .arg("--out")
        .arg(&rec)
        .env("FUZZYLOOP_IPC_ROOT", &root);
    // The client first: it waits for the loop's services (it never creates them), so it joins
    // within a few periods of the start however slowly python3 starts on a loaded machine.
    let client = Guarded::spawn(&mut client);
    let mut run = loop_run(&bin("fuzzyloop"), &inst, "3s", &out);
    run.env("FUZZYLOOP_IPC_ROOT", &root);
    let run = Guarded::spawn(&mut run);
    let run_out = run.wait(Duration::from_secs(120));
    let client_out = client.wait(Duration::from_secs(60));
    assert!(
        run_out.status.success(),
        "fuzzyloop run failed:\n{}",
        common::stderr(&run_out)
    );
    assert!(
        client_out.status.success(),
        "record_csv.py failed:\n{}",
        common::stderr(&client_out)
    );
    println!("{}", String::from_utf8_lossy(&client_out.stdout).trim());

    let got = read_csv(&rec);
    let log = fuzzyloop_engine::read_run_log::<1>(&run_dir_in(&out)).expect("run log");
    let by_k: HashMap<u64, &fuzzyloop_engine::LogRow<1>> = log.iter().map(|r| (r.k, r)).collect();

    // Consecutive states from where the client joined to the plant's last period.
    assert!(
        got.len() >= 1000,
        "the client got only {} states of a 3 s run",
        got.len()
    );
    let first = u(&got[0], "k");
    for (i, r) in got.iter().enumerate() {
        assert_eq!(u(r, "k"), first + i as u64, "states are not consecutive");
    }
    let last = got.last().expect("rows");
    assert_ne!(
        u(last, "flags") & u64::from(STATE_FLAG_END_OF_RUN),
        0,
        "the client did not follow the run to its last period"
    );
    assert_eq!(
        u(last, "k") + 1,
        log.len() as u64,
        "last period = the log's"
    );

    let mut commands = 0;
    let mut last_command: Option<u64> = None;
    for r in &got {
        let k = u(r, "k");
        let l = by_k
            .get(&k)
            .unwrap_or_else(|| panic!("period {k} is not in the log"));
        let t = l.timing.expect("a run's log has timing columns");
        // State: every logged field. The sensor model is off: measured = true state.
        assert_eq!([f(r, "true_q")], l.state.q, "q at {k}");
        assert_eq!([f(r, "true_qdot")], l.state.qdot, "qdot at {k}");
        assert_eq!([f(r, "q")], l.state.q, "measured q at {k}");
        assert_eq!([f(r, "qdot")], l.state.qdot, "measured qdot at {k}");
        assert_eq!([f(r, "friction")], l.state.friction, "friction at {k}");
        assert_eq!([f(r, "applied_u")], t.applied_u, "applied_u at {k}");
        assert_eq!(u(r, "t_tick_ns"), t.t_tick_ns, "t_tick_ns at {k}");
        assert_eq!(u(r, "t_wake_ns"), t.t_wake_ns, "t_wake_ns at {k}");
        assert_eq!(
            u(r, "t_state_pub_ns"),
            t.t_state_pub_ns,
            "t_state_pub_ns at {k}"
        );
        assert_eq!(u(r, "flags"), u64::from(t.plant_flags), "flags at {k}");
        assert!(l.measured.is_none());
        // Command: present in both or in neither, and then equal in every logged field.
        let has = !r["u"].is_empty();
        assert_eq!(
            has,
            l.command.is_some(),
            "period {k}: client has a command: {has}, the log: {}",
            l.command.is_some()
        );
        let Some(c) = l.command else { continue };
        assert_eq!([f(r, "q_d")], c.q_d, "q_d at {k}");
        assert_eq!([f(r, "qdot_d")], c.qdot_d, "qdot_d at {k}");
        assert_eq!([f(r, "u")], c.u, "u at {k}");
        assert_eq!(
            [f(r, "compensation")],
            c.compensation,
            "compensation at {k}"
        );
        assert_eq!([f(r, "s")], c.s, "s at {k}");
        assert_eq!(f(r, "rho_hat"), c.rho_hat, "rho_hat at {k}");
        assert_eq!(f(r, "eps_hat"), c.eps_hat, "eps_hat at {k}");
        assert_eq!(f(r, "effective_gain"), c.effective_gain, "gain at {k}");
        assert_eq!(
            Some(u(r, "t_ctrl_recv_ns")),
            t.t_ctrl_recv_ns,
            "recv at {k}"
        );
        assert_eq!(Some(u(r, "t_cmd_pub_ns")), t.t_cmd_pub_ns, "cmd pub at {k}");
        assert_eq!(
            Some(u(r, "ctrl_compute_ns")),
            t.ctrl_compute_ns,
            "compute at {k}"
        );
        // Consecutive commands: each answers the next state the controller answered.
        let idx = u(r, "publish_index");
        if let Some(prev) = last_command {
            assert_eq!(idx, prev + 1, "command publish_index at {k}");
        }
        last_command = Some(idx);
        commands += 1;
    }
    assert!(
        commands * 10 >= got.len() * 9,
        "only {commands} of {} states with a command",
        got.len()
    );
    println!(
        "python client: {} consecutive states (k {first}..={}) and {commands} commands, all equal to the log",
        got.len(),
        u(last, "k")
    );
}
