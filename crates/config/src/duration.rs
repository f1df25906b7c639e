//! Time spans as the config file and the command line write them. Every span of the file is a
//! [`Duration`] in the structs; its file forms are seconds as a number (`period = 0.001`, what
//! every existing file, run directory and client writes) or a humantime string
//! (`period = "1ms"`, read by `humantime-serde`). Written back as a number of seconds, which
//! the C client (`fuzzyloop_config_number`) and the live view's parameters read.

use serde::de::{self, IntoDeserializer, Visitor};
use std::time::Duration;

/// The accepted forms, for error messages and the key reference.
const FORMS: &str =
    "seconds as a number (0.001) or a string with a unit (\"1ms\", \"250us\", \"10s\", \"2m\")";

/// A duration as the command line writes it — `"1ms"`, `"10s"`, `"1.5s"`, `"2m"`, `"100us"`
/// (humantime). A unit is required: a bare `5` is refused (the config file's plain numbers are
/// seconds; see [`from_seconds`]).
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let t = s.trim();
    if !t.is_empty() && t.parse::<f64>().is_ok() {
        return Err(format!(
            "invalid duration {s:?}: give a unit, e.g. {t}s or {t}ms"
        ));
    }
    humantime::parse_duration(t)
        .map_err(|e| format!("invalid duration {s:?}: {e} (use e.g. 10s, 500ms, 100us, 2m)"))
}

/// A number of seconds of the file as a [`Duration`], to the nearest nanosecond:
/// `round(v · 10⁹)` ns, the value the loop used when spans were f64 seconds, so that a file's
/// `period = 0.001` is exactly 1 000 000 ns as before. Negative, NaN, infinite and spans
/// beyond `u64::MAX` ns (584 years) are refused.
pub fn from_seconds(v: f64) -> Result<Duration, String> {
    if !v.is_finite() {
        return Err(format!("{v} is not a duration: give {FORMS}"));
    }
    if v < 0.0 {
        return Err(format!("{v} s is negative: a duration is >= 0"));
    }
    let ns = (v * 1e9).round();
    // u64::MAX as f64 rounds up to 2^64: refusing from there keeps the cast in range.
    if ns >= u64::MAX as f64 {
        return Err(format!(
            "{v} s is too long (at most {} s)",
            u64::MAX / 1_000_000_000
        ));
    }
    Ok(Duration::from_nanos(ns as u64))
}

/// The inverse of [`from_seconds`] for the file and the JSON: ns / 10⁹ in one rounding, so
/// that a span read from `0.001` is written back as `0.001` (`as_secs_f64` adds the whole
/// seconds and the fraction in two roundings, which can differ in the last digit above 1 s).
pub fn to_seconds(d: Duration) -> f64 {
    d.as_nanos() as f64 / 1e9
}

/// serde, for `#[serde(with = "crate::duration::secs")]`: a span read as a number of seconds
/// or a humantime string, written as a number of seconds.
pub(crate) mod secs {
    use super::*;

    pub(crate) fn serialize<S: serde::Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(to_seconds(*d))
    }

    pub(crate) fn deserialize<'de, D: serde::Deserializer<'de>>(
        d: D,
    ) -> Result<Duration, D::Error> {
        d.deserialize_any(Span)
    }
}

struct Span;

impl<'de> Visitor<'de> for Span {
    type Value = Duration;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "a duration: {FORMS}")
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Duration, E> {
        from_seconds(v).map_err(E::custom)
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Duration, E> {
        self.visit_f64(v as f64)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Duration, E> {
        self.visit_f64(v as f64)
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<Duration, E> {
        // humantime-serde parses the string; its error says only "expected a duration", so
        // the message here names the forms (and a unitless string, the common slip).
        humantime_serde::deserialize(v.into_deserializer()).map_err(|_: E| {
            let t = v.trim();
            if t.parse::<f64>().is_ok() {
                E::custom(format!(
                    "invalid duration {v:?}: give a unit (\"{t}s\", \"{t}ms\") or the number of seconds without quotes"
                ))
            } else {
                E::custom(format!("invalid duration {v:?}: give {FORMS}"))
            }
        })
    }
}

/// The JSON Schema of a span (the key reference's type column: "number or string").
pub(crate) fn schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
    schemars::json_schema!({
        "anyOf": [
            { "type": "number", "minimum": 0.0, "description": "seconds" },
            { "type": "string", "description": "a humantime duration: \"1ms\", \"250us\", \"10s\"" }
        ]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A number of seconds gives the nanoseconds the loop computed before spans were
    /// Durations (`(s * 1e9).round()`), for every default span and the usual values, and is
    /// written back as the same number.
    #[test]
    fn seconds_round_trip_to_the_old_nanoseconds() {
        let d = crate::Config::default();
        let defaults = [
            d.timing.period,
            d.timing.duration,
            d.rt.connect_timeout,
            d.rt.spin_window,
            d.rt.spin_lead,
            d.ipc.peer_timeout,
            d.logging.rotate_interval,
        ];
        let old: [f64; 7] = [1e-3, 10.0, 5.0, 100e-6, 20e-6, 0.5, 0.0];
        for (span, s) in defaults.iter().zip(old) {
            assert_eq!(span.as_nanos(), (s * 1e9).round() as u128, "{s}");
            assert_eq!(to_seconds(*span), s);
        }
        for s in [
            1e-3_f64,
            2e-3,
            5e-4,
            1.25e-4,
            1e-5,
            0.999_999_999,
            1.0,
            2.001,
            3600.0,
            86_400.5,
        ] {
            let span = from_seconds(s).unwrap();
            assert_eq!(span.as_nanos(), (s * 1e9).round() as u128, "{s}");
            assert_eq!(to_seconds(span), s, "{s}");
        }
        for bad in [-1e-3, f64::NAN, f64::INFINITY, 1e300] {
            assert!(from_seconds(bad).is_err(), "{bad}");
        }
    }
}
