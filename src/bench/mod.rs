//! `fuzzyloop bench jitter`: the three-process loop and cyclictest, alternately, with the same
//! period, priority and CPU, so both see the same hypervisor noise. Figures go to
//! `docs/results/` as JSON (every percentile, counts, machine), Markdown and PNG.
//!
//! - [`env`]: the machine the figures come from, and the hypervisor's steal time.
//! - [`load`]: the stress-ng background load of both halves of a round.
//! - [`cyclictest`]: running cyclictest like the loop and reading what it wrote.
//! - [`measure`]: the loop's accumulators over rounds and round 1's response series.
//! - [`hist`]: histograms and the percentiles and ratios taken of them.
//! - [`results`]: the JSON report's types and its Markdown table.
//! - [`figures`]: the latency tail and time series PNGs.

mod cyclictest;
mod env;
mod figures;
mod hist;
mod load;
mod measure;
mod results;

pub(crate) use env::machine;
pub use load::Load;

use crate::run::{self, RunOptions, Summaries};
use anyhow::{Context, Result};
use cyclictest::{cyclictest, CtResult};
use env::steal_ticks;
use fuzzyloop_config::{CpuDmaLatency, ValidConfig, WaitMode};
use fuzzyloop_engine::with_dof;
use hist::{add_buckets, percentiles, ratio};
use load::{have, start_load};
use measure::FloorAcc;
use measure::{LoopAcc, ResponseSeries, LOOP_HISTOGRAMS};
use results::{
    markdown, wait_name, Condition, Cpus, CyclictestTotals, JitterReport, LoopVariant, Prios,
    Ratios, ResponseFloor, RoundCt, RoundLoop, COUNTING,
};
use std::path::PathBuf;

/// Options of `bench jitter`.
pub struct JitterOptions {
    pub config: ValidConfig,
    pub duration: std::time::Duration,
    pub period: std::time::Duration,
    pub rounds: u32,
    pub load: Load,
    pub out: PathBuf,
    /// PM QoS choices to run, each with its own cyclictest (empty: the config's).
    pub cpu_dma_latency: Vec<CpuDmaLatency>,
    /// Wait strategies of the loop to run (empty: the config's).
    pub waits: Vec<WaitMode>,
}

/// Run the benchmark; returns the JSON report path.
pub fn jitter(opts: JitterOptions) -> Result<PathBuf> {
    let (cfg, _) = opts.config.modified(|c| {
        c.timing.period = opts.period;
        c.timing.duration = opts.duration;
    })?;
    let qos_list = if opts.cpu_dma_latency.is_empty() {
        vec![cfg.rt.cpu_dma_latency_us]
    } else {
        opts.cpu_dma_latency.clone()
    };
    let wait_list = if opts.waits.is_empty() {
        vec![cfg.rt.wait]
    } else {
        opts.waits.clone()
    };
    // Every variant must be a valid run before the first one starts.
    for &q in &qos_list {
        for &w in &wait_list {
            cfg.modified(|v| {
                v.rt.cpu_dma_latency_us = q;
                v.rt.wait = w;
            })
            .with_context(|| format!("variant cpu_dma_latency {q}, wait {w:?}"))?;
        }
    }
    let mut ct_available = have("cyclictest");
    let mut ct_reason = String::from("cyclictest not found: apt-get install rt-tests");
    if !ct_available {
        eprintln!("warning: {ct_reason}; reporting the loop's own figures only");
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let stamp = crate::outdir::utc_stamp(std::time::SystemTime::now());
    let tag = format!(
        "jitter-{}us-{}-{stamp}",
        opts.period.as_micros(),
        format!("{:?}", opts.load).to_lowercase()
    );
    let work = std::env::temp_dir().join(format!("fuzzyloop-{tag}"));
    std::fs::create_dir_all(&work)?;

    // Per condition: the loop variants and cyclictest's threads.
    let mut loops: Vec<Vec<LoopAcc>> = qos_list
        .iter()
        .map(|_| wait_list.iter().map(|&w| LoopAcc::new(w)).collect())
        .collect();
    let mut cts: Vec<Vec<CtResult>> = qos_list.iter().map(|_| Vec::new()).collect();
    let mut ct_rounds: Vec<Vec<RoundCt>> = qos_list.iter().map(|_| Vec::new()).collect();
    let mut floors: Vec<FloorAcc> = qos_list.iter().map(|_| FloorAcc::new()).collect();
    let placement = crate::bench_ipc::Placement {
        main_cpu: cfg.rt.plant_cpu.max(0) as usize,
        main_priority: cfg.rt.plant_priority,
        peer_cpu: cfg.rt.controller_cpu.max(0) as usize,
        peer_priority: cfg.rt.controller_priority,
    };
    let pacing = crate::bench_ipc::Pacing {
        period_ns: fuzzyloop_engine::span_ns(opts.period),
        lead_ns: fuzzyloop_engine::span_ns(cfg.rt.spin_lead),
    };
    let halves = opts.rounds as u64 * qos_list.len() as u64 * (wait_list.len() as u64 + 1);
    let bar = indicatif::ProgressBar::new(halves);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} runs  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    for round in 1..=opts.rounds {
        for (qi, &qos) in qos_list.iter().enumerate() {
            for acc in loops[qi].iter_mut() {
                bar.set_message(format!(
                    "round {round}: loop, cpu_dma_latency {qos}, {} wait",
                    wait_name(acc.wait)
                ));
                let _load = start_load(opts.load, opts.duration.as_secs_f64())?;
                let steal0 = steal_ticks();
                let (rcfg, _) = cfg.modified(|rcfg| {
                    rcfg.rt.cpu_dma_latency_us = qos;
                    rcfg.rt.wait = acc.wait;
                    rcfg.ipc.instance = format!("bench{}-{round}", std::process::id());
                })?;
                let run_dir = run::run(RunOptions {
                    config: rcfg,
                    out: Some(work.clone()),
                    require_rt: false,
                    plots: false,
                    quiet: true,
                    report: false,
                    json: false,
                    thresholds: Default::default(),
                    external: None,
                    peer_timeout: std::time::Duration::ZERO,
                })?;
                let steal = steal_ticks().saturating_sub(steal0);
                drop(_load);
                bar.inc(1);
                let Summaries {
                    plant,
                    controller,
                    logger,
                } = Summaries::read(&run_dir)?;
                if qos.us().is_some()
                    && (plant.rt.cpu_dma_latency_us != qos.us()
                        || controller.rt.cpu_dma_latency_us != qos.us())
                {
                    acc.qos_not_held = true;
                    eprintln!(
                        "warning: round {round}: the loop did not hold cpu_dma_latency {qos} (root needed); its figures are marked qos_not_held"
                    );
                }
                // The histogram buckets have no schema of ours: (value ns, count) pairs.
                let ph = run::read_json(&run_dir.join("plant-histograms.json"))?;
                let ch = run::read_json(&run_dir.join("controller-histograms.json"))?;
                for (h, n) in acc.h.iter_mut().zip(LOOP_HISTOGRAMS) {
                    add_buckets(h, &ph[n], 1);
                }
                add_buckets(&mut acc.ctrl_compute, &ch["compute"], 1);
                add_buckets(&mut acc.timer_wakeup, &ch["timer_wakeup"], 1);
                acc.ticks += plant.ticks;
                acc.misses += plant.deadline_misses;
                acc.safe_entries += plant.safe_state_entries;
                acc.states_pub += plant.states_published;
                acc.states_logged += logger.rows;
                acc.states_lost += logger.states_lost;
                acc.overdue_ticks += plant.overdue_ticks;
                acc.cpu.plant += plant.cpu_time_s / plant.wall_time_s.max(1e-9);
                acc.cpu.controller += controller.cpu_time_s / controller.wall_time_s.max(1e-9);
                acc.spin.plant += plant.wait.spin_cpu_fraction;
                acc.spin.controller += controller.wait.spin_cpu_fraction;
                if round == 1 {
                    // Time series of the response (command published − state published).
                    acc.series = with_dof(
                        cfg.dof(),
                        ResponseSeries {
                            run_dir: &run_dir,
                            period_us: opts.period.as_secs_f64() * 1e6,
                        },
                    )??;
                }
                acc.rounds.push(RoundLoop {
                    round,
                    ticks: plant.ticks,
                    deadline_misses: plant.deadline_misses,
                    steal_ticks: steal,
                    plant_self_overrun: plant.self_overrun,
                    overdue_ticks: plant.overdue_ticks,
                    wakeup_ns: plant.latency_ns.wakeup,
                    response_ns: plant.latency_ns.response,
                });
                let _ = std::fs::remove_dir_all(&run_dir);
            }
            bar.set_message(format!(
                "round {round}: hand-over floors, cpu_dma_latency {qos}"
            ));
            floors[qi].measure(qos, opts.load, placement, pacing, &wait_list)?;
            if ct_available {
                bar.set_message(format!("round {round}: cyclictest, cpu_dma_latency {qos}"));
                let _load = start_load(opts.load, opts.duration.as_secs_f64())?;
                let steal0 = steal_ticks();
                let ct = cyclictest(
                    &cfg,
                    qos,
                    opts.duration.as_secs_f64(),
                    opts.period.as_secs_f64(),
                    &work,
                );
                let steal = steal_ticks().saturating_sub(steal0);
                drop(_load);
                bar.inc(1);
                // Without the rights cyclictest needs (SCHED_FIFO, mlockall, the PM QoS file)
                // the loop's own figures are still a result: keep them, say why the anchor is
                // missing.
                match ct {
                    Ok(threads) => {
                        ct_rounds[qi].push(RoundCt {
                            round,
                            comparable_misses: threads
                                .iter()
                                .map(CtResult::comparable_misses)
                                .sum(),
                            steal_ticks: steal,
                            threads: threads.iter().map(CtResult::thread).collect(),
                        });
                        if cts[qi].is_empty() {
                            cts[qi] = threads;
                        } else {
                            for (acc, t) in cts[qi].iter_mut().zip(&threads) {
                                acc.add(t);
                            }
                        }
                    }
                    Err(e) => {
                        ct_reason = format!(
                            "cyclictest failed ({e:#}); it needs root or CAP_SYS_NICE + CAP_IPC_LOCK"
                        );
                        eprintln!("warning: {ct_reason}; reporting the loop's own figures only");
                        ct_available = false;
                    }
                }
            } else {
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();

    let mut conditions = Vec::new();
    for (qi, &qos) in qos_list.iter().enumerate() {
        let variants: Vec<LoopVariant> = loops[qi]
            .iter_mut()
            .map(|a| {
                let mut v = a.variant(opts.rounds);
                v.per_round = std::mem::take(&mut a.rounds);
                v
            })
            .collect();
        let floors = floors[qi].floors();
        let measured = ct_available && !cts[qi].is_empty();
        let plant_ct = measured.then(|| percentiles(&cts[qi][0].wakeup));
        let ct_misses: Option<u64> =
            measured.then(|| cts[qi].iter().map(CtResult::comparable_misses).sum());
        let ratios = variants
            .iter()
            .map(|v| {
                let l = &v.totals.latency_ns;
                let w = &l.wakeup;
                Ratios {
                    wait: v.wait,
                    wakeup_p50: plant_ct.and_then(|c| ratio(w.p50, c.p50)),
                    wakeup_p99: plant_ct.and_then(|c| ratio(w.p99, c.p99)),
                    wakeup_max: plant_ct.and_then(|c| ratio(w.max, c.max)),
                    misses: ct_misses.and_then(|m| ratio(v.totals.comparable_misses, m)),
                    response_floor: ResponseFloor::new(
                        &l.response,
                        &floors.of(v.wait).round_trip_ns,
                        &l.controller_compute,
                    ),
                    // Not measured (count 0): no ratio.
                    response_floor_paced: Some(&floors.paced_of(v.wait).round_trip_ns)
                        .filter(|rt| rt.count > 0)
                        .map(|rt| ResponseFloor::new(&l.response, rt, &l.controller_compute)),
                }
            })
            .collect();
        let cyclictest = if let Some(comparable_misses) = ct_misses {
            CyclictestTotals::Measured {
                threads: cts[qi].iter().map(CtResult::thread).collect(),
                comparable_misses,
                per_round: std::mem::take(&mut ct_rounds[qi]),
            }
        } else {
            CyclictestTotals::Unavailable {
                available: false,
                reason: ct_reason.clone(),
            }
        };
        conditions.push(Condition {
            cpu_dma_latency_us: qos,
            loops: variants,
            cyclictest,
            floors,
            ratios,
        });
    }
    let report = JitterReport {
        benchmark: "jitter",
        machine: machine(),
        build: fuzzyloop_ipc::build_id().to_string(),
        period_s: fuzzyloop_config::to_seconds(opts.period),
        duration_s: fuzzyloop_config::to_seconds(opts.duration),
        rounds: opts.rounds,
        load: format!("{:?}", opts.load).to_lowercase(),
        priorities: Prios {
            plant: cfg.rt.plant_priority,
            controller: cfg.rt.controller_priority,
        },
        cpus: Cpus {
            plant: cfg.rt.plant_cpu,
            controller: cfg.rt.controller_cpu,
        },
        counting: COUNTING,
        conditions,
    };

    let json_path = opts.out.join(format!("{tag}.json"));
    std::fs::write(&json_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    let md = markdown(&report);
    std::fs::write(opts.out.join(format!("{tag}.md")), &md)?;
    print!("{md}");

    // Plots: distributions on a log scale, and the response time series with misses marked.
    let (png1, png2) = figures::write(
        &opts.out,
        &tag,
        &report.machine.label(),
        &qos_list,
        &loops,
        &cts,
        ct_available,
    )?;
    println!(
        "\nreport: {}\nplots:  {}\n        {}",
        json_path.display(),
        png1.display(),
        png2.display()
    );
    let _ = std::fs::remove_dir_all(&work);
    Ok(json_path)
}
