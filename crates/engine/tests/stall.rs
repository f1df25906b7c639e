//! Anti-windup: a loop stall as the HIL plant sees it, run through the engine's own period
//! code (the arbiter's hold / watchdog / safe state) with a miss schedule: from `start` on,
//! `len` commands never arrive. Without freezing the estimators the law winds up and never
//! recovers (seen in a real 60 s run, docs/results/); with the freeze it does.

use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{simulate_loop, MissSchedule};

struct Outcome {
    rho_max: f64,
    worst_error_last_second: f64,
    misses: u64,
    safe_state_entries: u64,
}

fn stalled_run(freeze: bool, start: u64, len: u64) -> Outcome {
    let mut cfg = Config::default();
    cfg.controller
        .robust
        .get_or_insert_with(Default::default)
        .freeze_adaptation_on_miss = freeze;
    let run = simulate_loop::<1>(
        &cfg.clone().validated().unwrap(),
        LawKind::Robust,
        &MissSchedule::stall(start, len),
    )
    .expect("paper config builds");
    let mut out = Outcome {
        rho_max: 0.0,
        worst_error_last_second: 0.0,
        misses: run.arbiter.misses,
        safe_state_entries: run.arbiter.safe_state_entries,
    };
    for r in &run.rows {
        if let Some(c) = &r.command {
            out.rho_max = out.rho_max.max(c.rho_hat);
            if r.k >= 9000 {
                let e = (r.state.q[0] - c.q_d[0]).abs();
                out.worst_error_last_second = out.worst_error_last_second.max(e);
            }
        }
    }
    out
}

#[test]
fn freezing_adaptation_during_misses_prevents_windup() {
    let watchdog = Config::default().rt.watchdog_periods as u64;
    for (start, len) in [(4000, 300), (6000, 100)] {
        let wound = stalled_run(false, start, len);
        let frozen = stalled_run(true, start, len);
        // The plant's own policy ran: every lost command is a miss, and the stall is longer
        // than the watchdog, so the safe state was entered exactly once.
        for o in [&wound, &frozen] {
            assert_eq!(o.misses, len, "stall {start}+{len}");
            assert_eq!(o.safe_state_entries, u64::from(len >= watchdog));
        }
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
