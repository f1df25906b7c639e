//! Instruction-count harness for the period's arithmetic (issue 25 item 6): the same setup as
//! `benches/step.rs` and `benches/scaling.rs` (the engine's nodes after a 1.5 s warm-up), run
//! a fixed number of times so that `valgrind --tool=callgrind` gives repeatable counts on a
//! loaded machine, where criterion's wall times are not. Build and run:
//!
//! ```text
//! cargo build --release -p fuzzyloop-engine --example period_cost
//! valgrind --tool=callgrind --callgrind-out-file=/tmp/cg.out \
//!     target/release/examples/period_cost plant motor 10000 [U]
//! callgrind_annotate --inclusive=yes /tmp/cg.out | head -30
//! ```
//!
//! `WHAT` is `plant`, `controller` or `sim`; `MODEL` is `motor`, `arm` or `chain`; `U` the
//! plant's constant command [Nm] (0.3, benches/step.rs; benches/scaling.rs uses 0.05). The
//! warm-up is in every count, so take the difference of two `COUNT`s for the per-period cost
//! (docs/results/criterion-2026-12-18-issue25.md does).

use fuzzyloop_config::{LawKind, ValidConfig};
use fuzzyloop_engine::{
    period_ns, simulate_loop, Answer, Applied, ControllerNode, MissSchedule, PlantNode,
};
use fuzzyloop_samples::{CommandSample, StateSample};
use std::hint::black_box;
use std::path::Path;

type Error = Box<dyn std::error::Error>;

const USAGE: &str = "usage: period_cost plant|controller|sim motor|arm|chain COUNT [U]";

fn config(model: &str) -> Result<ValidConfig, Error> {
    let file = match model {
        "motor" => return Ok(ValidConfig::default()),
        "arm" => "configs/arm.toml",
        "chain" => "configs/chain.toml",
        other => return Err(format!("unknown model {other}: {USAGE}").into()),
    };
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(file);
    Ok(ValidConfig::load(&path)?.0)
}

fn nodes<const N: usize>(cfg: &ValidConfig, what: &str, count: u64, u: f64) -> Result<(), Error> {
    if what == "sim" {
        for _ in 0..count {
            let run = simulate_loop::<N>(cfg, LawKind::Robust, &MissSchedule::none())?;
            black_box(run.summary);
        }
        return Ok(());
    }
    if what != "plant" && what != "controller" {
        return Err(format!("unknown WHAT {what}: {USAGE}").into());
    }
    let pns = period_ns(cfg);
    let mut plant = PlantNode::<N>::from_config(cfg)?;
    let mut ctrl = ControllerNode::<N>::from_config(cfg)?;
    let t0 = 1_000_000_000u64;
    let state_at = |plant: &mut PlantNode<N>, k: u64| -> StateSample<N> {
        let applied = Applied {
            u: [0.0; N],
            flags: 0,
        };
        let mut s = plant.measure(k, &applied);
        s.t_tick_ns = t0 + k * pns;
        s
    };
    let mut k = 0u64;
    while k < 1500 {
        let s = state_at(&mut plant, k);
        if let Answer::Command(cmd) = ctrl.on_state(&s, s.t_tick_ns, 0) {
            plant.arbiter().offer(&cmd, k, u64::MAX);
        }
        plant.advance();
        k += 1;
    }
    match what {
        "controller" => {
            let s = state_at(&mut plant, k);
            for _ in 0..count {
                let mut s = s;
                s.header.seq = k;
                s.t_tick_ns = t0 + k * pns;
                k += 1;
                black_box(ctrl.on_state(black_box(&s), s.t_tick_ns, 0));
            }
        }
        _ => {
            // "plant" (checked above).
            let mut cmd = CommandSample::<N>::zeroed(0);
            cmd.command = [u; N];
            for j in 0..count {
                cmd.header.seq = j;
                plant.arbiter().offer(black_box(&cmd), j, u64::MAX);
                black_box(plant.advance());
            }
        }
    }
    Ok(())
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().collect();
    let (what, model, count, u) = match &args[..] {
        [_, w, m, c] => (w, m, c, None),
        [_, w, m, c, u] => (w, m, c, Some(u)),
        _ => return Err(USAGE.into()),
    };
    let count: u64 = count.parse()?;
    // The benches' plant command: 0.3 Nm in benches/step.rs (the motor slides, above its
    // Coulomb level 0.28 Nm), 0.05 Nm in benches/scaling.rs (it sticks).
    let u: f64 = u.map_or(Ok(0.3), |u| u.parse())?;
    let cfg = config(model)?;
    match cfg.dof() {
        1 => nodes::<1>(&cfg, what, count, u),
        2 => nodes::<2>(&cfg, what, count, u),
        6 => nodes::<6>(&cfg, what, count, u),
        n => Err(format!("no nodes for n = {n}").into()),
    }
}
