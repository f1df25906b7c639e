//! The HIL realism configs of docs/results/hil-realism.md stay valid, each turns something on,
//! and `fuzzyloop sim` on one writes the measured columns next to the truth.

mod common;

use common::*;
use fuzzyloop_config::Config;
use fuzzyloop_engine::read_log;
use std::time::Duration;

fn hil_configs() -> Vec<std::path::PathBuf> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/hil");
    let mut v: Vec<_> = std::fs::read_dir(&dir)
        .expect("configs/hil")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_hil_config_is_valid_and_not_the_paper_run() {
    let files = hil_configs();
    assert!(files.len() >= 12, "{files:?}");
    for f in files {
        let (cfg, _) = Config::load(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let on = cfg.plant.sensor_params().unwrap().is_active()
            || cfg.plant.drive != Config::default().plant.drive
            || cfg.plant.drive_limit != Config::default().plant.drive_limit;
        assert!(on, "{} turns no effect on", f.display());
    }
}

#[test]
fn sim_with_the_sensor_model_logs_measured_next_to_true() {
    let scratch = Scratch::new("hil-cfg");
    let cfg = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/hil/encoder-fd.toml");
    run_ok(
        std::process::Command::new(bin("fuzzyloop"))
            .args(["sim", "--no-plots", "--controller", "robust", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(scratch.path()),
        Duration::from_secs(120),
    );
    let csv = scratch.path().join("robust.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.lines().next().unwrap().ends_with(",q_meas,qdot_meas"));
    let rows = read_log::<1>(&csv).unwrap();
    assert_eq!(rows.len(), 10_000);
    let step = std::f64::consts::TAU / 4096.0;
    let mut differ = 0;
    for r in &rows {
        let m = r.measured.expect("measured columns");
        assert_eq!(m.qdot, None, "no tachometer: empty qdot_meas");
        assert!((m.q[0] - r.state.q[0]).abs() <= step / 2.0 + 1e-12);
        differ += usize::from(m.q[0] != r.state.q[0]);
    }
    assert!(
        differ > 9_000,
        "the encoder rounds almost every sample ({differ})"
    );
}
