use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{simulate_loop, with_dof, DofVisitor, MissSchedule};
struct V(Config);
impl DofVisitor for V {
    type Output = ();
    fn visit<const N: usize>(self) {
        for law in [LawKind::Baseline, LawKind::Robust] {
            let r = simulate_loop::<N>(&self.0, law, &MissSchedule::none()).unwrap();
            let mut sq = [0.0; N];
            let mut n = 0;
            for row in r.rows.iter().filter(|r| r.t >= 2.0) {
                let Some(c) = &row.command else { continue };
                for j in 0..N {
                    let e = row.state.q[j] - c.q_d[j];
                    sq[j] += e * e;
                }
                n += 1;
            }
            let rms = sq.map(|s| format!("{:.3e}", (s / n as f64).sqrt()));
            println!(
                "{law:?}: rms {:?} maxgain {:.2} bounds {:.3?} maxu {:.3} ogl {:?}",
                rms,
                r.summary.max_effective_gain,
                r.final_bounds,
                r.summary.max_abs_command,
                r.controller.over_gain_limit
            );
        }
    }
}
fn main() {
    let p = std::env::args().nth(1).unwrap();
    let (cfg, w) = Config::load(std::path::Path::new(&p)).unwrap();
    for w in w {
        println!("warning: {w}");
    }
    with_dof(cfg.dof(), V(cfg)).unwrap();
}
