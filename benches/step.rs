//! Cost of one controller step (1-DOF, 2 rules, the paper's law), one plant period (10 RK4
//! substeps of the LuGre motor), the FLS basis, and a whole 10 s offline run.
//! `cargo bench --bench step`; figures go to target/criterion and docs/results/.

use criterion::{criterion_group, criterion_main, Criterion};
use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{simulate, ControllerTask, PlantTask};
use nalgebra::SVector;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let cfg = Config::default();
    let mut plant = PlantTask::from_config(&cfg).unwrap();
    let mut ctrl = ControllerTask::from_config(&cfg).unwrap();
    // Warm up into the sliding regime of the paper run.
    for k in 0..1500 {
        let m = plant.measure();
        let s = ctrl.update(k, &m);
        plant.advance(&s.output.command);
    }
    let m = plant.measure();
    let mut k = 1500u64;
    c.bench_function("controller_step_1dof_2rules", |b| {
        b.iter(|| {
            k += 1;
            black_box(ctrl.update(k, black_box(&m)))
        })
    });
    let u = SVector::from([0.3]);
    c.bench_function("plant_period_10_substeps", |b| {
        b.iter(|| plant.advance(black_box(&u)))
    });
    let basis = fuzzyloop_fls::FuzzyBasis::<1, 2>::new(&[
        fuzzyloop_fls::Rule::new([0.05], [0.05]).unwrap(),
        fuzzyloop_fls::Rule::new([-0.05], [0.05]).unwrap(),
    ])
    .unwrap();
    c.bench_function("fls_basis_2rules", |b| {
        b.iter(|| black_box(basis.basis(black_box(&SVector::from([0.3])))))
    });
    let mut g = c.benchmark_group("sim");
    g.sample_size(20);
    g.bench_function("sim_10s_robust", |b| {
        b.iter(|| black_box(simulate(&cfg, LawKind::Robust).unwrap().summary))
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
