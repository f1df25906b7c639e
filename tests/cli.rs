//! The CLI as a user runs it: `sim` writes CSV, PNG and JSON; `config print` round-trips.

mod common;

use common::*;
use std::process::Command;
use std::time::Duration;

const T: Duration = Duration::from_secs(60);

#[test]
fn sim_writes_csv_plots_and_summary() {
    let dir = Scratch::new("sim");
    let out = run(
        Command::new(bin("fuzzyloop"))
            .args(["sim", "--out"])
            .arg(dir.path()),
        T,
    );
    assert!(out.status.success(), "{}", stderr(&out));
    for f in [
        "baseline.csv",
        "robust.csv",
        "robust_states.png",
        "robust_error_friction.png",
        "robust_bounds.png",
        "baseline_states.png",
        "summary.json",
    ] {
        let p = dir.path().join(f);
        let min = if f.ends_with(".json") { 100 } else { 1000 };
        assert!(
            p.metadata().map(|m| m.len() > min).unwrap_or(false),
            "{f} missing or tiny"
        );
    }
    let png = std::fs::read(dir.path().join("robust_states.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let csv = std::fs::read_to_string(dir.path().join("robust.csv")).unwrap();
    assert_eq!(csv.lines().count(), 10_001);
    assert!(csv.starts_with(fuzzyloop_engine::csv_header()));
    let s = read_json(&dir.path().join("summary.json"));
    let rms = s["robust"]["rms_error_after_2s_rad"].as_f64().unwrap();
    assert!(rms > 0.0 && rms <= 3.5e-3, "{rms}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("baseline / robust RMS error"), "{stdout}");
}

#[test]
fn config_print_feeds_back_into_the_same_run() {
    let dir = Scratch::new("cfg");
    let printed = run(Command::new(bin("fuzzyloop")).args(["config", "print"]), T);
    assert!(printed.status.success());
    let path = dir.path().join("printed.toml");
    std::fs::write(&path, &printed.stdout).unwrap();
    let parsed = fuzzyloop_config::Config::load(&path).unwrap().0;
    assert_eq!(parsed, fuzzyloop_config::Config::default());
    // Same run, same bytes.
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    assert!(run(
        Command::new(bin("fuzzyloop"))
            .args(["sim", "--no-plots", "--controller", "robust", "--out"])
            .arg(&a),
        T
    )
    .status
    .success());
    assert!(run(
        Command::new(bin("fuzzyloop"))
            .args(["sim", "--no-plots", "--controller", "robust", "--config"])
            .arg(&path)
            .arg("--out")
            .arg(&b),
        T
    )
    .status
    .success());
    assert_eq!(
        std::fs::read(a.join("robust.csv")).unwrap(),
        std::fs::read(b.join("robust.csv")).unwrap()
    );
}
