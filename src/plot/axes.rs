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
/// cannot be read).
pub(super) fn log_tick_label(v: f64) -> String {
    if v >= 0.01 || v <= 0.0 {
        tick_label(v, v.abs().max(1e-12) / 10.0)
    } else {
        format!("{v:.0e}")
    }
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
