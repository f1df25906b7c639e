//! The check of a replay against its log, period by period and field by field, bit for bit.

use crate::{ReplayRun, Schedule};
use fuzzyloop_engine::LogRow;
use std::fmt;

/// The first field of a period where the replay and the log differ.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Difference {
    /// k.
    pub k: u64,
    /// The log's column name (`q`, `u_2`, `rho_hat`, `plant_flags`, …, or `command` when one
    /// side has none).
    pub field: String,
    /// The log's value, as text.
    pub logged: String,
    /// The replay's value, as text.
    pub replayed: String,
}

/// Where the log stops describing the run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Loss {
    /// Periods `from` … `to` − 1 are not in the log (a logger restart, samples the logger
    /// lost, or a log cut at the start).
    Rows {
        /// First missing period.
        from: u64,
        /// One past the last missing period.
        to: u64,
    },
    /// The plant applied command k but the log has none for it (the logger lost it).
    Command {
        /// k.
        k: u64,
    },
    /// The log ends at period `last` without the plant's END_OF_RUN: its tail is lost (a
    /// truncated log).
    Tail {
        /// Last logged period.
        last: u64,
        /// Periods the plant planned.
        planned: u64,
    },
}

impl fmt::Display for Loss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Loss::Rows { from, to } if to - from == 1 => write!(
                f,
                "period {from} is not in the log (lost by the logger, or a logger restart)"
            ),
            Loss::Rows { from, to } => write!(
                f,
                "periods {from}–{} are not in the log (lost by the logger, or a logger restart)",
                to - 1
            ),
            Loss::Command { k } => write!(
                f,
                "the plant applied command {k} but the log has none (the logger lost it)"
            ),
            Loss::Tail { last, planned } => write!(
                f,
                "the log ends at period {last} without the plant's end of run (planned {planned} periods): it is truncated"
            ),
        }
    }
}

/// The result of [`verify`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// Periods of the run (the plant's planned count, or the last logged period + 1).
    pub periods: u64,
    /// Periods reproduced bit for bit before the first difference or loss.
    pub reproduced: u64,
    /// The first difference, if any (before or after a loss).
    pub first_difference: Option<Difference>,
    /// The first loss, if any.
    pub first_loss: Option<Loss>,
    /// Logged periods after the first loss (the replay runs through a gap as periods without a
    /// miss; these are checked too, as a hint).
    pub after_loss_checked: u64,
    /// Of those, identical before the first difference after the loss.
    pub after_loss_identical: u64,
}

impl Verdict {
    /// Every period of the run is in the log and reproduced bit for bit.
    pub fn identical(&self) -> bool {
        self.first_difference.is_none()
            && self.first_loss.is_none()
            && self.reproduced == self.periods
    }

    /// The one-line result: "reproduced 10000 of 10000 periods bit for bit", or where it
    /// stopped and why.
    pub fn line(&self) -> String {
        let mut s = format!(
            "reproduced {} of {} periods bit for bit",
            self.reproduced, self.periods
        );
        match (&self.first_loss, &self.first_difference) {
            (_, Some(d)) if self.first_loss.is_none() || self.after_loss_checked == 0 => {
                s += &format!(
                    "; first difference at period {}, field `{}`: log {}, replay {}",
                    d.k, d.field, d.logged, d.replayed
                );
            }
            (Some(l), d) => {
                s += &format!(" (up to the first loss: {l})");
                if self.after_loss_checked > 0 {
                    match d {
                        None => {
                            s += &format!(
                                "; the {} logged periods after it match too (the gap replayed as periods without a miss)",
                                self.after_loss_checked
                            )
                        }
                        Some(d) => {
                            s += &format!(
                                "; after it, first difference at period {}, field `{}`: log {}, replay {} (the log does not say what happened in the gap)",
                                d.k, d.field, d.logged, d.replayed
                            )
                        }
                    }
                }
            }
            _ => {}
        }
        s
    }
}

fn f(v: f64) -> String {
    format!("{v:?}")
}

/// Compare two floats bit for bit (a log holds shortest round-trip text, so reading it back
/// gives the same bits).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

fn name<const N: usize>(base: &str, j: usize) -> String {
    if N == 1 {
        base.to_string()
    } else {
        format!("{base}_{}", j + 1)
    }
}

fn joints<const N: usize>(
    k: u64,
    base: &str,
    logged: &[f64; N],
    replayed: &[f64; N],
) -> Option<Difference> {
    (0..N)
        .find(|&j| !same(logged[j], replayed[j]))
        .map(|j| Difference {
            k,
            field: name::<N>(base, j),
            logged: f(logged[j]),
            replayed: f(replayed[j]),
        })
}

fn scalar(k: u64, field: &str, logged: f64, replayed: f64) -> Option<Difference> {
    (!same(logged, replayed)).then(|| Difference {
        k,
        field: field.into(),
        logged: f(logged),
        replayed: f(replayed),
    })
}

/// The first differing field of row k (the log's columns but the timing ones, which are the
/// clock's; the plant's flags and applied u are compared). `command`: compare the command
/// columns too.
fn compare_row<const N: usize>(
    log: &LogRow<N>,
    rep: &LogRow<N>,
    command: bool,
) -> Option<Difference> {
    let k = log.k;
    let (a, b) = (&log.state, &rep.state);
    joints(k, "q", &a.q, &b.q)
        .or_else(|| joints(k, "qdot", &a.qdot, &b.qdot))
        .or_else(|| joints(k, "friction", &a.friction, &b.friction))
        .or_else(|| match (&log.measured, &rep.measured) {
            (Some(a), Some(b)) => {
                joints(k, "q_meas", &a.q, &b.q).or_else(|| match (a.qdot, b.qdot) {
                    (Some(x), Some(y)) => joints(k, "qdot_meas", &x, &y),
                    (None, None) => None,
                    (x, y) => Some(Difference {
                        k,
                        field: name::<N>("qdot_meas", 0),
                        logged: format!("{x:?}"),
                        replayed: format!("{y:?}"),
                    }),
                })
            }
            (None, None) => None,
            (x, y) => Some(Difference {
                k,
                field: name::<N>("q_meas", 0),
                logged: if x.is_some() { "a measurement" } else { "none" }.into(),
                replayed: if y.is_some() { "a measurement" } else { "none" }.into(),
            }),
        })
        .or_else(|| {
            if !command {
                return None;
            }
            match (&log.command, &rep.command) {
                (Some(a), Some(b)) => joints(k, "q_d", &a.q_d, &b.q_d)
                    .or_else(|| joints(k, "qdot_d", &a.qdot_d, &b.qdot_d))
                    .or_else(|| joints(k, "u", &a.u, &b.u))
                    .or_else(|| joints(k, "compensation", &a.compensation, &b.compensation))
                    .or_else(|| joints(k, "s", &a.s, &b.s))
                    .or_else(|| scalar(k, "rho_hat", a.rho_hat, b.rho_hat))
                    .or_else(|| scalar(k, "eps_hat", a.eps_hat, b.eps_hat))
                    .or_else(|| scalar(k, "effective_gain", a.effective_gain, b.effective_gain)),
                (None, None) => None,
                (x, y) => Some(Difference {
                    k,
                    field: "command".into(),
                    logged: if x.is_some() { "a command" } else { "none" }.into(),
                    replayed: if y.is_some() { "a command" } else { "none" }.into(),
                }),
            }
        })
        .or_else(|| match (&log.timing, &rep.timing) {
            (Some(a), Some(b)) => {
                // TICK_OVERDUE is the live loop's timing (a stall), which a replay on its
                // virtual clock does not have; every other bit is the plant's own decision.
                let decided = |f: u32| f & !fuzzyloop_samples::STATE_FLAG_TICK_OVERDUE;
                if decided(a.plant_flags) != decided(b.plant_flags) {
                    Some(Difference {
                        k,
                        field: "plant_flags".into(),
                        logged: a.plant_flags.to_string(),
                        replayed: b.plant_flags.to_string(),
                    })
                } else {
                    joints(k, "applied_u", &a.applied_u, &b.applied_u)
                }
            }
            _ => None,
        })
}

/// Check a replay of `schedule` against the log it came from, period by period.
pub fn verify<const N: usize>(
    log: &[LogRow<N>],
    schedule: &Schedule,
    run: &ReplayRun<N>,
) -> Verdict {
    let lost_commands = schedule.lost_commands();
    let mut v = Verdict {
        periods: schedule.planned_periods.max(schedule.len() as u64),
        reproduced: 0,
        first_difference: None,
        first_loss: None,
        after_loss_checked: 0,
        after_loss_identical: 0,
    };
    let mut rows = log.iter().peekable();
    for k in 0..schedule.len() as u64 {
        let Some(rep) = run.rows.get(k as usize) else {
            break;
        };
        let Some(logged) = rows.next_if(|r| r.k == k) else {
            if v.first_loss.is_none() {
                let to = rows.peek().map_or(schedule.len() as u64, |r| r.k);
                v.first_loss = Some(Loss::Rows { from: k, to });
            }
            continue;
        };
        let lost_command = lost_commands.binary_search(&k).is_ok();
        if lost_command && v.first_loss.is_none() {
            v.first_loss = Some(Loss::Command { k });
        }
        let d = compare_row(logged, rep, !lost_command);
        let before_loss = v.first_loss.is_none();
        if v.first_difference.is_none() {
            if before_loss {
                if d.is_none() {
                    v.reproduced += 1;
                }
            } else {
                v.after_loss_checked += 1;
                if d.is_none() {
                    v.after_loss_identical += 1;
                }
            }
            if d.is_some() {
                v.first_difference = d;
                break;
            }
        }
    }
    if v.first_loss.is_none() && (schedule.len() as u64) < v.periods && v.first_difference.is_none()
    {
        v.first_loss = Some(Loss::Tail {
            last: schedule.len() as u64 - 1,
            planned: v.periods,
        });
    }
    v
}
