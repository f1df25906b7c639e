//! `fuzzyloop bench multihost`: the loop across two hosts over Zenoh, like for like
//! (docs/multihost.md "Benchmark"). One invocation, one machine, one veth link made by
//! `scripts/netns-pair` for each point:
//!
//! - the **local** loop (`netns-pair --local`: plant, controller and logger in one namespace,
//!   same config and duration), before and after the sweep: the local response;
//! - for each added one-way delay and loss: **Zenoh's own ping/pong** (`--ping N`: the same
//!   crate, QoS and payload sizes as the bridges) and the **two-host loop** over that link;
//! - the loop's extra response over the local one, divided by Zenoh's round trip;
//! - where the loop **breaks** (misses above `--break-misses` of the ticks): bisected between
//!   the last delay that held and the first that broke.
//!
//! Every figure is read from the runs' files (report.json, ping.json, the bridges' and
//! delayers' stats), never from their text. Writes `multihost-<stamp>.{json,md,png}`.

use crate::report::RunReport;
use anyhow::{bail, Context, Result};
use fuzzyloop_config::ValidConfig;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// How netns-pair adds the delay (its `--delay-via`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DelayVia {
    /// tc netem where the kernel has it, else the NFQUEUE emulation.
    Auto,
    /// tc netem only (fails without sch_netem).
    Netem,
    /// The NFQUEUE emulation (fuzzyloop-netdelay) even where netem exists.
    Nfqueue,
}

/// Options of `bench multihost`.
pub struct MultihostOptions {
    pub config: ValidConfig,
    pub duration: Duration,
    pub delays: Vec<Duration>,
    /// Loss per direction [%].
    pub losses: Vec<f64>,
    pub ping: u64,
    /// Sweeps, one after the other; a point's figures are the median over them.
    pub rounds: u32,
    /// Broken: more than this share of the ticks missed [%].
    pub break_misses_pct: f64,
    /// Search for the break point (at loss 0) to this resolution; None: no search.
    pub break_resolution: Option<Duration>,
    /// Largest delay the search tries.
    pub break_max: Duration,
    pub netns_pair: Option<PathBuf>,
    pub delay_via: DelayVia,
    pub out: PathBuf,
}

/// One run of the loop across the link.
#[derive(Debug, Clone, Serialize)]
pub struct Point {
    /// Added one-way delay, each way [µs].
    pub delay_us: f64,
    /// Loss per direction [%].
    pub loss_pct: f64,
    /// "sweep" or "break-search".
    pub kind: &'static str,
    /// The round of this run (1, 2, …); 0 for a point of medians over `--rounds` rounds.
    pub round: u32,
    /// netem | nfqueue ("" without delay).
    pub delay_how: String,
    /// netem | iptables ("" without loss).
    pub loss_how: String,
    /// netns-pair's exit status (the plant host's `run`).
    pub exit_code: Option<i32>,
    pub ticks: u64,
    pub misses: u64,
    pub miss_pct: f64,
    pub safe_state_entries: u64,
    /// None: no command came in time to be measured.
    pub response_p50_us: Option<f64>,
    pub response_p99_us: Option<f64>,
    /// Zenoh's own round trip over the same link (None for the search's probes).
    pub zenoh_rtt_p50_us: Option<f64>,
    pub zenoh_rtt_p99_us: Option<f64>,
    pub zenoh_lost: Option<u64>,
    /// The plant bridge's round trip: state put to the link → its command back.
    pub bridge_rtt_p50_us: Option<f64>,
    /// Response p50 − local response p50.
    pub extra_p50_us: Option<f64>,
    /// extra p50 / Zenoh RTT p50 (target ≤ 1.2).
    pub extra_over_rtt_p50: Option<f64>,
    /// (response p99 − local p99) / Zenoh RTT p99.
    pub extra_over_rtt_p99: Option<f64>,
    /// Zenoh RTT p50 here − at delay 0 (same loss) − 2 × delay: the delay's own error.
    pub rtt_rise_error_us: Option<f64>,
    /// The delayers' stats (NFQUEUE emulation), one per end.
    pub netdelay: Vec<serde_json::Value>,
    /// The run's folder.
    pub dir: String,
}

/// The local reference.
#[derive(Debug, Clone, Serialize)]
pub struct Local {
    pub when: &'static str,
    pub ticks: u64,
    pub misses: u64,
    pub response_p50_us: f64,
    pub response_p99_us: f64,
    pub dir: String,
}

/// Where the loop breaks.
#[derive(Debug, Clone, Serialize)]
pub struct BreakPoint {
    pub threshold_pct: f64,
    /// The largest delay that held (None: delay 0 already broke).
    pub holds_up_to_us: Option<f64>,
    /// The smallest that broke (None: none up to `searched_up_to_us`).
    pub breaks_at_us: Option<f64>,
    pub searched_up_to_us: f64,
    pub resolution_us: f64,
}

/// netns-pair, and the environment that names the executables it runs.
struct Pair {
    script: PathBuf,
    config: PathBuf,
    duration: String,
    delay_via: DelayVia,
    runs: PathBuf,
    instance: u32,
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

/// The script: --netns-pair/$FUZZYLOOP_NETNS_PAIR, else the checkout this was built from,
/// else ./scripts.
fn find_script(given: Option<PathBuf>) -> Result<PathBuf> {
    if let Some(p) = given {
        if !p.is_file() {
            bail!("--netns-pair {}: no such file", p.display());
        }
        return Ok(p);
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/netns-pair");
    let here = PathBuf::from("scripts/netns-pair");
    for p in [built.clone(), here.clone()] {
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "scripts/netns-pair not found ({} nor {}): give --netns-pair PATH (or FUZZYLOOP_NETNS_PAIR)",
        built.display(),
        here.display()
    )
}

impl Pair {
    /// One netns-pair run into a new folder `tag`; `args` after the common ones.
    fn run(&mut self, tag: &str, args: &[String]) -> Result<(PathBuf, Option<i32>)> {
        let dir = self.runs.join(tag);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let log = dir.join("netns-pair.txt");
        let out = std::fs::File::create(&log)
            .with_context(|| format!("cannot create {}", log.display()))?;
        let err = out.try_clone()?;
        self.instance += 1;
        let mut cmd = Command::new(&self.script);
        cmd.arg("--duration")
            .arg(&self.duration)
            .arg("--config")
            .arg(&self.config)
            .arg("--instance")
            .arg(format!("mh{}-{}", std::process::id(), self.instance))
            .arg("--delay-via")
            .arg(format!("{:?}", self.delay_via).to_lowercase())
            .arg("--out")
            .arg(&dir)
            .args(args)
            .args(["--", "--no-plots"])
            .stdout(out)
            .stderr(err);
        // The executables beside this one, unless the caller named them.
        if let Ok(me) = std::env::current_exe() {
            cmd.env("FUZZYLOOP_BIN", &me);
            let bridge = me.with_file_name("fuzzyloop-bridge");
            if std::env::var_os("FUZZYLOOP_BRIDGE").is_none() && bridge.exists() {
                cmd.env("FUZZYLOOP_BRIDGE", bridge);
            }
        }
        let st = cmd
            .status()
            .with_context(|| format!("cannot start {}", self.script.display()))?;
        Ok((dir, st.code()))
    }
}

fn read_value(p: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

/// The plant host's run report of a netns-pair folder (its `plant/<run>/report.json`).
fn plant_report(dir: &Path, said: &Path) -> Result<RunReport> {
    let plant = dir.join("plant");
    let run_dir = std::fs::read_dir(&plant)
        .ok()
        .and_then(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .find(|p| p.is_dir() && !p.is_symlink())
        })
        .with_context(|| {
            format!(
                "no run in {} (netns-pair said: {})",
                plant.display(),
                std::fs::read_to_string(said)
                    .unwrap_or_default()
                    .lines()
                    .rev()
                    .take(15)
                    .collect::<Vec<_>>()
                    .into_iter()
                    .rev()
                    .collect::<Vec<_>>()
                    .join("\n")
            )
        })?;
    RunReport::read(&run_dir.join("report.json"))
}

fn local(pair: &mut Pair, when: &'static str) -> Result<Local> {
    let (dir, code) = pair.run(&format!("local-{when}"), &["--local".into()])?;
    let r = plant_report(&dir, &dir.join("netns-pair.txt"))?;
    if code != Some(0) {
        eprintln!(
            "warning: the local run ({when}) exited {code:?}: {}",
            dir.display()
        );
    }
    Ok(Local {
        when,
        ticks: r.ticks,
        misses: r.deadlines.misses,
        response_p50_us: r.latency_ns.response.p50 as f64 / 1e3,
        response_p99_us: r.latency_ns.response.p99 as f64 / 1e3,
        dir: dir.display().to_string(),
    })
}

fn point(
    pair: &mut Pair,
    delay: Duration,
    loss: f64,
    ping: u64,
    kind: &'static str,
    round: u32,
) -> Result<Point> {
    let mut args = Vec::new();
    if !delay.is_zero() {
        args.extend(["--delay".into(), format!("{}us", delay.as_micros())]);
    }
    if loss > 0.0 {
        args.extend(["--loss".into(), format!("{loss}%")]);
    }
    if ping > 0 {
        args.extend(["--ping".into(), ping.to_string()]);
    }
    let tag = match round {
        1 => format!("{kind}-{}us-loss{loss}", delay.as_micros()),
        r => format!("{kind}-{}us-loss{loss}-round{r}", delay.as_micros()),
    };
    let (dir, code) = pair.run(&tag, &args)?;
    let r = plant_report(&dir, &dir.join("netns-pair.txt"))?;
    let link = read_value(&dir.join("link.json")).unwrap_or_default();
    let ping_v = read_value(&dir.join("ping.json"));
    let rtt = |q: &str| ping_v.as_ref().and_then(|v| v["round_trip"][q].as_f64());
    let bridge = read_value(&dir.join("bridge-plant.json"));
    let netdelay = ["plant", "controller"]
        .iter()
        .filter_map(|s| read_value(&dir.join(format!("netdelay-{s}.json"))))
        .collect();
    let ticks = r.ticks;
    Ok(Point {
        delay_us: us(delay),
        loss_pct: loss,
        kind,
        round,
        delay_how: link["delay_how"].as_str().unwrap_or_default().into(),
        loss_how: link["loss_how"].as_str().unwrap_or_default().into(),
        exit_code: code,
        ticks,
        misses: r.deadlines.misses,
        miss_pct: 100.0 * r.deadlines.misses as f64 / ticks.max(1) as f64,
        safe_state_entries: r.deadlines.safe_state_entries,
        response_p50_us: (r.latency_ns.response.count > 0)
            .then(|| r.latency_ns.response.p50 as f64 / 1e3),
        response_p99_us: (r.latency_ns.response.count > 0)
            .then(|| r.latency_ns.response.p99 as f64 / 1e3),
        zenoh_rtt_p50_us: rtt("p50_us"),
        zenoh_rtt_p99_us: rtt("p99_us"),
        zenoh_lost: ping_v.as_ref().and_then(|v| v["lost"].as_u64()),
        bridge_rtt_p50_us: bridge.and_then(|b| b["commands"]["round_trip"]["p50_us"].as_f64()),
        extra_p50_us: None,
        extra_over_rtt_p50: None,
        extra_over_rtt_p99: None,
        rtt_rise_error_us: None,
        netdelay,
        dir: dir.display().to_string(),
    })
}

/// Fill in the figures relative to the local run and to the link without delay.
fn relate(points: &mut [Point], local_p50: f64, local_p99: f64) {
    // Each round against its own run at delay 0.
    let base: Vec<(f64, u32, f64)> = points
        .iter()
        .filter(|p| p.delay_us == 0.0)
        .filter_map(|p| Some((p.loss_pct, p.round, p.zenoh_rtt_p50_us?)))
        .collect();
    for p in points.iter_mut() {
        p.extra_p50_us = p.response_p50_us.map(|r| r - local_p50);
        p.extra_over_rtt_p50 = p
            .zenoh_rtt_p50_us
            .filter(|r| *r > 0.0)
            .zip(p.extra_p50_us)
            .map(|(r, e)| e / r);
        p.extra_over_rtt_p99 = p
            .zenoh_rtt_p99_us
            .filter(|r| *r > 0.0)
            .zip(p.response_p99_us)
            .map(|(r, e)| (e - local_p99) / r);
        let at0 = base
            .iter()
            .find(|(l, r, _)| *l == p.loss_pct && *r == p.round)
            .map(|b| b.2);
        p.rtt_rise_error_us = match (p.zenoh_rtt_p50_us, at0) {
            (Some(r), Some(r0)) if p.delay_us > 0.0 => Some(r - r0 - 2.0 * p.delay_us),
            _ => None,
        };
    }
}

/// The median of what is there (None if nothing is).
fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some((v[n / 2 - 1] + v[n / 2]) / 2.0),
    }
}

/// One point per (loss, delay) of the sweep: with one round its run, else the medians of
/// its runs' figures (each ratio the median of the runs' own ratios, since a run's ping and
/// loop are measured back to back) and their misses summed.
fn medians(runs: &[Point], rounds: u32) -> Vec<Point> {
    if rounds <= 1 {
        return runs.to_vec();
    }
    let mut out: Vec<Point> = Vec::new();
    for p in runs.iter().filter(|p| p.round == 1) {
        let same: Vec<&Point> = runs
            .iter()
            .filter(|q| q.delay_us == p.delay_us && q.loss_pct == p.loss_pct)
            .collect();
        let m = |f: fn(&Point) -> Option<f64>| median(same.iter().filter_map(|q| f(q)).collect());
        let (ticks, misses) = same
            .iter()
            .fold((0, 0), |(t, n), q| (t + q.ticks, n + q.misses));
        out.push(Point {
            round: 0,
            // A run killed by a signal (None) or failed (non-zero) is what the point shows.
            exit_code: if same.iter().any(|q| q.exit_code.is_none()) {
                None
            } else {
                same.iter()
                    .find_map(|q| q.exit_code.filter(|c| *c != 0))
                    .or(p.exit_code)
            },
            ticks,
            misses,
            miss_pct: 100.0 * misses as f64 / ticks.max(1) as f64,
            safe_state_entries: same.iter().map(|q| q.safe_state_entries).sum(),
            response_p50_us: m(|q| q.response_p50_us),
            response_p99_us: m(|q| q.response_p99_us),
            zenoh_rtt_p50_us: m(|q| q.zenoh_rtt_p50_us),
            zenoh_rtt_p99_us: m(|q| q.zenoh_rtt_p99_us),
            zenoh_lost: same
                .iter()
                .any(|q| q.zenoh_lost.is_some())
                .then(|| same.iter().filter_map(|q| q.zenoh_lost).sum()),
            bridge_rtt_p50_us: m(|q| q.bridge_rtt_p50_us),
            extra_p50_us: m(|q| q.extra_p50_us),
            extra_over_rtt_p50: m(|q| q.extra_over_rtt_p50),
            extra_over_rtt_p99: m(|q| q.extra_over_rtt_p99),
            rtt_rise_error_us: m(|q| q.rtt_rise_error_us),
            netdelay: Vec::new(),
            dir: format!("the {} rounds' folders", same.len()),
            ..p.clone()
        });
    }
    out
}

fn say(p: &Point) {
    let f = |v: Option<f64>, d: usize| v.map_or("-".into(), |v| format!("{v:.d$}"));
    eprintln!(
        "multihost: delay {:.0} us, loss {} %{}: response p50 {} / p99 {} us, misses {} ({:.2} %), Zenoh RTT p50 {} / p99 {} us, extra/RTT {}",
        p.delay_us,
        p.loss_pct,
        if p.delay_how.is_empty() { String::new() } else { format!(" ({})", p.delay_how) },
        f(p.response_p50_us, 1),
        f(p.response_p99_us, 1),
        p.misses,
        p.miss_pct,
        f(p.zenoh_rtt_p50_us, 1),
        f(p.zenoh_rtt_p99_us, 1),
        f(p.extra_over_rtt_p50, 2),
    );
}

/// Run the bench; returns the JSON report path.
pub fn multihost(opts: MultihostOptions) -> Result<PathBuf> {
    if opts.delays.is_empty() || opts.losses.is_empty() {
        bail!("give at least one --delays and one --loss value");
    }
    if let Some(l) = opts.losses.iter().find(|l| !(0.0..100.0).contains(*l)) {
        bail!("--loss {l}: a share of packets in [0, 100) %");
    }
    if !rustix::process::geteuid().is_root() {
        bail!("bench multihost makes network namespaces: run it as root");
    }
    let script = find_script(opts.netns_pair.clone())?;
    // netns-pair runs fuzzyloop-bridge (and fuzzyloop-netdelay where the kernel has no netem):
    // `cargo run` built only this executable, so say what to build before any namespace exists.
    let me = std::env::current_exe().context("cannot find the fuzzyloop executable")?;
    // As netns-pair looks: $FUZZYLOOP_BRIDGE, else beside us; the delayer beside the bridge.
    let bridge = std::env::var_os("FUZZYLOOP_BRIDGE")
        .map(PathBuf::from)
        .unwrap_or_else(|| me.with_file_name("fuzzyloop-bridge"));
    let netdelay = std::env::var_os("FUZZYLOOP_NETDELAY")
        .map(PathBuf::from)
        .unwrap_or_else(|| bridge.with_file_name("fuzzyloop-netdelay"));
    for (found, var) in [
        (bridge, "FUZZYLOOP_BRIDGE"),
        (netdelay, "FUZZYLOOP_NETDELAY"),
    ] {
        if !found.exists() {
            bail!(
                "{} not found: build it beside {} with `cargo build --release -p fuzzyloop-bridge` (or name it in ${var})",
                found.display(),
                me.display()
            );
        }
    }
    let (cfg, _) = opts
        .config
        .modified(|c| c.timing.duration = opts.duration)?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let runs = opts.out.join(format!("multihost-{stamp}-runs"));
    std::fs::create_dir_all(&runs).with_context(|| format!("cannot create {}", runs.display()))?;
    let cfg_path = runs.join("config.toml");
    std::fs::write(&cfg_path, cfg.to_toml_string())
        .with_context(|| format!("cannot write {}", cfg_path.display()))?;
    let mut pair = Pair {
        script,
        config: cfg_path,
        duration: format!("{}ms", opts.duration.as_millis()),
        delay_via: opts.delay_via,
        runs,
        instance: 0,
    };
    let mut locals = vec![local(&mut pair, "before")?];
    eprintln!(
        "multihost: local response p50 {:.1} / p99 {:.1} us, misses {}",
        locals[0].response_p50_us, locals[0].response_p99_us, locals[0].misses
    );
    let mut runs = Vec::new();
    for round in 1..=opts.rounds.max(1) {
        for &loss in &opts.losses {
            for &d in &opts.delays {
                let p = point(&mut pair, d, loss, opts.ping, "sweep", round)?;
                say(&p);
                runs.push(p);
            }
        }
    }
    // The break search starts from the sweep's points: their misses summed over the rounds
    // (a bad round counts; its probes are single runs).
    let mut points = medians(&runs, opts.rounds);
    let broken = |p: &Point| p.miss_pct > opts.break_misses_pct;
    let mut brk = None;
    if let Some(res) = opts.break_resolution.filter(|r| !r.is_zero()) {
        // At the smallest loss of the sweep (0 by default), from the sweep's points.
        let loss = opts.losses.iter().copied().fold(f64::INFINITY, f64::min);
        let mut swept: Vec<&Point> = points.iter().filter(|p| p.loss_pct == loss).collect();
        swept.sort_by(|a, b| a.delay_us.total_cmp(&b.delay_us));
        let first_broken = swept.iter().position(|p| broken(p));
        let mut lo = match first_broken {
            Some(0) => None,
            Some(i) => Some(Duration::from_secs_f64(swept[i - 1].delay_us / 1e6)),
            None => swept
                .last()
                .map(|p| Duration::from_secs_f64(p.delay_us / 1e6)),
        };
        let mut hi = first_broken.map(|i| Duration::from_secs_f64(swept[i].delay_us / 1e6));
        let mut probes = Vec::new();
        // Nothing broke: double the delay until it does (or the limit).
        while hi.is_none() {
            let next = lo.map_or(Duration::from_micros(100), |l| (l * 2).max(l + res));
            if next > opts.break_max {
                break;
            }
            let p = point(&mut pair, next, loss, 0, "break-search", 1)?;
            say(&p);
            if broken(&p) {
                hi = Some(next);
            } else {
                lo = Some(next);
            }
            probes.push(p);
        }
        if let (Some(mut l), Some(mut h)) = (lo, hi) {
            while h - l > res {
                let mid = Duration::from_micros(((l + h) / 2).as_micros() as u64);
                let p = point(&mut pair, mid, loss, 0, "break-search", 1)?;
                say(&p);
                if broken(&p) {
                    h = mid;
                } else {
                    l = mid;
                }
                probes.push(p);
            }
            (lo, hi) = (Some(l), Some(h));
        }
        points.extend(probes);
        brk = Some(BreakPoint {
            threshold_pct: opts.break_misses_pct,
            holds_up_to_us: lo.map(us),
            breaks_at_us: hi.map(us),
            searched_up_to_us: hi.map_or(us(opts.break_max), us),
            resolution_us: us(res),
        });
    }
    locals.push(local(&mut pair, "after")?);
    let n = locals.len() as f64;
    let local_p50 = locals.iter().map(|l| l.response_p50_us).sum::<f64>() / n;
    let local_p99 = locals.iter().map(|l| l.response_p99_us).sum::<f64>() / n;
    // The sweep's points again, now from the runs with their ratios (one round: the runs
    // themselves); the probes stay.
    relate(&mut runs, local_p50, local_p99);
    let mut probes: Vec<Point> = points.into_iter().filter(|p| p.kind != "sweep").collect();
    relate(&mut probes, local_p50, local_p99);
    points = medians(&runs, opts.rounds);
    points.extend(probes);

    let m = crate::bench::machine();
    let machine = m.label();
    let delay_how: Vec<&str> = {
        let mut v: Vec<&str> = points
            .iter()
            .map(|p| p.delay_how.as_str())
            .filter(|h| !h.is_empty())
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let md = markdown(
        &opts,
        &cfg,
        &machine,
        &locals,
        local_p50,
        &points,
        brk.as_ref(),
    );
    print!("{md}");
    let base = opts.out.join(format!("multihost-{stamp}"));
    let json_path = base.with_extension("json");
    std::fs::write(
        &json_path,
        serde_json::to_string_pretty(&serde_json::json!({
            "duration_s": fuzzyloop_config::to_seconds(opts.duration),
            "period_s": fuzzyloop_config::to_seconds(cfg.timing.period),
            "ping_count": opts.ping,
            "delay_via": format!("{:?}", opts.delay_via).to_lowercase(),
            "delay_how": delay_how,
            "machine": m,
            "build": fuzzyloop_ipc::build_id(),
            "config": cfg.to_toml_string(),
            "local": locals,
            "local_response_p50_us": local_p50,
            "local_response_p99_us": local_p99,
            "rounds": opts.rounds,
            "points": points,
            "round_runs": if opts.rounds > 1 { serde_json::to_value(&runs)? } else { serde_json::Value::Null },
            "break": brk,
        }))?,
    )
    .with_context(|| format!("cannot write {}", json_path.display()))?;
    let md_path = base.with_extension("md");
    std::fs::write(&md_path, &md).with_context(|| format!("cannot write {}", md_path.display()))?;
    let png_path = base.with_extension("png");
    let title = format!(
        "bench multihost on {machine}; delay by {}{}",
        if delay_how.is_empty() {
            "-".into()
        } else {
            delay_how.join(", ")
        },
        if opts.rounds > 1 {
            format!("; medians of {} rounds", opts.rounds)
        } else {
            String::new()
        }
    );
    write_plot(
        &png_path,
        &title,
        &points,
        local_p50,
        us(cfg.timing.period),
        opts.break_misses_pct,
    )?;
    println!(
        "{}\n{}\n{}",
        json_path.display(),
        md_path.display(),
        png_path.display()
    );
    Ok(json_path)
}

fn markdown(
    opts: &MultihostOptions,
    cfg: &ValidConfig,
    machine: &str,
    locals: &[Local],
    local_p50: f64,
    points: &[Point],
    brk: Option<&BreakPoint>,
) -> String {
    let f = |v: Option<f64>, d: usize| v.map_or("-".into(), |v| format!("{v:.d$}"));
    let mut md = format!(
        "machine: {machine}\n\nbench multihost: each run {} s, period {} s, over a veth pair between two network namespaces (scripts/netns-pair, TCP); Zenoh ping/pong {} round trips per point; delay and loss on both ends (each way).\n\n",
        fuzzyloop_config::to_seconds(opts.duration),
        fuzzyloop_config::to_seconds(cfg.timing.period),
        opts.ping,
    );
    for l in locals {
        md += &format!(
            "local run ({}): response p50 {:.1} us, p99 {:.1} us, misses {} of {} ticks\n",
            l.when, l.response_p50_us, l.response_p99_us, l.misses, l.ticks
        );
    }
    if opts.rounds > 1 {
        md += &format!("\nEach point: the median of {} rounds (misses: their sum); each round's runs are in the JSON (`round_runs`).\n", opts.rounds);
    }
    md += &format!("\nextra = response p50 − local p50 ({local_p50:.1} us, the mean of the local runs); RTT rise error = Zenoh RTT p50 − its value at delay 0 − 2 × delay.\n\n");
    md += "| delay each way [us] | loss [%] | delay by | response p50 / p99 [us] | misses (% of ticks) | Zenoh RTT p50 / p99 [us] | RTT rise error [us] | extra p50 [us] | extra / RTT p50 | extra / RTT p99 |\n|---|---|---|---|---|---|---|---|---|---|\n";
    for p in points.iter().filter(|p| p.kind == "sweep") {
        md += &format!(
            "| {:.0} | {} | {} | {} / {} | {} ({:.2}) | {} / {} | {} | {} | {} | {} |\n",
            p.delay_us,
            p.loss_pct,
            if p.delay_how.is_empty() {
                "-"
            } else {
                p.delay_how.as_str()
            },
            f(p.response_p50_us, 1),
            f(p.response_p99_us, 1),
            p.misses,
            p.miss_pct,
            f(p.zenoh_rtt_p50_us, 1),
            f(p.zenoh_rtt_p99_us, 1),
            f(p.rtt_rise_error_us, 1),
            f(p.extra_p50_us, 1),
            f(p.extra_over_rtt_p50, 2),
            f(p.extra_over_rtt_p99, 2),
        );
    }
    if let Some(b) = brk {
        md += &format!("\nbreak point (misses > {} % of ticks): ", b.threshold_pct);
        md += &match (b.holds_up_to_us, b.breaks_at_us) {
            (_, None) => format!("none up to {:.0} us each way", b.searched_up_to_us),
            (None, Some(h)) => format!("broken already at {h:.0} us"),
            (Some(l), Some(h)) => format!(
                "holds at {l:.0} us each way, breaks at {h:.0} us (resolution {:.0} us)",
                b.resolution_us
            ),
        };
        md += "\n";
        let probes: Vec<&Point> = points.iter().filter(|p| p.kind != "sweep").collect();
        if !probes.is_empty() {
            md += "\n| probe delay [us] | response p50 / p99 [us] | misses (% of ticks) |\n|---|---|---|\n";
            for p in probes {
                md += &format!(
                    "| {:.0} | {} / {} | {} ({:.2}) |\n",
                    p.delay_us,
                    f(p.response_p50_us, 1),
                    f(p.response_p99_us, 1),
                    p.misses,
                    p.miss_pct
                );
            }
        }
    }
    md
}

/// Response p50/p99 and Zenoh's RTT against the delay (log y), and the misses.
fn write_plot(
    path: &Path,
    title: &str,
    points: &[Point],
    local_p50: f64,
    period_us: f64,
    threshold_pct: f64,
) -> Result<()> {
    use crate::plot::{write_png_titled, Panel, Series};
    use plotters::style::RGBColor;
    const LOSS_COLORS: [(RGBColor, RGBColor); 3] = [
        (RGBColor(31, 119, 180), RGBColor(140, 190, 230)),
        (RGBColor(214, 39, 40), RGBColor(240, 150, 150)),
        (RGBColor(148, 103, 189), RGBColor(200, 170, 230)),
    ];
    let green = (RGBColor(0, 140, 0), RGBColor(130, 200, 130));
    let gray = RGBColor(120, 120, 120);
    let black = RGBColor(0, 0, 0);
    let mut losses: Vec<f64> = points.iter().map(|p| p.loss_pct).collect();
    losses.sort_by(f64::total_cmp);
    losses.dedup();
    let sorted = |loss: f64, all: bool| {
        let mut v: Vec<&Point> = points
            .iter()
            .filter(|p| p.loss_pct == loss && (all || p.kind == "sweep"))
            .collect();
        v.sort_by(|a, b| a.delay_us.total_cmp(&b.delay_us));
        v
    };
    let xs: Vec<f64> = points.iter().map(|p| p.delay_us).collect();
    let (x0, x1) = (
        xs.iter().copied().fold(f64::INFINITY, f64::min),
        xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    let mut lat = Vec::new();
    let mut miss = Vec::new();
    for (i, &loss) in losses.iter().enumerate() {
        let (c50, c99) = LOSS_COLORS[i % LOSS_COLORS.len()];
        let all = sorted(loss, true);
        let sweep = sorted(loss, false);
        let pts = |v: &[&Point], f: fn(&Point) -> Option<f64>| {
            v.iter()
                .filter_map(|p| Some((p.delay_us, f(p)?)))
                .collect::<Vec<_>>()
        };
        lat.push(Series::new(
            format!("loop response p50, loss {loss} %"),
            pts(&all, |p| p.response_p50_us),
            c50,
        ));
        lat.push(Series::new(
            format!("loop response p99, loss {loss} %"),
            pts(&all, |p| p.response_p99_us),
            c99,
        ));
        if i == 0 {
            lat.push(Series::new(
                format!("Zenoh RTT p50, loss {loss} %"),
                pts(&sweep, |p| p.zenoh_rtt_p50_us),
                green.0,
            ));
            lat.push(Series::new(
                format!("Zenoh RTT p99, loss {loss} %"),
                pts(&sweep, |p| p.zenoh_rtt_p99_us),
                green.1,
            ));
            // Where the loop would be if its extra were exactly Zenoh's round trip.
            let expected = pts(&sweep, |p| p.zenoh_rtt_p50_us)
                .into_iter()
                .map(|(x, y)| (x, y + local_p50))
                .collect();
            lat.push(Series::dashed(
                "local response p50 + Zenoh RTT p50",
                expected,
                gray,
            ));
        }
        miss.push(Series::new(
            format!("misses, loss {loss} %"),
            pts(&all, |p| Some(p.miss_pct)),
            c50,
        ));
        miss.push(Series::markers("", pts(&all, |p| Some(p.miss_pct)), c50));
    }
    lat.push(Series::dashed(
        "period (deadline)",
        vec![(x0, period_us), (x1, period_us)],
        black,
    ));
    miss.push(Series::dashed(
        format!("break threshold {threshold_pct} %"),
        vec![(x0, threshold_pct), (x1, threshold_pct)],
        black,
    ));
    let panels = [
        Panel {
            title: "Response (state published -> command at plant) and Zenoh's own round trip"
                .into(),
            x_label: "added delay, each way [us]",
            y_label: "latency [us]",
            series: lat,
            log_y: true,
        },
        Panel {
            title: "Deadline misses".into(),
            x_label: "added delay, each way [us]",
            y_label: "misses [% of ticks]",
            series: miss,
            log_y: false,
        },
    ];
    write_png_titled(path, Some(title), &panels, 1100)
}

#[cfg(test)]
mod tests {
    use super::{medians, relate, Point};

    fn p(delay_us: f64, loss_pct: f64, resp: f64, rtt: Option<f64>) -> Point {
        Point {
            delay_us,
            loss_pct,
            kind: "sweep",
            round: 1,
            delay_how: String::new(),
            loss_how: String::new(),
            exit_code: Some(0),
            ticks: 1000,
            misses: 0,
            miss_pct: 0.0,
            safe_state_entries: 0,
            response_p50_us: Some(resp),
            response_p99_us: Some(resp * 2.0),
            zenoh_rtt_p50_us: rtt,
            zenoh_rtt_p99_us: rtt.map(|r| r * 2.0),
            zenoh_lost: Some(0),
            bridge_rtt_p50_us: None,
            extra_p50_us: None,
            extra_over_rtt_p50: None,
            extra_over_rtt_p99: None,
            rtt_rise_error_us: None,
            netdelay: Vec::new(),
            dir: String::new(),
        }
    }

    #[test]
    fn extra_response_is_over_the_local_one_and_rise_error_over_twice_the_delay() {
        let mut v = vec![
            p(0.0, 0.0, 300.0, Some(200.0)),
            p(100.0, 0.0, 510.0, Some(410.0)),
            p(100.0, 1.0, 600.0, Some(430.0)),
            p(400.0, 0.0, 1200.0, None),
        ];
        relate(&mut v, 60.0, 100.0);
        assert_eq!(v[0].extra_p50_us, Some(240.0));
        assert_eq!(v[0].extra_over_rtt_p50, Some(1.2));
        assert_eq!(v[0].extra_over_rtt_p99, Some((600.0 - 100.0) / 400.0));
        assert_eq!(v[0].rtt_rise_error_us, None);
        // 410 − 200 − 2 × 100.
        assert_eq!(v[1].rtt_rise_error_us, Some(10.0));
        // No delay-0 point at 1 % loss to compare with; none without a ping.
        assert_eq!(v[2].rtt_rise_error_us, None);
        assert_eq!(v[3].extra_over_rtt_p50, None);
        assert_eq!(v[3].extra_p50_us, Some(1140.0));
        // No command in time: no response, no extra.
        let mut none = vec![p(500.0, 0.0, 0.0, Some(1200.0))];
        none[0].response_p50_us = None;
        none[0].response_p99_us = None;
        relate(&mut none, 60.0, 100.0);
        assert_eq!(none[0].extra_p50_us, None);
        assert_eq!(none[0].extra_over_rtt_p50, None);
        assert_eq!(none[0].extra_over_rtt_p99, None);
    }

    #[test]
    fn rounds_give_each_point_the_medians_of_its_runs_and_the_sum_of_its_misses() {
        let mut runs = Vec::new();
        for (round, (resp, rtt, misses)) in
            [(300.0, 200.0, 3), (280.0, 250.0, 1), (500.0, 210.0, 8)]
                .into_iter()
                .enumerate()
        {
            let mut a = p(0.0, 0.0, resp, Some(rtt));
            a.round = round as u32 + 1;
            a.misses = misses;
            let mut b = p(100.0, 0.0, resp + 200.0, Some(rtt + 200.0));
            b.round = a.round;
            runs.extend([a, b]);
        }
        relate(&mut runs, 60.0, 100.0);
        let m = medians(&runs, 3);
        assert_eq!(m.len(), 2, "one point per delay");
        let at0 = &m[0];
        assert_eq!((at0.delay_us, at0.round), (0.0, 0));
        assert_eq!(at0.response_p50_us, Some(300.0));
        assert_eq!(at0.zenoh_rtt_p50_us, Some(210.0));
        // The runs' own ratios are 240/200, 220/250, 440/210: their median, not 240/210.
        assert_eq!(at0.extra_over_rtt_p50, Some(1.2));
        assert_eq!((at0.misses, at0.ticks), (12, 3000));
        assert!((at0.miss_pct - 0.4).abs() < 1e-12);
        // Each round's rise against its own delay-0 run: 0 in every round.
        assert_eq!(m[1].rtt_rise_error_us, Some(0.0));
        // One round: the runs as they are.
        let one: Vec<Point> = runs.iter().filter(|r| r.round == 1).cloned().collect();
        assert_eq!(medians(&one, 1).len(), 2);
    }
}
