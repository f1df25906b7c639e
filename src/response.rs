//! The step and frequency-response figures of a log (crates/engine `response`), for `sim` and
//! `run` alike: computed when the configured reference is a step or a chirp, written into the
//! summary / report as JSON, printed as lines, drawn as `<name>_step.png` / `<name>_bode.png`.

use anyhow::Result;
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::response::{frequency_response, step_metrics, FrequencyPoint, StepMetrics};
use fuzzyloop_engine::LogRow;
use fuzzyloop_trajectory::Reference;
use std::path::{Path, PathBuf};

/// The closed-loop frequency response of one joint.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointResponse {
    /// Joint index.
    pub joint: usize,
    /// The points, in rising frequency.
    pub points: Vec<FrequencyPointJson>,
}

/// [`FrequencyPoint`] as the report stores it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrequencyPointJson {
    pub frequency_hz: f64,
    pub magnitude_db: f64,
    pub phase_deg: f64,
}

impl From<&FrequencyPoint> for FrequencyPointJson {
    fn from(p: &FrequencyPoint) -> Self {
        Self {
            frequency_hz: p.frequency_hz,
            magnitude_db: p.magnitude_db,
            phase_deg: p.phase_deg,
        }
    }
}

/// [`StepMetrics`] as the report stores it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepJson {
    pub joint: usize,
    pub step_time_s: f64,
    pub initial_rad: f64,
    pub target_rad: f64,
    pub rise_time_10_90_s: Option<f64>,
    pub overshoot_pct: f64,
    pub settling_time_2pct_s: Option<f64>,
    pub steady_state_error_rad: f64,
}

impl From<&StepMetrics> for StepJson {
    fn from(m: &StepMetrics) -> Self {
        Self {
            joint: m.joint,
            step_time_s: m.step_time,
            initial_rad: m.initial,
            target_rad: m.target,
            rise_time_10_90_s: m.rise_time_s,
            overshoot_pct: m.overshoot_pct,
            settling_time_2pct_s: m.settling_time_2pct_s,
            steady_state_error_rad: m.steady_state_error_rad,
        }
    }
}

/// What a log's reference allows: step figures for a step, a frequency response for a chirp.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Response {
    /// Per stepped joint (reference = "step").
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub step: Vec<StepJson>,
    /// Per joint (reference = "chirp"): q/q_d.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub frequency_response: Vec<JointResponse>,
}

impl Response {
    /// The figures of `rows` for the configured reference (empty for a sine, square or
    /// constant).
    pub fn of<const N: usize>(cfg: &ValidConfig, rows: &[LogRow<N>]) -> Result<Self> {
        let refs = cfg.trajectory.references::<N>()?;
        let mut r = Response::default();
        for (j, reference) in refs.iter().enumerate() {
            match reference {
                Reference::Step { amplitude, time } => {
                    if let Some(m) = step_metrics(rows, j, 0.0, *amplitude, *time) {
                        r.step.push((&m).into());
                    }
                }
                Reference::Chirp(c) => {
                    let points = frequency_response(rows, j, c);
                    if !points.is_empty() {
                        r.frequency_response.push(JointResponse {
                            joint: j,
                            points: points.iter().map(Into::into).collect(),
                        });
                    }
                }
                _ => {}
            }
        }
        Ok(r)
    }

    /// True when there is nothing to report.
    pub fn is_empty(&self) -> bool {
        self.step.is_empty() && self.frequency_response.is_empty()
    }

    /// One line per figure: (label, text), as the run's report and sim print them.
    pub fn lines(&self, dof: usize) -> Vec<(String, String)> {
        let joint = |j: usize| {
            if dof == 1 {
                String::new()
            } else {
                format!(" (joint {})", j + 1)
            }
        };
        let secs = |v: Option<f64>, none: &str| {
            v.map(|s| format!("{s:.3} s"))
                .unwrap_or_else(|| none.into())
        };
        let mut out = Vec::new();
        for s in &self.step {
            out.push((
                format!("step response{}", joint(s.joint)),
                format!(
                    "{} -> {} rad at {} s: rise (10-90 %) {}, overshoot {:.1} %, settling (2 %) {}, steady-state error {:.2e} rad",
                    s.initial_rad,
                    s.target_rad,
                    s.step_time_s,
                    secs(s.rise_time_10_90_s, "never reached 90 %"),
                    s.overshoot_pct,
                    secs(s.settling_time_2pct_s, "not settled by the end"),
                    s.steady_state_error_rad
                ),
            ));
        }
        for f in &self.frequency_response {
            let (first, last) = (f.points.first(), f.points.last());
            let bw = bandwidth(&f.points);
            if let (Some(a), Some(b)) = (first, last) {
                out.push((
                    format!("frequency response{}", joint(f.joint)),
                    format!(
                        "q/q_d at {} frequencies {:.2}..{:.2} Hz: {:+.2} dB {:+.1} deg .. {:+.2} dB {:+.1} deg; {}",
                        f.points.len(),
                        a.frequency_hz,
                        b.frequency_hz,
                        a.magnitude_db,
                        a.phase_deg,
                        b.magnitude_db,
                        b.phase_deg,
                        match bw {
                            Some(hz) => format!("-3 dB at {hz:.2} Hz"),
                            None => "above -3 dB over the band".into(),
                        }
                    ),
                ));
            }
        }
        out
    }

    /// Draw the figures into `dir` (`<name>_step.png`, `<name>_bode.png`).
    pub fn plot<const N: usize>(
        &self,
        dir: &Path,
        name: &str,
        rows: &[LogRow<N>],
        heading: &str,
    ) -> Result<Vec<PathBuf>> {
        let mut out = Vec::new();
        if !self.step.is_empty() {
            let p = dir.join(format!("{name}_step.png"));
            crate::plot::write_step_png(&p, heading, rows, &self.step)?;
            out.push(p);
        }
        if !self.frequency_response.is_empty() {
            let p = dir.join(format!("{name}_bode.png"));
            let curves: Vec<(String, &[FrequencyPointJson])> = self
                .frequency_response
                .iter()
                .map(|f| {
                    (
                        if N == 1 {
                            "q/q_d".to_string()
                        } else {
                            format!("q_{0}/q_d_{0}", f.joint + 1)
                        },
                        f.points.as_slice(),
                    )
                })
                .collect();
            crate::plot::write_bode_png(&p, heading, &curves)?;
            out.push(p);
        }
        Ok(out)
    }
}

/// The lowest frequency where |q/q_d| has fallen to −3 dB (linear interpolation in log f).
pub fn bandwidth(points: &[FrequencyPointJson]) -> Option<f64> {
    points.windows(2).find_map(|w| {
        let (a, b) = (w[0], w[1]);
        (a.magnitude_db > -3.0 && b.magnitude_db <= -3.0).then(|| {
            let x = (-3.0 - a.magnitude_db) / (b.magnitude_db - a.magnitude_db);
            10f64.powf(a.frequency_hz.log10() + x * (b.frequency_hz / a.frequency_hz).log10())
        })
    })
}
