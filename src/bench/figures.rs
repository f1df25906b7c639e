//! The figures of `bench jitter`: latency tails (CCDF, log scale) and round 1's response time
//! series with the misses marked by cause.

use super::cyclictest::CtResult;
use super::measure::LoopAcc;
use super::results::wait_name;
use crate::plot::{write_ccdf_png, write_png_titled, Panel, Series};
use anyhow::Result;
use fuzzyloop_config::CpuDmaLatency;
use hdrhistogram::Histogram;
use plotters::style::{RGBColor, BLACK, BLUE, MAGENTA, RED};
use std::path::{Path, PathBuf};

pub(super) const GREEN: RGBColor = RGBColor(0, 140, 0);
pub(super) const ORANGE: RGBColor = RGBColor(230, 120, 0);
pub(super) const PURPLE: RGBColor = RGBColor(130, 40, 160);
pub(super) const GREY: RGBColor = RGBColor(90, 90, 90);
pub(super) const TEAL: RGBColor = RGBColor(0, 130, 130);
pub(super) const BROWN: RGBColor = RGBColor(140, 80, 30);

/// Write `{tag}_latency.png` and `{tag}_timeseries.png` in `out`, each naming `machine`;
/// returns their paths.
pub(super) fn write(
    out: &Path,
    tag: &str,
    machine: &str,
    qos_list: &[CpuDmaLatency],
    loops: &[Vec<LoopAcc>],
    cts: &[Vec<CtResult>],
    ct_available: bool,
) -> Result<(PathBuf, PathBuf)> {
    let palette = [BLUE, GREEN, RED, ORANGE, PURPLE, GREY, TEAL, BROWN];
    let mut colors = palette.iter().cycle();
    let mut series_dist = Vec::new();
    let mut panels = Vec::new();
    for (qi, &qos) in qos_list.iter().enumerate() {
        for (wi, acc) in loops[qi].iter().enumerate() {
            let w = wait_name(acc.wait);
            if wi == 0 {
                series_dist.push(Series::new(
                    format!("loop tick wake-up, QoS {qos}"),
                    ccdf(&acc.h[0]),
                    *colors.next().unwrap_or(&BLUE),
                ));
            }
            series_dist.push(Series::new(
                format!("response latency ({w} wait), QoS {qos}"),
                ccdf(&acc.h[1]),
                *colors.next().unwrap_or(&BLUE),
            ));
            let (series, marks) = acc.series.clone();
            // Short enough for a 1000 px wide panel.
            panels.push((
                format!(
                    // The log has when the command was published, not when the plant took
                    // it: this is the response less the hand-over back.
                    "State pub -> cmd pub (the log's), round 1, PM QoS {qos}, {w} wait: {} misses",
                    acc.series.1.len()
                ),
                series,
                marks,
            ));
        }
        if let Some(t) = cts[qi].first().filter(|_| ct_available) {
            series_dist.push(Series::new(
                format!("cyclictest wake-up (plant CPU), QoS {qos}"),
                ccdf(&t.wakeup),
                *colors.next().unwrap_or(&RED),
            ));
        }
    }
    let png1 = out.join(format!("{tag}_latency.png"));
    write_ccdf_png(
        &png1,
        "Latency tails: loop vs cyclictest (same period, priorities, CPUs, PM QoS)",
        Some(&format!("bench jitter on {machine}")),
        &series_dist,
    )?;
    let png2 = out.join(format!("{tag}_timeseries.png"));
    let panels: Vec<Panel> = panels
        .into_iter()
        .map(|(title, series, marks)| Panel {
            title,
            x_label: "t [s]",
            y_label: "us",
            series: {
                let mut v = vec![Series::new("state pub -> cmd pub", series, BLUE).thin()];
                // Misses are events: one marker each, by cause, at the value that shows it.
                for (label, pts, color) in [
                    (
                        "miss: plant woke late (stall), at its lateness",
                        marks.plant_late,
                        MAGENTA,
                    ),
                    (
                        "miss: command late, at its latency",
                        marks.command_late,
                        RED,
                    ),
                    ("miss: no command, at 1 period", marks.no_command, BLACK),
                ] {
                    if !pts.is_empty() {
                        v.push(Series::markers(
                            format!("{label} ({})", pts.len()),
                            pts,
                            color,
                        ));
                    }
                }
                v
            },
            log_y: true,
        })
        .collect();
    write_png_titled(
        &png2,
        Some(&format!("bench jitter on {machine}")),
        &panels,
        1000,
    )?;
    Ok((png1, png2))
}

/// The CCDF of a histogram [ns] as (x [us], P(latency >= x)) at each recorded value.
pub(super) fn ccdf(h: &Histogram<u64>) -> Vec<(f64, f64)> {
    let total = h.len().max(1) as f64;
    let mut above = h.len();
    let mut pts = Vec::new();
    // P(latency >= x): the largest value keeps its own share (with "> x" it would be 0,
    // which a log axis cannot show, and the curve stopped short of the maximum).
    for v in h.iter_recorded() {
        pts.push((v.value_iterated_to() as f64 / 1000.0, above as f64 / total));
        above -= v.count_at_value();
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::ccdf;
    use crate::bench::hist::new_hist;

    #[test]
    fn the_ccdf_is_the_share_at_or_above_each_value_in_us() {
        let mut h = new_hist();
        h.record_n(1000, 1).unwrap();
        h.record_n(10_000, 3).unwrap();
        let pts = ccdf(&h);
        assert_eq!(pts.len(), 2);
        // x is the top of each 3-significant-digit bucket.
        assert!((pts[0].0 - 1.0).abs() < 1e-3 && pts[0].1 == 1.0, "{pts:?}");
        assert!(
            (pts[1].0 - 10.0).abs() < 1e-2 && pts[1].1 == 0.75,
            "{pts:?}"
        );
        assert!(ccdf(&new_hist()).is_empty());
    }
}
