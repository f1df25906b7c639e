//! How the cost grows with the number of degrees of freedom n, through the engine's nodes (the
//! code the processes run), for the three plant models of the registry:
//!
//! - `controller_period/n{1,2,6}`: `ControllerNode::on_state` (checks + trajectory + law) on
//!   the motor (paper defaults), the arm (`configs/arm.toml`) and the chain
//!   (`configs/chain.toml`);
//! - `plant_period/n{1,2,6}`: arbiter + RK4 substeps of `PlantNode`;
//! - `sim_10s/{motor,arm,chain}`: one whole 10 s offline run of the robust law;
//! - `robust_law_step_n{1,2,6}/{grid,per_joint}/R`: the law alone with R rules (grid: R rules
//!   over q̇ ∈ Rⁿ; per joint: R rules on each q̇ⱼ), and the FLS basis alone.
//!
//! `cargo bench --bench scaling`; `cargo bench --bench scaling -- --test` runs each once.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fuzzyloop_config::{LawKind, ValidConfig};
use fuzzyloop_control::{
    BoundEstimation, ControlInput, DesiredJoints, EstimatorParams, FuzzyApproximator, Gains,
    GridFls, KnownInertia, PerJointFls, RobustFuzzyLaw,
};
use fuzzyloop_engine::{
    period_ns, simulate_loop, Answer, Applied, ControllerNode, MissSchedule, PlantNode,
};
use fuzzyloop_fls::{FuzzyBasis, PerJointBasis, Rule};
use fuzzyloop_samples::{CommandSample, StateSample};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;
use std::path::Path;

const CAP: usize = 64;

fn config(file: Option<&str>) -> ValidConfig {
    match file {
        None => ValidConfig::default(),
        Some(f) => {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(f);
            ValidConfig::load(&path).expect("shipped config").0
        }
    }
}

/// The motor, the arm and the chain as shipped.
const MODELS: [(&str, Option<&str>); 3] = [
    ("motor", None),
    ("arm", Some("configs/arm.toml")),
    ("chain", Some("configs/chain.toml")),
];

/// Controller and plant period of the model of `cfg` (n = N), after a 1.5 s warm-up of the
/// closed loop into its tracking regime.
fn nodes<const N: usize>(c: &mut Criterion, cfg: &ValidConfig) {
    let pns = period_ns(cfg);
    let mut plant = PlantNode::<N>::from_config(cfg).expect("plant");
    let mut ctrl = ControllerNode::<N>::from_config(cfg).expect("controller");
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
    let s = state_at(&mut plant, k);
    c.benchmark_group("controller_period")
        .bench_function(format!("n{N}"), |b| {
            b.iter(|| {
                let mut s = s;
                s.header.seq = k;
                s.t_tick_ns = t0 + k * pns;
                k += 1;
                black_box(ctrl.on_state(black_box(&s), s.t_tick_ns, 0))
            })
        });
    // A small constant command: the plant keeps moving at tracking speeds.
    let mut cmd = CommandSample::<N>::zeroed(0);
    cmd.command = [0.05; N];
    let mut j = 0u64;
    c.benchmark_group("plant_period")
        .bench_function(format!("n{N}"), |b| {
            b.iter(|| {
                cmd.header.seq = j;
                plant.arbiter().offer(black_box(&cmd), j, u64::MAX);
                j += 1;
                black_box(plant.advance())
            })
        });
}

fn sim<const N: usize>(c: &mut Criterion, name: &str, cfg: &ValidConfig) {
    let mut g = c.benchmark_group("sim_10s");
    g.sample_size(10);
    g.bench_function(name, |b| {
        b.iter(|| {
            black_box(
                simulate_loop::<N>(cfg, LawKind::Robust, &MissSchedule::none())
                    .expect("sim")
                    .summary,
            )
        })
    });
    g.finish();
}

fn rule(c: f64, w: f64) -> Rule<1> {
    Rule::new([c], [w]).expect("valid rule")
}

fn grid_basis<const N: usize>(rules: usize) -> FuzzyBasis<N, CAP> {
    let rs: Vec<Rule<N>> = (0..rules)
        .map(|l| {
            let c = -1.0 + 2.0 * l as f64 / (rules - 1).max(1) as f64;
            Rule::new([c; N], [0.3; N]).expect("valid rule")
        })
        .collect();
    FuzzyBasis::new(&rs).expect("valid basis")
}

fn joint_basis(rules: usize) -> FuzzyBasis<1, CAP> {
    let rs: Vec<Rule<1>> = (0..rules)
        .map(|l| rule(-1.0 + 2.0 * l as f64 / (rules - 1).max(1) as f64, 0.3))
        .collect();
    FuzzyBasis::new(&rs).expect("valid basis")
}

fn law<const N: usize, F: FuzzyApproximator<N>>(fls: F) -> RobustFuzzyLaw<N, F, KnownInertia<N>> {
    RobustFuzzyLaw::new(
        Gains::uniform(20.0, 0.1),
        fls,
        BoundEstimation::Adaptive(EstimatorParams::paper_defaults()),
        KnownInertia::new(SVector::repeat(0.0023)),
        SVector::repeat(5.0),
        1e-3,
    )
    .expect("valid law")
}

fn law_step<const N: usize>(c: &mut Criterion) {
    let input = ControlInput {
        position: SVector::repeat(0.01),
        velocity: SVector::repeat(0.3),
        desired: DesiredJoints {
            position: SVector::zeros(),
            velocity: SVector::repeat(0.25),
            acceleration: SVector::repeat(1.0),
        },
    };
    let mut g = c.benchmark_group(format!("robust_law_step_n{N}"));
    for rules in [2usize, 4, 8, 16, 32, 64] {
        let mut l = law::<N, _>(GridFls::new(
            grid_basis::<N>(rules),
            SMatrix::<f64, N, CAP>::repeat(0.01),
        ));
        g.bench_with_input(BenchmarkId::new("grid", rules), &rules, |b, _| {
            b.iter(|| black_box(l.update(black_box(&input))))
        });
    }
    for rules in [2usize, 4, 16] {
        let fls = PerJointFls::<N, 1, CAP>::new(
            PerJointBasis::new([joint_basis(rules); N]),
            SMatrix::repeat(0.01),
        )
        .expect("valid FLS");
        let mut l = law::<N, _>(fls);
        g.bench_with_input(BenchmarkId::new("per_joint", rules), &rules, |b, _| {
            b.iter(|| black_box(l.update(black_box(&input))))
        });
    }
    g.finish();
    let mut g = c.benchmark_group(format!("fls_basis_n{N}"));
    for rules in [2usize, 8, 64] {
        let bs = grid_basis::<N>(rules);
        let x = SVector::<f64, N>::repeat(0.3);
        g.bench_with_input(BenchmarkId::from_parameter(rules), &rules, |b, _| {
            b.iter(|| black_box(bs.basis(black_box(&x))))
        });
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
    let [(motor, m), (arm, a), (chain, ch)] = MODELS.map(|(name, f)| (name, config(f)));
    assert_eq!((m.dof(), a.dof(), ch.dof()), (1, 2, 6));
    nodes::<1>(c, &m);
    nodes::<2>(c, &a);
    nodes::<6>(c, &ch);
    sim::<1>(c, motor, &m);
    sim::<2>(c, arm, &a);
    sim::<6>(c, chain, &ch);
    law_step::<1>(c);
    law_step::<2>(c);
    law_step::<6>(c);
}

criterion_group! {
    name = scaling;
    config = Criterion::default().without_plots();
    targets = benches
}
criterion_main!(scaling);
