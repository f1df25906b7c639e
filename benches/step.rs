//! Cost of one controller period (1-DOF, 2 rules, the paper's law, with the node's checks on
//! the state sample), one plant period (arbiter + 10 RK4 substeps of the LuGre motor), the FLS
//! basis, and a whole 10 s offline run of the loop — all through the engine's nodes, the code
//! the processes run. `cargo bench --bench step`; figures go to target/criterion and
//! docs/results/.

use criterion::{criterion_group, criterion_main, Criterion};
use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{simulate_loop, Answer, ControllerNode, MissSchedule, PlantNode};
use fuzzyloop_samples::{CommandSample, StateSample};
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let cfg = Config::default();
    let period_ns = fuzzyloop_engine::period_ns(&cfg.clone().validated().unwrap());
    let mut plant = PlantNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
    let mut ctrl = ControllerNode::<1>::from_config(&cfg.clone().validated().unwrap()).unwrap();
    let t0 = 1_000_000_000u64;
    let state_at = |plant: &mut PlantNode<1>, k: u64| -> StateSample<1> {
        let applied = fuzzyloop_engine::Applied { u: [0.0], flags: 0 };
        let mut s = plant.measure(k, &applied);
        s.t_tick_ns = t0 + k * period_ns;
        s
    };
    // Warm up into the sliding regime of the paper run.
    let mut k = 0u64;
    while k < 1500 {
        let s = state_at(&mut plant, k);
        if let Answer::Command(cmd) = ctrl.on_state(&s, s.t_tick_ns, 0) {
            plant.arbiter().offer(&cmd, k, u64::MAX);
        }
        plant.advance();
        k += 1;
    }
    let s = state_at(&mut plant, k);
    c.bench_function("controller_period_1dof_2rules", |b| {
        b.iter(|| {
            let mut s = s;
            s.header.seq = k;
            s.t_tick_ns = t0 + k * period_ns;
            k += 1;
            black_box(ctrl.on_state(black_box(&s), s.t_tick_ns, 0))
        })
    });
    let mut cmd = CommandSample::<1>::zeroed(0);
    cmd.command = [0.3];
    let mut j = 0u64;
    c.bench_function("plant_period_10_substeps", |b| {
        b.iter(|| {
            cmd.header.seq = j;
            plant.arbiter().offer(black_box(&cmd), j, u64::MAX);
            j += 1;
            black_box(plant.advance())
        })
    });
    let basis =
        fuzzyloop_fls::FuzzyBasis::<1, 2>::new(&fuzzyloop_control::defaults::FLS_RULES).unwrap();
    c.bench_function("fls_basis_2rules", |b| {
        b.iter(|| black_box(basis.basis(black_box(&nalgebra::SVector::from([0.3])))))
    });
    let mut g = c.benchmark_group("sim");
    g.sample_size(20);
    g.bench_function("sim_10s_robust", |b| {
        b.iter(|| {
            black_box(
                simulate_loop::<1>(
                    &cfg.clone().validated().unwrap(),
                    LawKind::Robust,
                    &MissSchedule::none(),
                )
                .unwrap()
                .summary,
            )
        })
    });
    g.finish();
}

// Plots off: criterion's own plotting would need a system font lookup.
criterion_group! {
    name = step;
    config = Criterion::default().without_plots();
    targets = benches
}
criterion_main!(step);
