//! Per-step timestamps of the hand-over path, for the breakdown of the response
//! (docs/latency.md, "Where the response goes: the step trace"). Off unless `FUZZYLOOP_STEP_TRACE` names
//! a directory: then the plant and the controller each write `<dir>/<role>-steps.csv` at exit,
//! one row per period k, one CLOCK_MONOTONIC reading per step (the clock both processes share,
//! so rows of the two files subtract). `scripts/step-breakdown` joins them.
//!
//! In the loop a mark is one clock read and a store into a table allocated and touched before
//! it (no allocation, no page fault, no system call). Off, a mark is one branch. The table
//! holds at most [`MAX_PERIODS`] periods; later ones are not traced.

use std::cell::Cell;
use std::path::PathBuf;

/// The environment variable naming the output directory.
pub const ENV: &str = "FUZZYLOOP_STEP_TRACE";
/// Periods traced at most (1.6 MB a role with 4 steps: well inside the 8 MiB memlock limit).
pub const MAX_PERIODS: usize = 50_000;

/// The table of one role: `S` steps per period.
pub struct StepTrace<const S: usize> {
    rows: Box<[[Cell<u64>; S]]>,
    out: Option<PathBuf>,
}

impl<const S: usize> StepTrace<S> {
    /// From `FUZZYLOOP_STEP_TRACE`, for `periods` periods (capped at [`MAX_PERIODS`]).
    pub fn from_env(periods: u64) -> Self {
        let Some(dir) = std::env::var_os(ENV).filter(|d| !d.is_empty()) else {
            return Self {
                rows: Box::new([]),
                out: None,
            };
        };
        let n = (periods as usize).min(MAX_PERIODS);
        let rows: Box<[[Cell<u64>; S]]> = (0..n)
            .map(|_| std::array::from_fn(|_| Cell::new(u64::MAX)))
            .collect();
        // Written once with a non-zero value above so that every page is faulted in now, not
        // in the loop; 0 is "not reached".
        for r in rows.iter() {
            for c in r {
                c.set(0);
            }
        }
        Self {
            rows,
            out: Some(PathBuf::from(dir)),
        }
    }

    /// True when tracing.
    #[inline]
    pub fn on(&self) -> bool {
        self.out.is_some()
    }

    /// Step `step` of period `k` happened at `t_ns` (the first mark wins).
    #[inline]
    pub fn mark_at(&self, k: u64, step: usize, t_ns: u64) {
        if let Some(c) = self.rows.get(k as usize).and_then(|r| r.get(step)) {
            if c.get() == 0 {
                c.set(t_ns);
            }
        }
    }

    /// Step `step` of period `k` happens now.
    #[inline]
    pub fn mark(&self, k: u64, step: usize) {
        if self.on() {
            self.mark_at(k, step, fuzzyloop_rt::now_ns());
        }
    }

    /// After the loop: write the table ([`write`](Self::write)); a failure is said on stderr
    /// and not returned, since a diagnostic must not cost the run's summary.
    pub fn finish(&self, role: &str, names: [&str; S]) {
        if let Err(e) = self.write(role, names) {
            eprintln!("{role}: the step trace was not written: {e:#}");
        }
    }

    /// Write `<dir>/<role>-steps.csv` (header `k,<names>`; an empty cell for a step not
    /// reached). Nothing when off.
    pub fn write(&self, role: &str, names: [&str; S]) -> anyhow::Result<()> {
        use anyhow::Context;
        let Some(dir) = &self.out else {
            return Ok(());
        };
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating {ENV} directory {}", dir.display()))?;
        let path = dir.join(format!("{role}-steps.csv"));
        let mut w =
            csv::Writer::from_path(&path).with_context(|| format!("writing {}", path.display()))?;
        let mut header = vec!["k"];
        header.extend(names);
        w.write_record(&header)?;
        for (k, r) in self.rows.iter().enumerate() {
            if r.iter().all(|c| c.get() == 0) {
                continue;
            }
            let mut rec = vec![k.to_string()];
            rec.extend(r.iter().map(|c| match c.get() {
                0 => String::new(),
                t => t.to_string(),
            }));
            w.write_record(&rec)?;
        }
        w.flush()
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("{role}: step trace in {}", path.display());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_without_the_variable_and_first_mark_wins() {
        let off = StepTrace::<2> {
            rows: Box::new([]),
            out: None,
        };
        off.mark(0, 0);
        assert!(!off.on());
        let dir = std::env::temp_dir().join(format!("fuzzyloop-steps-{}", std::process::id()));
        let t = StepTrace::<2> {
            rows: (0..3).map(|_| [Cell::new(0), Cell::new(0)]).collect(),
            out: Some(dir.clone()),
        };
        t.mark_at(1, 0, 10);
        t.mark_at(1, 0, 20);
        t.mark_at(1, 1, 30);
        t.mark_at(9, 0, 1); // beyond the table: ignored
        t.mark_at(2, 5, 1); // no such step: ignored
        t.write("x", ["a", "b"]).expect("write");
        let s = std::fs::read_to_string(dir.join("x-steps.csv")).expect("read");
        assert_eq!(s, "k,a,b\n1,10,30\n");
        let _ = std::fs::remove_dir_all(dir);
    }
}
