//! The table of docs/results/hil-realism.md: the 10 s paper run offline (`simulate_loop`, the
//! engine's nodes over the loopback) under each sensor/drive effect of `configs/hil/*.toml`
//! alone and all together, then sweeps of the delay and the encoder resolution.
//!
//!     cargo run --release --example hil_realism > /tmp/hil.md
//!
//! Deterministic (seeded noise, virtual clock): the same build prints the same table.

use anyhow::{Context, Result};
use fuzzyloop_config::{Config, LawKind, VelocityEstimatorKind, VelocitySensorKind};
use fuzzyloop_engine::{simulate_loop, LoopRun, MissSchedule};
use std::path::Path;

const ROWS: &[(&str, &str)] = &[
    ("paper (all off)", ""),
    ("encoder 4096 counts/rev", "encoder"),
    ("position noise σ = 0.2 mrad", "position-noise"),
    ("tachometer noise σ = 0.02 rad/s", "tachometer-noise"),
    ("no tachometer, finite difference", "no-tacho-fd"),
    ("no tachometer, alpha-beta", "no-tacho-ab"),
    ("encoder 4096 + finite difference", "encoder-fd"),
    ("encoder 4096 + alpha-beta", "encoder-ab"),
    ("transport delay 2 ms", "delay-2ms"),
    ("current lag τ = 0.5 ms", "current-lag"),
    ("slew rate 100 Nm/s", "slew"),
    ("torque limit 0.3 Nm", "torque-limit"),
    ("all together", "all"),
];

fn run(cfg: &Config, law: LawKind) -> Result<LoopRun<1>> {
    Ok(simulate_loop::<1>(
        &cfg.clone().validated().expect("valid config"),
        law,
        &MissSchedule::none(),
    )?)
}

fn cell(r: &LoopRun<1>) -> String {
    match r.summary.rms_error_after_2s {
        Some(e) if e.is_finite() && e < 1.0 => format!("{e:.3e}"),
        Some(e) => format!("{e:.1e} (diverged)"),
        None => "none".into(),
    }
}

fn row(name: &str, cfg: &Config) -> Result<String> {
    let b = run(cfg, LawKind::Baseline)?;
    let r = run(cfg, LawKind::Robust)?;
    let ratio = match (b.summary.rms_error_after_2s, r.summary.rms_error_after_2s) {
        (Some(b), Some(r)) => format!("{:.1}×", b / r),
        _ => "–".into(),
    };
    Ok(format!(
        "| {name} | {} | {} | {ratio} | {:.3} | {} | {:.2}, {:.2} |",
        cell(&b),
        cell(&r),
        r.summary.max_abs_command_after_1s,
        r.arbiter.drive_limited,
        r.final_bounds.0,
        r.final_bounds.1,
    ))
}

const HEADER: &str = "| | baseline RMS after 2 s [rad] | robust RMS after 2 s [rad] | baseline / robust | robust max \\|u\\| after 1 s [Nm] | robust drive-limited periods | robust final ρ̂, ε̂ |\n|---|---|---|---|---|---|---|";

fn main() -> Result<()> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/hil");
    println!("### Each effect alone, and all together (configs/hil/*.toml)\n\n{HEADER}");
    for (name, file) in ROWS {
        let cfg = if file.is_empty() {
            Config::default()
        } else {
            let path = dir.join(format!("{file}.toml"));
            Config::load(&path)
                .with_context(|| format!("{}", path.display()))?
                .0
        };
        println!("{}", row(&format!("{name} (`{file}`)"), &cfg)?);
    }

    println!("\n### Transport delay alone (plant.drive.delay_periods, Ts = 1 ms)\n\n{HEADER}");
    for d in [0u32, 1, 2, 3, 4, 5, 6, 8, 10] {
        let mut cfg = Config::default();
        cfg.plant.drive.delay_periods = d;
        println!("{}", row(&format!("{d} ms"), &cfg)?);
    }

    println!(
        "\n### Encoder resolution without a tachometer (alpha-beta; finite difference in the last rows)\n\n{HEADER}"
    );
    for (counts, est) in [
        (1024u32, VelocityEstimatorKind::AlphaBeta),
        (4096, VelocityEstimatorKind::AlphaBeta),
        (16384, VelocityEstimatorKind::AlphaBeta),
        (65536, VelocityEstimatorKind::AlphaBeta),
        (4096, VelocityEstimatorKind::FiniteDifference),
        (65536, VelocityEstimatorKind::FiniteDifference),
    ] {
        let mut cfg = Config::default();
        cfg.plant.sensor.counts_per_rev = counts;
        cfg.plant.sensor.velocity = VelocitySensorKind::None;
        cfg.controller.velocity.estimator = est;
        println!("{}", row(&format!("{counts} counts/rev, {est:?}"), &cfg)?);
    }

    println!(
        "\n### Alpha-beta gains, 4096 counts/rev, no tachometer (critically damped: α = 1 − θ², β = (1 − θ)²)\n\n{HEADER}"
    );
    for theta in [0.2f64, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8] {
        let mut cfg = Config::default();
        cfg.plant.sensor.counts_per_rev = 4096;
        cfg.plant.sensor.velocity = VelocitySensorKind::None;
        cfg.controller.velocity.estimator = VelocityEstimatorKind::AlphaBeta;
        cfg.controller.velocity.alpha = 1.0 - theta * theta;
        cfg.controller.velocity.beta = (1.0 - theta) * (1.0 - theta);
        println!(
            "{}",
            row(
                &format!(
                    "θ = {theta}: α = {:.2}, β = {:.2}",
                    cfg.controller.velocity.alpha, cfg.controller.velocity.beta
                ),
                &cfg
            )?
        );
    }

    println!("\n### Current lag and slew rate, stronger than realistic\n\n{HEADER}");
    for tau in [0.5e-3, 1e-3, 2e-3, 5e-3] {
        let mut cfg = Config::default();
        cfg.plant.drive.current_lag = tau;
        println!(
            "{}",
            row(&format!("current lag τ = {} ms", tau * 1e3), &cfg)?
        );
    }
    for rate in [100.0, 10.0, 3.0, 1.0] {
        let mut cfg = Config::default();
        cfg.plant.drive.slew_rate = rate;
        println!("{}", row(&format!("slew rate {rate} Nm/s"), &cfg)?);
    }
    for limit in [0.5, 0.35, 0.3, 0.25] {
        let mut cfg = Config::default();
        cfg.plant.drive_limit = vec![limit];
        println!("{}", row(&format!("torque limit {limit} Nm"), &cfg)?);
    }
    Ok(())
}
