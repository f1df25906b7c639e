//! `[trajectory]`: the desired trajectory (paper.md §5): reference and filter poles.

use crate::error::{invalid, joints, ConfigError, RULE_FINITE, RULE_NON_NEGATIVE, RULE_POSITIVE};
use fuzzyloop_trajectory::{
    FilterPoles, Reference, TrajectoryError, DEFAULT_PHASE, DEFAULT_STEP_TIME,
};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceKind {
    /// amplitude·sin(2π f t) + offset.
    Sine,
    /// ±amplitude + offset at frequency f.
    Square,
    /// amplitude from step_time on.
    Step,
    /// offset.
    Constant,
    /// A logarithmic sweep from `frequency` to `chirp_end_frequency` over `chirp_duration`
    /// (then offset): the excitation of the frequency-response estimate.
    Chirp,
}

/// Desired trajectory (paper.md §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryConfig {
    /// Filter pole a [rad/s].
    pub a: f64,
    /// Filter pole b [rad/s].
    pub b: f64,
    /// sine | square | step | constant.
    pub reference: ReferenceKind,
    /// Amplitude per joint [rad].
    pub amplitude: Vec<f64>,
    /// Frequency [Hz] (≥ 0): one number for every joint, or one per joint.
    pub frequency: JointValues,
    /// Offset per joint [rad].
    pub offset: Vec<f64>,
    /// Phase of the sine / square [rad]: one number for every joint, or one per joint
    /// (default 0, the paper's sine).
    pub phase: JointValues,
    /// Step time [s].
    pub step_time: f64,
    /// Chirp: the frequency reached at the end of the sweep [Hz] (≥ `frequency`, the
    /// start); only `reference = "chirp"` uses it.
    pub chirp_end_frequency: f64,
    /// Chirp: the sweep time [s] (> 0; r = offset after it); only `reference = "chirp"`.
    pub chirp_duration: f64,
}

impl Default for TrajectoryConfig {
    /// [`FilterPoles::default`] and [`Reference::default`] of `fuzzyloop_trajectory`.
    fn default() -> Self {
        let poles = FilterPoles::default();
        // Parameters the default reference does not use keep the neutral value 0.
        let (reference, amplitude, frequency, offset, phase, step_time) = match Reference::default()
        {
            Reference::Sine {
                amplitude,
                frequency,
                offset,
                phase,
            } => (
                ReferenceKind::Sine,
                amplitude,
                frequency,
                offset,
                phase,
                DEFAULT_STEP_TIME,
            ),
            Reference::Square {
                amplitude,
                frequency,
                offset,
                phase,
            } => (
                ReferenceKind::Square,
                amplitude,
                frequency,
                offset,
                phase,
                DEFAULT_STEP_TIME,
            ),
            Reference::Step { amplitude, time } => (
                ReferenceKind::Step,
                amplitude,
                0.0,
                0.0,
                DEFAULT_PHASE,
                time,
            ),
            Reference::Constant { value } => (
                ReferenceKind::Constant,
                0.0,
                0.0,
                value,
                DEFAULT_PHASE,
                DEFAULT_STEP_TIME,
            ),
            Reference::Chirp(c) => (
                ReferenceKind::Chirp,
                c.amplitude,
                c.start_frequency,
                c.offset,
                c.phase,
                DEFAULT_STEP_TIME,
            ),
        };
        Self {
            a: poles.a,
            b: poles.b,
            reference,
            amplitude: vec![amplitude],
            frequency: JointValues::All(frequency),
            offset: vec![offset],
            phase: JointValues::All(phase),
            step_time,
            chirp_end_frequency: 0.0,
            chirp_duration: 0.0,
        }
    }
}

impl TrajectoryConfig {
    /// The filter poles, checked by [`FilterPoles::validate`].
    pub fn poles(&self) -> Result<FilterPoles, ConfigError> {
        let p = FilterPoles {
            a: self.a,
            b: self.b,
        };
        p.validate()
            .map_err(|e| trajectory_error(e, &format!("trajectory.{}", e.parameter())))?;
        Ok(p)
    }

    /// The configured reference of each joint, checked by [`Reference::validate`]. Every key
    /// is checked whichever `reference` selects (amplitude, frequency and offset by the sine's
    /// rules, step_time by the step's).
    pub fn references<const N: usize>(&self) -> Result<[Reference; N], ConfigError> {
        joints("trajectory.amplitude", &self.amplitude, N)?;
        joints("trajectory.offset", &self.offset, N)?;
        let frequency = self.frequency.per_joint::<N>("trajectory.frequency")?;
        let phase = self.phase.per_joint::<N>("trajectory.phase")?;
        for j in 0..N {
            let key = |e: TrajectoryError| match e.parameter() {
                "amplitude" => format!("trajectory.amplitude[{j}]"),
                "offset" | "value" => format!("trajectory.offset[{j}]"),
                "time" => "trajectory.step_time".to_string(),
                "end_frequency" => "trajectory.chirp_end_frequency".to_string(),
                "duration" => "trajectory.chirp_duration".to_string(),
                name @ ("frequency" | "phase") => {
                    let v = if name == "frequency" {
                        &self.frequency
                    } else {
                        &self.phase
                    };
                    v.key(&format!("trajectory.{name}"), j)
                }
                other => format!("trajectory.{other}"),
            };
            for probe in [
                Reference::Sine {
                    amplitude: self.amplitude[j],
                    frequency: frequency[j],
                    offset: self.offset[j],
                    phase: phase[j],
                },
                Reference::Step {
                    amplitude: self.amplitude[j],
                    time: self.step_time,
                },
            ] {
                probe.validate().map_err(|e| trajectory_error(e, &key(e)))?;
            }
            if self.reference == ReferenceKind::Chirp {
                self.chirp(j, &frequency, &phase)
                    .validate()
                    .map_err(|e| trajectory_error(e, &key(e)))?;
            }
        }
        Ok(core::array::from_fn(|j| match self.reference {
            ReferenceKind::Sine => Reference::Sine {
                amplitude: self.amplitude[j],
                frequency: frequency[j],
                offset: self.offset[j],
                phase: phase[j],
            },
            ReferenceKind::Square => Reference::Square {
                amplitude: self.amplitude[j],
                frequency: frequency[j],
                offset: self.offset[j],
                phase: phase[j],
            },
            ReferenceKind::Step => Reference::Step {
                amplitude: self.amplitude[j],
                time: self.step_time,
            },
            ReferenceKind::Constant => Reference::Constant {
                value: self.offset[j],
            },
            ReferenceKind::Chirp => Reference::Chirp(self.chirp(j, &frequency, &phase)),
        }))
    }

    /// Joint j's chirp (start at `frequency`, end at `chirp_end_frequency`).
    fn chirp<const N: usize>(
        &self,
        j: usize,
        frequency: &[f64; N],
        phase: &[f64; N],
    ) -> fuzzyloop_trajectory::Chirp {
        fuzzyloop_trajectory::Chirp {
            amplitude: self.amplitude[j],
            start_frequency: frequency[j],
            end_frequency: self.chirp_end_frequency,
            duration: self.chirp_duration,
            offset: self.offset[j],
            phase: phase[j],
        }
    }
}

/// A per-joint setting written as one number for every joint (`frequency = 0.2`, so files
/// written before it was per joint stay valid) or one per joint (`frequency = [0.2, 0.3]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum JointValues {
    /// The same value on every joint.
    All(f64),
    /// One value per joint.
    Each(Vec<f64>),
}

impl JointValues {
    /// The values as written (one, or one per joint), without a joint count.
    pub fn values(&self) -> Vec<f64> {
        match self {
            Self::All(v) => vec![*v],
            Self::Each(v) => v.clone(),
        }
    }

    /// The value of each of N joints; a list must have exactly N entries.
    pub fn per_joint<const N: usize>(&self, key: &str) -> Result<[f64; N], ConfigError> {
        match self {
            Self::All(v) => Ok([*v; N]),
            Self::Each(v) => {
                joints(key, v, N)?;
                Ok(core::array::from_fn(|j| v[j]))
            }
        }
    }

    /// The key naming joint j's value: `key` for a scalar, `key[j]` for a list.
    pub(crate) fn key(&self, key: &str, j: usize) -> String {
        match self {
            Self::All(_) => key.to_string(),
            Self::Each(_) => format!("{key}[{j}]"),
        }
    }
}

/// A rejected trajectory parameter under `key`.
fn trajectory_error(e: TrajectoryError, key: &str) -> ConfigError {
    let rule = match e {
        TrajectoryError::NonPositivePole { .. } | TrajectoryError::NonPositivePeriod { .. } => {
            RULE_POSITIVE
        }
        TrajectoryError::NotFinite { .. } => RULE_FINITE,
        TrajectoryError::NegativeFrequency { .. } => RULE_NON_NEGATIVE,
        TrajectoryError::BadChirp { name, .. } => match name {
            "end_frequency" => "must be finite and >= trajectory.frequency (the chirp's start)",
            "duration" => "must be finite and > 0 (the chirp's sweep time)",
            _ => "must be finite and > 0 (the chirp's start frequency)",
        },
    };
    invalid(key, e.value(), rule)
}
