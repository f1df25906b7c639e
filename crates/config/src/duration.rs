//! Durations as the config file and the command line write them.

use serde::Deserialize;

/// A duration as the config file's strings and the command line write it — `"1ms"`, `"10s"`,
/// `"1.5s"`, `"2m"`, `"100us"` (humantime) — in seconds. A unit is required: a bare `5` is
/// refused (the config file's plain numbers are seconds; see [`seconds`]).
pub fn parse_duration(s: &str) -> Result<f64, String> {
    let t = s.trim();
    if !t.is_empty() && t.parse::<f64>().is_ok() {
        return Err(format!(
            "invalid duration {s:?}: give a unit, e.g. {t}s or {t}ms"
        ));
    }
    humantime::parse_duration(t)
        .map(|d| d.as_secs_f64())
        .map_err(|e| format!("invalid duration {s:?}: {e} (use e.g. 10s, 500ms, 100us, 2m)"))
}

/// serde: a duration key of the file, seconds as a number (`period = 0.001`) or a string of
/// [`parse_duration`] (`period = "1ms"`). Written back as seconds.
pub(crate) fn seconds<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Secs {
        Number(f64),
        Text(String),
    }
    match Secs::deserialize(d)? {
        Secs::Number(v) => Ok(v),
        Secs::Text(t) => parse_duration(&t).map_err(serde::de::Error::custom),
    }
}
