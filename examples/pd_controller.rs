//! An external controller in Rust: a PD law with inertia feed-forward closes the loop on
//! fuzzyloop's motor through `fuzzyloop-client` (docs/interop.md "Writing a controller").
//!
//!     fuzzyloop run --controller external --instance demo &
//!     cargo run --release --example pd_controller -- --instance demo
//!
//! u = J·q̈_d − Kd·(q̇ − q̇_d) − Kp·(q − q_d), clamped to ±u_max. With Kp = K·Λ = 2 N·m/rad and
//! Kd = J·Λ + K = 0.146 N·m·s/rad (Λ = 20 s⁻¹, K = 0.1 N·m·s/rad, J = 0.0023 kg·m²) this is the
//! paper's baseline (5.5), u = J·q̈_r − K·s, written as a PD: no friction compensation, so it
//! reaches the baseline's RMS error ≈ 0.13 rad (paper.md §6), not the robust law's.
//! Exits 0 after the plant's END_OF_RUN state.

use anyhow::{Context, Result};
use clap::Parser;
use fuzzyloop_client::{Client, Command, Controller, Options, Reference, State, ValidConfig};
use std::time::Duration;

#[derive(Parser)]
#[command(about = "PD controller for a fuzzyloop motor (an external controller)")]
struct Args {
    /// Instance of the run (`fuzzyloop run --controller external --instance NAME`).
    #[arg(long, default_value = "fuzzyloop")]
    instance: String,
    /// The run's config (trajectory, period, inertia, buffer); paper defaults when absent.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Proportional gain [N·m/rad].
    #[arg(long, default_value_t = 2.0)]
    kp: f64,
    /// Derivative gain [N·m·s/rad].
    #[arg(long, default_value_t = 0.146)]
    kd: f64,
    /// Output limit [N·m].
    #[arg(long, default_value_t = 5.0)]
    u_max: f64,
    /// Seconds to wait for the plant's first state.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
    /// Degrees of freedom this controller is built for (1, the motor; 2 shows the refusal of a
    /// peer of the wrong n).
    #[arg(long, default_value_t = 1)]
    dof: usize,
    /// Do not apply the config's controller real-time settings (SCHED_FIFO, CPU, mlock).
    #[arg(long)]
    no_rt: bool,
}

struct Pd<const N: usize> {
    reference: Reference<N>,
    inertia: f64,
    kp: f64,
    kd: f64,
    u_max: f64,
}

impl<const N: usize> Controller<N> for Pd<N> {
    fn on_state(&mut self, x: &State<N>) -> Command<N> {
        let d = self.reference.at(x.k);
        let u: [f64; N] = core::array::from_fn(|j| {
            let v = self.inertia * d.acceleration[j]
                - self.kd * (x.velocity[j] - d.velocity[j])
                - self.kp * (x.position[j] - d.position[j]);
            v.clamp(-self.u_max, self.u_max)
        });
        Command {
            u,
            desired_position: d.position,
            desired_velocity: d.velocity,
        }
    }
}

fn serve<const N: usize>(args: &Args, cfg: &ValidConfig) -> Result<()> {
    let opts = Options {
        plant_timeout: Duration::from_secs_f64(args.timeout),
        ..Options::new(&args.instance).with_config(cfg)
    };
    // Under the conditions of fuzzyloop's own controller (best effort: warnings, not errors).
    if !args.no_rt {
        let rt = fuzzyloop_client::apply_realtime(cfg)?;
        for w in &rt.warnings {
            eprintln!("pd_controller: real-time setting not applied: {w}");
        }
    }
    // (Before joining: the plant starts its clock when our command publisher appears, and
    // locking memory then would cost the first periods.) Join: a loop of another n or sample
    // version is refused here, naming both.
    let mut client = Client::<N>::connect(&opts)?;
    let mut pd = Pd::<N> {
        reference: Reference::from_config(cfg)?,
        // The motor's J (`plant.motor.inertia`); m1 of M(q) for another model.
        inertia: cfg.plant.inertia_lower_bound(),
        kp: args.kp,
        kd: args.kd,
        u_max: args.u_max,
    };
    let s = client.run(&mut pd)?;
    eprintln!(
        "pd_controller: {} commands, {} safe answers, refused {} (header) {} (foreign) {} (stale), {} skipped",
        s.commands, s.safe_answers, s.refused_header, s.refused_foreign, s.refused_stale, s.skipped
    );
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    let cfg = match &args.config {
        Some(p) => {
            ValidConfig::load(p)
                .with_context(|| format!("cannot load {}", p.display()))?
                .0
        }
        None => ValidConfig::default(),
    };
    match args.dof {
        1 => serve::<1>(&args, &cfg),
        2 => serve::<2>(&args, &cfg),
        n => anyhow::bail!("--dof {n}: this example is built for n = 1 or 2"),
    }
}
