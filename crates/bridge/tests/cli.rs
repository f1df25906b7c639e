//! The bridge executable refuses what it cannot use before it opens a Zenoh session, naming
//! the argument and what to do. (Having an integration test also makes
//! `cargo test --workspace` build the `fuzzyloop-bridge` executable beside `fuzzyloop`, with
//! the workspace's features, where tests/multihost.rs finds it.)

use std::process::{Command, Output};

fn bridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fuzzyloop-bridge"))
        .args(args)
        .output()
        .expect("start fuzzyloop-bridge")
}

fn refused(args: &[&str], says: &str) {
    let o = bridge(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "fuzzyloop-bridge {args:?} exited 0; stderr: {err}"
    );
    assert!(
        err.contains(says),
        "fuzzyloop-bridge {args:?}: stderr lacks {says:?}: {err}"
    );
}

#[test]
fn without_endpoints_the_bridge_refuses_to_guess() {
    refused(
        &["--side", "plant", "--instance", "cli-test"],
        "give --listen or --connect",
    );
}

#[test]
fn a_malformed_peer_id_is_named() {
    refused(
        &[
            "--side",
            "plant",
            "--allow-peer",
            "not-hex",
            "--listen",
            "tcp/127.0.0.1:0",
        ],
        "--allow-peer not-hex: not a Zenoh session id",
    );
}

#[test]
fn a_missing_config_file_is_named() {
    let missing =
        std::env::temp_dir().join(format!("fuzzyloop-bridge-none-{}.toml", std::process::id()));
    let m = missing.to_string_lossy().into_owned();
    refused(
        &[
            "--side",
            "controller",
            "--config",
            &m,
            "--connect",
            "tcp/127.0.0.1:1",
        ],
        &m,
    );
}

#[test]
fn an_unknown_side_is_refused_with_the_choices() {
    refused(
        &["--side", "both"],
        "possible values: plant, controller, ping, pong",
    );
}

#[test]
fn version_names_the_executable() {
    let o = bridge(&["--version"]);
    assert!(o.status.success(), "--version failed: {o:?}");
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("fuzzyloop-bridge "));
}
