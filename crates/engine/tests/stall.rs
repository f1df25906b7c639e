//! Anti-windup: a loop stall as the HIL plant sees it. From `start` on, `len` commands never
//! arrive; the plant holds the last one, applies u = 0 after 10 misses (the watchdog), and
//! flags every such state. Without freezing the estimators the law winds up and never
//! recovers (seen in a real 60 s run, docs/results/); with the freeze it does.

use fuzzyloop_config::Config;
use fuzzyloop_engine::{ControllerTask, Law, PlantTask};
use nalgebra::SVector;

struct Outcome {
    rho_max: f64,
    worst_error_last_second: f64,
}

fn stalled_run(freeze: bool, start: u64, len: u64) -> Outcome {
    let cfg = Config::default();
    let mut plant = PlantTask::from_config(&cfg).unwrap();
    let mut ctrl = ControllerTask::from_config(&cfg).unwrap();
    let mut held = SVector::<f64, 1>::zeros();
    let mut missed_prev = false;
    let mut out = Outcome {
        rho_max: 0.0,
        worst_error_last_second: 0.0,
    };
    for k in 0..cfg.periods() {
        let m = plant.measure();
        let step = ctrl.update_with(k, &m, !(freeze && missed_prev));
        if let Law::Robust(l) = ctrl.law() {
            out.rho_max = out.rho_max.max(l.bound_estimates().0);
        }
        if k >= 9000 {
            out.worst_error_last_second = out
                .worst_error_last_second
                .max((m.position[0] - step.desired.position[0]).abs());
        }
        let in_stall = k >= start && k < start + len;
        if !in_stall {
            held = step.output.command;
        } else if k >= start + 10 {
            held = SVector::zeros();
        }
        missed_prev = in_stall;
        plant.advance(&held);
    }
    out
}

#[test]
fn freezing_adaptation_during_misses_prevents_windup() {
    for (start, len) in [(4000, 300), (6000, 100)] {
        let wound = stalled_run(false, start, len);
        let frozen = stalled_run(true, start, len);
        // Without the freeze: rho_hat runs away (> 2, vs 0.48 settled) and the error stays large.
        assert!(
            wound.rho_max > 2.0,
            "stall {start}+{len}: rho_max {}",
            wound.rho_max
        );
        assert!(
            wound.worst_error_last_second > 0.02,
            "stall {start}+{len}: {}",
            wound.worst_error_last_second
        );
        // With it: rho_hat stays within 5 % of the paper run's 0.48 and the last second tracks
        // as well as the paper run (worst error < 3.5e-3 rad).
        assert!(
            frozen.rho_max < 0.51,
            "stall {start}+{len}: rho_max {}",
            frozen.rho_max
        );
        assert!(
            frozen.worst_error_last_second < 3.5e-3,
            "stall {start}+{len}: {}",
            frozen.worst_error_last_second
        );
    }
}
