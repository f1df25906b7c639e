//! Plant and controller on two "hosts" over Zenoh (docs/multihost.md): `scripts/netns-pair`
//! makes two network namespaces joined by a veth pair, each with its own iceoryx2 domain, and
//! runs the loop across them with the two bridges (crates/bridge) for 5 s. Needs root (it
//! makes namespaces); the bridge executable is the one `cargo test --workspace` builds
//! beside fuzzyloop (see `bridge()`).

mod common;

use common::{bin, is_root, read_report, run, run_dir_in, skip, workspace_built, Scratch};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// The bridge executable beside fuzzyloop. `cargo test --workspace` builds it (the bridge
/// package has integration tests, so cargo builds its executable, with the workspace's
/// features); run alone (`cargo test --test multihost`), it is built here when stale.
fn bridge() -> PathBuf {
    let b = bin("fuzzyloop")
        .parent()
        .expect("target dir")
        .join("fuzzyloop-bridge");
    workspace_built(&b);
    b
}

/// Whether this process can make a network namespace (root, iproute2, a kernel that allows it).
fn can_make_netns() -> Result<(), String> {
    if !is_root() {
        return Err("network namespaces need root".into());
    }
    let name = format!("flprobe{}", std::process::id());
    let made = Command::new("ip").args(["netns", "add", &name]).output();
    match made {
        Ok(o) if o.status.success() => {
            let _ = Command::new("ip").args(["netns", "del", &name]).output();
            Ok(())
        }
        Ok(o) => Err(format!(
            "`ip netns add` failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Err(format!("cannot run ip (iproute2): {e}")),
    }
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn us(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn loop_across_two_namespaces_answers_every_state() {
    if let Err(why) = can_make_netns() {
        return skip(&format!(
            "{why} (tests/multihost.rs makes two network namespaces)"
        ));
    }
    if !common::have("tc") {
        return skip("tc (iproute2) not installed (apt-get install iproute2)");
    }
    let bridge = bridge();
    let dir = Scratch::new("multihost");
    // The local reference: the same loop in one domain, same duration, same machine.
    let local_out = dir.path().join("local");
    let local = run(
        Command::new(bin("fuzzyloop"))
            .args(["run", "--duration", "5s", "--quiet", "--no-plots", "--out"])
            .arg(&local_out)
            .env("FUZZYLOOP_IPC_ROOT", dir.path().join("ipc-local")),
        Duration::from_secs(60),
    );
    assert!(
        local.status.success(),
        "local run: {}",
        common::stderr(&local)
    );
    let local = read_report(&run_dir_in(&local_out).join("report.json"));

    let out = dir.path().join("pair");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/netns-pair");
    let pair = run(
        Command::new(&script)
            .args(["--duration", "5s", "--ping", "2000", "--out"])
            .arg(&out)
            .env("FUZZYLOOP_BIN", bin("fuzzyloop"))
            .env("FUZZYLOOP_BRIDGE", &bridge),
        Duration::from_secs(150),
    );
    let said = format!(
        "{}\n{}",
        String::from_utf8_lossy(&pair.stdout),
        common::stderr(&pair)
    );
    let side = |f: &str| std::fs::read_to_string(out.join(f)).unwrap_or_default();
    assert!(
        pair.status.success(),
        "netns-pair failed ({}):\n{said}\nplant bridge: {}\ncontroller bridge: {}\ncontroller run: {}",
        pair.status,
        side("bridge-plant.txt"),
        side("bridge-controller.txt"),
        side("controller/run.txt"),
    );
    assert!(said.contains("fuzzyloop run: "), "the run's report: {said}");
    let r = read_report(&run_dir_in(&out.join("plant")).join("report.json"));
    assert_eq!(r.external.as_deref(), Some("controller"), "{said}");
    assert_eq!(r.ticks, 5000, "{said}");
    // The log is complete: every state and command of the plant's host logged.
    assert_eq!(r.logged.states, r.logged.states_published, "{said}");
    assert_eq!(r.logged.states_lost + r.logged.commands_lost, 0, "{said}");

    // Every state crossed the link, every command the controller published came back, and
    // nothing was refused or lost on the way. A state the controller did not answer (it
    // answers the newest when it fell behind, docs/interop.md "Timing contract") is a counted
    // miss of the plant.
    let bp = json(&out.join("bridge-plant.json"));
    let bc = json(&out.join("bridge-controller.json"));
    let n = |b: &serde_json::Value, s: &str, k: &str| {
        b[s][k].as_u64().unwrap_or_else(|| panic!("{s}.{k} in {b}"))
    };
    assert_eq!(n(&bp, "states", "forwarded"), 5000, "{bp}");
    assert_eq!(n(&bc, "states", "forwarded"), 5000, "{bc}");
    let answered = n(&bc, "commands", "forwarded");
    assert_eq!(n(&bp, "commands", "forwarded"), answered, "{bp}\n{bc}");
    // The logger's count is of commands it could pair with their state's row (a command
    // that arrives after the plant moved on is a late one, counted as a miss).
    assert!(r.logged.commands <= answered, "{answered} answered\n{said}");
    assert!(
        answered + r.deadlines.misses >= 5000,
        "{answered} answers and {} misses of 5000 states\n{said}",
        r.deadlines.misses
    );
    for (b, stream) in [
        (&bp, "commands"),
        (&bp, "states"),
        (&bc, "states"),
        (&bc, "commands"),
    ] {
        assert_eq!(b[stream]["refused"]["total"].as_u64(), Some(0), "{b}");
        assert_eq!(b[stream]["gaps"].as_u64(), Some(0), "{b}");
    }

    // The response across the link is the local response plus the link's round trip (Zenoh's
    // own ping/pong over the same veth, same payload sizes) and the bridges' extra iceoryx2
    // hops, within the noise of a loaded 2-CPU machine.
    let ping = json(&out.join("ping.json"));
    let rtt = us(&ping["round_trip"]["p50_us"]);
    let local_p50 = local.latency_ns.response.p50 as f64 / 1e3;
    let pair_p50 = r.latency_ns.response.p50 as f64 / 1e3;
    let extra = pair_p50 - local_p50;
    eprintln!(
        "multihost: response p50 {pair_p50:.1} us (local {local_p50:.1} us, extra {extra:.1} us), Zenoh ping/pong p50 {rtt:.1} us, bridge round trip p50 {} us, misses {} (local {})",
        bp["commands"]["round_trip"]["p50_us"], r.deadlines.misses, local.deadlines.misses
    );
    assert!(
        extra > 0.5 * rtt && extra < 2.0 * rtt + 150.0,
        "extra response {extra:.1} us against Zenoh's round trip {rtt:.1} us\n{said}"
    );
}
