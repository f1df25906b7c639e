//! Scaling of the step cost with the number of degrees of freedom n and of rules:
//! the robust law (4.8)–(4.24) for n = 1, 2, 6 and 2…64 rules, and the FLS basis alone.
//! `cargo bench --bench scaling`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fuzzyloop_control::{
    BoundEstimation, ControlInput, DesiredJoints, EstimatorParams, Gains, KnownInertia,
    RobustFuzzyLaw,
};
use fuzzyloop_fls::{FuzzyBasis, Rule};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;

const CAP: usize = 64;

fn basis<const N: usize>(rules: usize) -> FuzzyBasis<N, CAP> {
    let rs: Vec<Rule<N>> = (0..rules)
        .map(|l| {
            let c = -1.0 + 2.0 * l as f64 / (rules - 1).max(1) as f64;
            Rule::new([c; N], [0.3; N]).expect("valid rule")
        })
        .collect();
    FuzzyBasis::new(&rs).expect("valid basis")
}

fn law<const N: usize>(rules: usize) -> RobustFuzzyLaw<N, CAP, KnownInertia<N>> {
    RobustFuzzyLaw::new(
        Gains::uniform(20.0, 0.1),
        basis::<N>(rules),
        SMatrix::<f64, N, CAP>::repeat(0.01),
        BoundEstimation::Adaptive(EstimatorParams::paper_defaults()),
        KnownInertia::new(SVector::repeat(0.0023)),
        SVector::repeat(5.0),
        1e-3,
    )
    .expect("valid law")
}

fn bench_n<const N: usize>(c: &mut Criterion) {
    let mut g = c.benchmark_group(format!("robust_law_step_n{N}"));
    for rules in [2usize, 4, 8, 16, 32, 64] {
        let mut l = law::<N>(rules);
        let input = ControlInput {
            position: SVector::repeat(0.01),
            velocity: SVector::repeat(0.3),
            desired: DesiredJoints {
                position: SVector::zeros(),
                velocity: SVector::repeat(0.25),
                acceleration: SVector::repeat(1.0),
            },
        };
        g.bench_with_input(BenchmarkId::from_parameter(rules), &rules, |b, _| {
            b.iter(|| black_box(l.update(black_box(&input))))
        });
    }
    g.finish();
    let mut g = c.benchmark_group(format!("fls_basis_n{N}"));
    for rules in [2usize, 8, 64] {
        let bs = basis::<N>(rules);
        let x = SVector::<f64, N>::repeat(0.3);
        g.bench_with_input(BenchmarkId::from_parameter(rules), &rules, |b, _| {
            b.iter(|| black_box(bs.basis(black_box(&x))))
        });
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
    bench_n::<1>(c);
    bench_n::<2>(c);
    bench_n::<6>(c);
}

criterion_group! {
    name = scaling;
    config = Criterion::default().without_plots();
    targets = benches
}
criterion_main!(scaling);
