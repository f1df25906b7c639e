//! `fuzzyloop bench controllers`: fuzzyloop's own controller beside external controllers (the
//! user's processes, e.g. the shipped Rust, C and Python PD examples), in one invocation under
//! the same conditions: the same config (plant priority, CPU, PM QoS, wait strategy, period),
//! interleaved round by round so that machine noise falls on all alike. Each run is a normal
//! `run` (`--controller external` for the external ones, which the bench starts with
//! `--instance NAME --config F` appended); the figures are the plant's own: the controller
//! response (state published → command at the plant) p50/p99 and the deadline misses.

use crate::run::{self, External, RunOptions};
use anyhow::{bail, Context, Result};
use fuzzyloop_config::ValidConfig;
use fuzzyloop_rt::Percentiles;
use fuzzyloop_services::summary::{self, PlantSummary};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// One controller under test: "builtin", or a label and the command that starts it.
#[derive(Debug, Clone)]
pub struct Contender {
    /// Its name in the table.
    pub label: String,
    /// None: fuzzyloop's own controller; else the program and its arguments.
    pub command: Option<Vec<String>>,
}

/// `--controller builtin` or `--controller LABEL=COMMAND…` (split at whitespace).
pub fn parse_contender(s: &str) -> Result<Contender, String> {
    if s == "builtin" {
        return Ok(Contender {
            label: "builtin".into(),
            command: None,
        });
    }
    let Some((label, cmd)) = s.split_once('=') else {
        return Err(format!(
            "{s:?}: `builtin` or `LABEL=COMMAND` (e.g. rust=target/release/examples/pd_controller)"
        ));
    };
    let words: Vec<String> = cmd.split_whitespace().map(String::from).collect();
    if label.is_empty() || words.is_empty() {
        return Err(format!("{s:?}: LABEL=COMMAND needs both"));
    }
    Ok(Contender {
        label: label.into(),
        command: Some(words),
    })
}

/// Options of `bench controllers`.
pub struct ControllersOptions {
    pub config: ValidConfig,
    pub duration: std::time::Duration,
    pub rounds: u32,
    pub contenders: Vec<Contender>,
    pub out: PathBuf,
}

#[derive(Debug, Clone, Serialize)]
struct RoundResult {
    round: u32,
    ticks: u64,
    misses: u64,
    safe_state_entries: u64,
    response_ns: Percentiles,
}

#[derive(Debug, Clone, Serialize)]
struct ContenderResult {
    label: String,
    command: Option<Vec<String>>,
    rounds: Vec<RoundResult>,
    /// Medians over the rounds of the per-round p50 / p99 [ns].
    response_p50_ns: u64,
    response_p99_ns: u64,
    misses: u64,
    /// response_p50 / the builtin's (None without a builtin).
    p50_ratio_to_builtin: Option<f64>,
}

fn median(mut v: Vec<u64>) -> u64 {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

struct Peer(Child);

impl Drop for Peer {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(Some(_))) {
            return; // Reaped already: its pid may be another process's by now.
        }
        // Our own child, not yet reaped (so its pid is still its own).
        let pid = rustix::process::Pid::from_child(&self.0);
        let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        for _ in 0..100 {
            if matches!(self.0.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn one_run(
    cfg: &ValidConfig,
    c: &Contender,
    round: u32,
    work: &Path,
    cfg_path: &Path,
) -> Result<PlantSummary> {
    let (rcfg, _) = cfg.modified(|rcfg| {
        rcfg.ipc.instance = format!("benchc{}-{}-{round}", std::process::id(), c.label);
    })?;
    let log = work.join(format!("{}-{round}.log", c.label));
    let mut peer = match &c.command {
        None => None,
        Some(words) => {
            let f = std::fs::File::create(&log)
                .with_context(|| format!("cannot create {}", log.display()))?;
            let child = Command::new(&words[0])
                .args(&words[1..])
                .args(["--instance", &rcfg.ipc.instance, "--config"])
                .arg(cfg_path)
                .stdin(Stdio::null())
                .stdout(f.try_clone()?)
                .stderr(f)
                .spawn()
                .with_context(|| format!("cannot start {:?} ({})", words, c.label))?;
            Some(Peer(child))
        }
    };
    let result = run::run(RunOptions {
        config: rcfg,
        out: Some(work.to_path_buf()),
        require_rt: false,
        plots: false,
        quiet: true,
        report: false,
        json: false,
        thresholds: Default::default(),
        external: c.command.as_ref().map(|_| External::Controller),
        peer_timeout: std::time::Duration::from_secs(30),
    });
    let run_dir = match result {
        Ok(d) => d,
        Err(e) => {
            // The peer's own words say why it never joined (a wrong build, a bad option…).
            let mut why = format!("round {round}, {}", c.label);
            if let Some(p) = peer.as_mut() {
                if let Ok(Some(status)) = p.0.try_wait() {
                    let text = std::fs::read_to_string(&log).unwrap_or_default();
                    let head: Vec<&str> = text
                        .lines()
                        .filter(|l| !l.trim().is_empty())
                        .take(3)
                        .collect();
                    why = format!(
                        "{why}: the controller exited ({status}) before it joined; its output ({}) begins:\n  {}",
                        log.display(),
                        head.join("\n  ")
                    );
                }
            }
            return Err(e.context(why));
        }
    };
    drop(peer);
    summary::read(&run_dir.join("plant.json"))
}

/// Run the bench; prints the table and writes `controllers-<stamp>.json` / `.md` into `out`.
pub fn controllers(opts: ControllersOptions) -> Result<PathBuf> {
    if opts.contenders.is_empty() {
        bail!("give at least one --controller (builtin, or LABEL=COMMAND)");
    }
    let (cfg, _) = opts.config.modified(|cfg| {
        cfg.timing.duration = opts.duration;
        cfg.rt.connect_timeout = std::time::Duration::from_secs(30);
    })?;
    let work = opts.out.join("controllers-runs");
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    // The file the external controllers read (period, trajectory, RT settings, buffer).
    let cfg_path = work.join("config.toml");
    std::fs::write(&cfg_path, cfg.to_toml_string())
        .with_context(|| format!("cannot write {}", cfg_path.display()))?;
    let mut results: Vec<ContenderResult> = opts
        .contenders
        .iter()
        .map(|c| ContenderResult {
            label: c.label.clone(),
            command: c.command.clone(),
            rounds: Vec::new(),
            response_p50_ns: 0,
            response_p99_ns: 0,
            misses: 0,
            p50_ratio_to_builtin: None,
        })
        .collect();
    for round in 1..=opts.rounds {
        for (c, r) in opts.contenders.iter().zip(results.iter_mut()) {
            eprintln!("round {round}: {}", c.label);
            let p = one_run(&cfg, c, round, &work, &cfg_path)?;
            r.rounds.push(RoundResult {
                round,
                ticks: p.ticks,
                misses: p.deadline_misses,
                safe_state_entries: p.safe_state_entries,
                response_ns: p.latency_ns.response,
            });
        }
    }
    for r in results.iter_mut() {
        r.response_p50_ns = median(r.rounds.iter().map(|x| x.response_ns.p50).collect());
        r.response_p99_ns = median(r.rounds.iter().map(|x| x.response_ns.p99).collect());
        r.misses = r.rounds.iter().map(|x| x.misses).sum();
    }
    let builtin = results
        .iter()
        .find(|r| r.command.is_none())
        .map(|r| r.response_p50_ns);
    for r in results.iter_mut() {
        r.p50_ratio_to_builtin = builtin
            .filter(|b| *b > 0)
            .map(|b| r.response_p50_ns as f64 / b as f64);
    }
    let m = crate::bench::machine();
    let machine = m.label();
    let mut md = format!(
        "machine: {machine}\n\ncontrollers: {} round(s) of {} s each, interleaved; period {} s, plant SCHED_FIFO {} on CPU {}, controller settings rt.controller_priority {} / rt.controller_cpu {} (the external ones apply them themselves), rt.wait {:?}, cpu_dma_latency {:?}\n\n",
        opts.rounds,
        fuzzyloop_config::to_seconds(opts.duration),
        fuzzyloop_config::to_seconds(cfg.timing.period),
        cfg.rt.plant_priority,
        cfg.rt.plant_cpu,
        cfg.rt.controller_priority,
        cfg.rt.controller_cpu,
        cfg.rt.wait,
        cfg.rt.cpu_dma_latency_us
    );
    md += "| controller | response p50 [us] | response p99 [us] | p50 / builtin | misses (all rounds) | ticks |\n|---|---|---|---|---|---|\n";
    for r in &results {
        md += &format!(
            "| {} | {:.1} | {:.1} | {} | {} | {} |\n",
            r.label,
            r.response_p50_ns as f64 / 1e3,
            r.response_p99_ns as f64 / 1e3,
            r.p50_ratio_to_builtin
                .map(|x| format!("{x:.2}"))
                .unwrap_or_else(|| "-".into()),
            r.misses,
            r.rounds.iter().map(|x| x.ticks).sum::<u64>()
        );
    }
    print!("{md}");
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let json_path = opts.out.join(format!("controllers-{stamp}.json"));
    std::fs::write(
        &json_path,
        serde_json::to_string_pretty(&serde_json::json!({
            "duration_s": fuzzyloop_config::to_seconds(opts.duration),
            "rounds": opts.rounds,
            "machine": m,
            "build": fuzzyloop_ipc::build_id(),
            "config": cfg.to_toml_string(),
            "controllers": results,
        }))?,
    )
    .with_context(|| format!("cannot write {}", json_path.display()))?;
    let png_path = opts.out.join(format!("controllers-{stamp}.png"));
    write_plot(
        &png_path,
        &results,
        &machine,
        opts.rounds,
        fuzzyloop_config::to_seconds(opts.duration),
    )?;
    let md_path = opts.out.join(format!("controllers-{stamp}.md"));
    std::fs::write(&md_path, &md).with_context(|| format!("cannot write {}", md_path.display()))?;
    println!(
        "{}\n{}\n{}",
        json_path.display(),
        md_path.display(),
        png_path.display()
    );
    Ok(json_path)
}

/// The response latency of each contender by percentile (median over the rounds), on a log
/// scale: x is the number of nines (p50 at 0.3, p90 at 1, p99 at 2, p99.9 at 3).
fn write_plot(
    path: &Path,
    results: &[ContenderResult],
    machine: &str,
    rounds: u32,
    duration: f64,
) -> Result<()> {
    use crate::plot::{write_png_titled, Panel, Series};
    use plotters::style::RGBColor;
    const COLORS: [RGBColor; 6] = [
        RGBColor(0, 0, 0),
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
    ];
    let nines = |q: f64| -(1.0 - q).log10();
    let series = results
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let pick = |f: fn(&Percentiles) -> u64| {
                median(r.rounds.iter().map(|x| f(&x.response_ns)).collect()) as f64 / 1e3
            };
            let points = vec![
                (nines(0.5), pick(|p| p.p50)),
                (nines(0.9), pick(|p| p.p90)),
                (nines(0.99), pick(|p| p.p99)),
                (nines(0.999), pick(|p| p.p99_9)),
            ];
            Series::new(r.label.clone(), points, COLORS[i % COLORS.len()])
        })
        .collect();
    let panel = Panel {
        title: format!(
            "Response latency (state published -> command at plant), median of {rounds} x {duration} s"
        ),
        x_label: "percentile, in nines: 0.3 = p50, 1 = p90, 2 = p99, 3 = p99.9",
        y_label: "response latency [us]",
        series,
        log_y: true,
    };
    write_png_titled(
        path,
        Some(&format!("bench controllers on {machine}")),
        &[panel],
        1100,
    )
}
