//! `controller.known_model = "none"`: the law adds no known part of f(x) (4.4); W0 ξ, −K s
//! and the robust terms carry everything. m1 for the gain limit is then
//! `controller.inertia_lower_bound`, or the plant model's own m1 when absent.

use fuzzyloop_config::{Config, KnownModelKind, LawKind};
use fuzzyloop_engine::{simulate_loop, ControllerCore, Law, MissSchedule};
use std::path::Path;

/// 2·m1/Ts of the law the config builds.
fn gain_limit<const N: usize>(cfg: &Config) -> f64 {
    match ControllerCore::<N>::from_config(&cfg.clone().validated().expect("valid config"))
        .unwrap()
        .law()
    {
        Law::Robust(l) => l.gain_limit(),
        // Any other registered law (a wildcard, so that a new law needs no line here).
        _ => panic!("robust law expected"),
    }
}

fn without_model(mut cfg: Config) -> Config {
    cfg.controller.known_model = KnownModelKind::None;
    cfg.controller.model_error = None;
    cfg.validate().expect("valid without a known model");
    cfg
}

#[test]
fn motor_without_known_inertia_tracks_as_well_as_with_it() {
    // The motor's known part J q̈_r is small next to friction: measured (x86-64, release)
    // robust RMS after 2 s 2.545e-3 rad without it vs 2.543e-3 rad with it; the baseline
    // −K s alone 1.341e-1 rad. m1 = plant.motor.inertia = 0.0023 (absent key), limit 4.6.
    let nominal = Config::default();
    let none = without_model(Config::default());
    let with = simulate_loop::<1>(
        &nominal.clone().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    let without = simulate_loop::<1>(
        &none.clone().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    let base = simulate_loop::<1>(
        &none.clone().validated().unwrap(),
        LawKind::Baseline,
        &MissSchedule::none(),
    )
    .unwrap();
    let (w, wo, b) = (
        with.summary.rms_error_after_2s.unwrap(),
        without.summary.rms_error_after_2s.unwrap(),
        base.summary.rms_error_after_2s.unwrap(),
    );
    println!("motor RMS: nominal {w:e}, none {wo:e}, baseline none {b:e}");
    assert!(wo != w, "the known part must make some difference");
    assert!((wo - w).abs() < 0.01 * w, "none {wo} vs nominal {w}");
    assert!(b > 40.0 * wo, "baseline {b} vs robust {wo}");
    assert!((gain_limit::<1>(&none) - 4.6).abs() < 1e-12);
    // A configured m1 is the one the law uses.
    let mut own = none.clone();
    own.controller.inertia_lower_bound = Some(0.002);
    own.validate().unwrap();
    assert!((gain_limit::<1>(&own) - 4.0).abs() < 1e-12);
}

#[test]
fn arm_without_known_model_still_tracks_but_over_the_gain_limit() {
    // With no model, gravity (up to 12 Nm at the shoulder) is left to ε̂ and the FLS: ε̂ climbs
    // to ≈ 21 and the loop gain K + ρ̂²‖ξ‖²/δ1 + ε̂²/δ2 to ≈ 300, far over 2·m1/Ts = 21.8
    // (m1 = 0.010902 kg·m², the arm's own bound; controller.inertia_lower_bound absent): the
    // law tracks by chattering. Measured (x86-64, release): robust RMS after 2 s [2.92e-3,
    // 5.53e-3] rad, baseline [1.85e-1, 1.65e-1] rad; over the limit in 9243 of 10000 periods.
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/arm.toml"))
            .unwrap();
    let cfg = without_model(Config::from_toml_str(&text).unwrap());
    let robust = simulate_loop::<2>(
        &cfg.clone().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::none(),
    )
    .unwrap();
    let base = simulate_loop::<2>(
        &cfg.clone().validated().unwrap(),
        LawKind::Baseline,
        &MissSchedule::none(),
    )
    .unwrap();
    let rms = |rows: &[fuzzyloop_engine::LogRow<2>]| {
        let mut sq = [0.0; 2];
        let mut n = 0;
        for r in rows.iter().filter(|r| r.t >= 2.0) {
            let c = r.command.as_ref().unwrap();
            for (j, acc) in sq.iter_mut().enumerate() {
                *acc += (r.state.q[j] - c.q_d[j]).powi(2);
            }
            n += 1;
        }
        sq.map(|s| (s / n as f64).sqrt())
    };
    let (r, b) = (rms(&robust.rows), rms(&base.rows));
    println!("arm RMS without a model: robust {r:?}, baseline {b:?}");
    for j in 0..2 {
        assert!(
            r[j] < 1e-2 && b[j] > 0.1,
            "joint {j}: robust {r:?}, baseline {b:?}"
        );
    }
    let limit = gain_limit::<2>(&cfg);
    assert!((limit - 21.8).abs() < 0.01, "{limit}");
    assert!(
        robust.controller.over_gain_limit > 5000,
        "{:?}",
        robust.controller
    );
    assert!(robust.summary.max_effective_gain > 10.0 * limit);
}
