//! Axis ranges and tick labels, linear and log.

use super::chart::Panel;

/// A tick label with as many decimals as the axis step needs, and never "-0.0": a value that
/// rounds to zero is written "0".
pub(super) fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step > 0.0 && step.is_finite() {
        (-step.log10().floor()).clamp(0.0, 8.0) as usize
    } else if v.abs() >= 10.0 {
        // The x axes: seconds (one decimal is enough) or microseconds (none).
        0
    } else {
        1
    };
    let text = format!("{v:.decimals$}");
    if text
        .trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".into()
    } else {
        text
    }
}

/// A tick label of a log axis: plain down to 0.01, then 1e-3, 1e-4 ... (a row of zeros
/// cannot be read); only at 1, 2 and 5 times a power of ten (see [`on_log_label`]).
pub(super) fn log_tick_label(v: f64) -> String {
    if !on_log_label(v) {
        String::new()
    } else if v >= 0.01 || v <= 0.0 {
        tick_label(v, v.abs().max(1e-12) / 10.0)
    } else {
        format!("{v:.0e}")
    }
}

/// A tick label of a log x axis (latency [us], frequency [Hz]): as on a linear one, only at
/// 1, 2 and 5 times a power of ten.
pub(super) fn log_x_tick_label(v: f64) -> String {
    if on_log_label(v) {
        tick_label(v, 0.0)
    } else {
        String::new()
    }
}

/// Whether a log axis labels its tick at `v`: on an axis of less than two decades plotters
/// puts a tick at every 1 … 9 times the power of ten, whose labels run into each other at the
/// top of the decade (100, 200 … 900, 1000); 1, 2 and 5 of them are readable. Ticks of a wider
/// axis are at powers of ten only, all labelled.
pub(super) fn on_log_label(v: f64) -> bool {
    if !(v.is_finite() && v > 0.0) {
        return true;
    }
    let mantissa = v / 10f64.powf(v.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .any(|m| (mantissa - m).abs() < 1e-6 * m)
}

pub(super) fn bounds(panel: &Panel) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &panel.series {
        for &(x, y) in &s.points {
            if !(x.is_finite() && y.is_finite()) || (panel.log_y && y <= 0.0) {
                continue;
            }
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        return (
            0.0,
            1.0,
            if panel.log_y { 1.0 } else { 0.0 },
            if panel.log_y { 10.0 } else { 1.0 },
        );
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    // The x axis ends on a tick: a 10 s run logs t = 0 … 9.999 s, and an axis ending there
    // labels 9 last, as if the run were 9 s long.
    let step = nice_step((x1 - x0) / 10.0);
    x1 = x0 + ((x1 - x0) / step - 1e-6).ceil().max(1.0) * step;
    // Head room above the data for the legend (upper right), so it does not cover curves.
    let legend_rows = panel.series.iter().filter(|s| !s.label.is_empty()).count() as f64;
    if panel.log_y {
        let decades = (y1 / y0).log10().max(1.0);
        (
            x0,
            x1,
            y0 / 1.5,
            y1 * 10f64.powf(decades * 0.2 * legend_rows + 0.1),
        )
    } else {
        let span = (y1 - y0).max(y1.abs().max(y0.abs()) * 1e-3).max(1e-12);
        let pad = span * 0.05;
        (x0, x1, y0 - pad, y1 + pad + span * 0.2 * legend_rows)
    }
}

/// 1, 2 or 5 times a power of ten, at least `raw`: a step of round tick labels.
pub(super) fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|&v| v >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * p)
}

#[cfg(test)]
mod tests {
    use super::{log_tick_label, log_x_tick_label, nice_step, tick_label};

    #[test]
    fn a_log_axis_labels_only_one_two_and_five_times_a_power_of_ten() {
        let labels: Vec<String> = (1..=10).map(|m| log_tick_label(100.0 * m as f64)).collect();
        assert_eq!(
            labels,
            ["100", "200", "", "", "500", "", "", "", "", "1000"].map(String::from)
        );
        // plotters' light ticks are products, not exact decimals: still 1, 2, 5.
        assert_eq!(log_tick_label(0.1 * 3.0 * (2.0 / 3.0)), "0.20");
        assert_eq!(log_tick_label(1e-3), "1e-3");
        assert_eq!(log_tick_label(3e-4), "");
        assert_eq!(log_x_tick_label(2000.0), "2000");
        assert_eq!(log_x_tick_label(5.0), "5.0");
        assert_eq!(log_x_tick_label(700.0), "");
    }

    #[test]
    fn tick_labels_have_the_steps_decimals_and_no_negative_zero() {
        assert_eq!(tick_label(0.25, 0.05), "0.25");
        assert_eq!(tick_label(-0.0001, 0.1), "0");
        assert_eq!(tick_label(12.0, 0.0), "12");
        assert_eq!(tick_label(2.5, 0.0), "2.5");
    }

    #[test]
    fn nice_steps_are_one_two_or_five_times_a_power_of_ten() {
        assert_eq!(nice_step(0.13), 0.2);
        assert_eq!(nice_step(3.0), 5.0);
        assert_eq!(nice_step(7.0), 10.0);
        assert_eq!(nice_step(100.0), 100.0);
        assert_eq!(nice_step(0.0), 1.0);
    }
}
