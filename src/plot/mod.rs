//! PNG plots with plotters: the log plots in the layout of the paper's Figs 1–4 (from the
//! rows of a simulation or of a run's log, for any n), and the benchmark's charts. Text needs
//! a TrueType font: DejaVu Sans from the system (Debian's fonts-dejavu-core), or the file
//! named by FUZZYLOOP_FONT.
//!
//! - [`font`]: the TrueType font every label needs.
//! - [`axes`]: ranges and tick labels of linear and log axes.
//! - [`chart`]: series, panels and the PNG writers every figure is drawn with.
//! - [`columns`]: curves from the rows of a log, per joint.
//! - [`paper`]: the paper's layout (Figs 1–4), from a simulation or a run.
//! - [`run`]: a supervised run's tracking and latency figures.
//! - [`response`]: step response and Bode plot.
//! - [`sim`]: the two laws compared.

mod axes;
#[macro_use]
mod chart;
mod columns;
mod font;
mod paper;
mod response;
mod run;
mod sim;

pub use chart::{decimate, write_ccdf_png, write_png_titled, Panel, Series};
pub(crate) use font::ensure_font;
pub use paper::{law_title, write_log_plots, LogFigures};
pub use response::{write_bode_png, write_step_png};
pub use run::{write_run_plots, PlotTitle};
pub use sim::write_comparison_png;
