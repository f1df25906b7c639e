//! `--sweep KEY=START:STOP:COUNT`: the recorded schedule run once per point of a grid of
//! config values, the points spread over the CPUs with rayon (each point builds its own
//! nodes; nothing is shared but the schedule, read-only).

use crate::metrics::Metrics;
use crate::set::{get, set_value, SetError};
use crate::{replay, Schedule};
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::BuildError;
use rayon::prelude::*;

/// One axis of the grid: a key and its values (evenly spaced, both ends included).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Axis {
    /// Dotted config key.
    pub key: String,
    /// The values.
    pub values: Vec<f64>,
    /// The key's value in the base config, when it is a number (the recorded setting).
    pub recorded: Option<f64>,
    /// The key holds an integer (values are rounded).
    pub integer: bool,
    /// The key holds a per-joint array of this length (a gain such as `controller.robust.k`): the
    /// value is set for every joint.
    pub per_joint: Option<usize>,
}

/// Most points of a grid (a typo in COUNT should not start a million replays).
pub const MAX_POINTS: usize = 100_000;

impl Axis {
    /// Parse `KEY=START:STOP:COUNT` against the base config `cfg` (the key must hold a
    /// number there).
    pub fn parse(arg: &str, cfg: &ValidConfig) -> Result<Self, SetError> {
        let err = |reason: String| SetError::Sweep {
            arg: arg.into(),
            reason,
        };
        let (key, range) = arg.split_once('=').ok_or_else(|| {
            err("expected KEY=START:STOP:COUNT, e.g. controller.robust.gamma1=0.5:5:10".into())
        })?;
        let parts: Vec<&str> = range.split(':').collect();
        let [start, stop, count] = parts[..] else {
            return Err(err("expected START:STOP:COUNT after the key".into()));
        };
        let num = |s: &str, what: &str| {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| err(format!("{what} {s:?} is not a finite number")))
        };
        let (start, stop) = (num(start, "START")?, num(stop, "STOP")?);
        let count: usize = count
            .trim()
            .parse()
            .ok()
            .filter(|&c| c >= 1)
            .ok_or_else(|| err(format!("COUNT {count:?} is not a whole number >= 1")))?;
        let key = key.trim().to_string();
        let mut per_joint = None;
        let (recorded, integer) = match get(cfg, &key) {
            Some(toml::Value::Float(v)) => (Some(v), false),
            Some(toml::Value::Integer(v)) => (Some(v as f64), true),
            Some(toml::Value::Array(a))
                if !a.is_empty() && a.iter().all(|v| v.as_float().is_some()) =>
            {
                per_joint = Some(a.len());
                let first = a[0].as_float();
                // The recorded setting, when every joint has the same value.
                (
                    first.filter(|f| a.iter().all(|v| v.as_float() == Some(*f))),
                    false,
                )
            }
            Some(other) => {
                return Err(err(format!(
                "`{key}` holds {}, not a number or an array of numbers: a sweep varies one number",
                other.type_str()
            )))
            }
            // Not in the printed config (an optional table): a number is assumed.
            None => (None, false),
        };
        let values = (0..count)
            .map(|i| {
                let v = if count == 1 {
                    start
                } else {
                    start + (stop - start) * i as f64 / (count - 1) as f64
                };
                if integer {
                    v.round()
                } else {
                    v
                }
            })
            .collect();
        Ok(Self {
            key,
            values,
            recorded,
            integer,
            per_joint,
        })
    }
}

/// One point of the grid and the replay's figures there.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Point {
    /// The value of each axis, in axis order.
    pub values: Vec<f64>,
    /// Figures of the replay.
    pub metrics: Metrics,
}

/// Why a sweep failed.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A grid point's config.
    #[error(transparent)]
    Set(#[from] SetError),
    /// A grid point's config builds no loop.
    #[error("sweep point {point}: {source}")]
    Build {
        /// The point, as `key=value, …`.
        point: String,
        /// Why.
        source: BuildError,
    },
    /// Too many points.
    #[error("the grid has {points} points, more than {MAX_POINTS}")]
    TooLarge {
        /// Points asked for.
        points: usize,
    },
}

/// The grid's points in row-major order (the last axis varies fastest).
pub fn grid(axes: &[Axis]) -> Vec<Vec<f64>> {
    let mut out = vec![Vec::new()];
    for a in axes {
        out = out
            .into_iter()
            .flat_map(|p| {
                a.values.iter().map(move |&v| {
                    let mut q = p.clone();
                    q.push(v);
                    q
                })
            })
            .collect();
    }
    out
}

fn point_config(
    base: &ValidConfig,
    axes: &[Axis],
    values: &[f64],
) -> Result<ValidConfig, SetError> {
    let mut cfg = base.clone();
    for (a, &v) in axes.iter().zip(values) {
        let value = match (a.integer, a.per_joint) {
            (true, _) => toml::Value::Integer(v as i64),
            (false, Some(n)) => toml::Value::Array(vec![toml::Value::Float(v); n]),
            (false, None) => toml::Value::Float(v),
        };
        cfg = set_value(&cfg, &a.key, value)?;
    }
    Ok(cfg)
}

/// Replay `schedule` at every point of the grid of `axes` over `base`, in parallel. Every
/// point's config is built and validated first, so an invalid point stops the sweep before
/// any replay runs, naming the key.
pub fn sweep<const N: usize>(
    base: &ValidConfig,
    schedule: &Schedule,
    axes: &[Axis],
) -> Result<Vec<Point>, SweepError> {
    let points = grid(axes);
    if points.len() > MAX_POINTS {
        return Err(SweepError::TooLarge {
            points: points.len(),
        });
    }
    let configs = points
        .iter()
        .map(|p| point_config(base, axes, p))
        .collect::<Result<Vec<_>, _>>()?;
    points
        .into_par_iter()
        .zip(configs.into_par_iter())
        .map(|(values, cfg)| {
            let run = replay::<N>(&cfg, schedule).map_err(|source| SweepError::Build {
                point: axes
                    .iter()
                    .zip(&values)
                    .map(|(a, v)| format!("{}={v}", a.key))
                    .collect::<Vec<_>>()
                    .join(", "),
                source,
            })?;
            Ok(Point {
                metrics: Metrics::of(&run.rows),
                values,
            })
        })
        .collect()
}
