//! Curves from the rows of a log: per joint names and titles, state and command columns.

use super::chart::decimate;
use fuzzyloop_engine::log::{CommandColumns, StateColumns};
use fuzzyloop_engine::LogRow;

/// The name of joint `j` (0-based) of a per-joint quantity, as the log's columns have it:
/// `q` for n = 1, `q_1 … q_n` otherwise.
pub(super) fn joint_name<const N: usize>(base: &str, j: usize) -> String {
    if N == 1 {
        base.to_string()
    } else {
        format!("{base}_{}", j + 1)
    }
}

/// A panel title, with the joint for n > 1.
pub(super) fn joint_title<const N: usize>(title: &str, j: usize) -> String {
    if N == 1 {
        title.to_string()
    } else {
        format!("{title}, joint {}", j + 1)
    }
}

/// Curves of the rows of a log, every `every`-th point: the state's columns from every row,
/// the controller's from the rows that have a command (in a run's log, a period without one
/// leaves a gap).
pub(super) struct Columns<'r, const N: usize> {
    pub(super) rows: &'r [LogRow<N>],
    pub(super) every: usize,
}

impl<const N: usize> Columns<'_, N> {
    pub(super) fn state(&self, f: impl Fn(&StateColumns<N>) -> f64) -> Vec<(f64, f64)> {
        decimate(self.rows.iter().map(|r| (r.t, f(&r.state))), self.every)
    }

    pub(super) fn command(
        &self,
        f: impl Fn(&LogRow<N>, &CommandColumns<N>) -> f64,
    ) -> Vec<(f64, f64)> {
        decimate(
            self.rows
                .iter()
                .filter_map(|r| r.command.as_ref().map(|c| (r.t, f(r, c)))),
            self.every,
        )
    }
}
