//! `--set KEY=VALUE`: any config key, by its dotted path. The config is turned into a TOML
//! table, the value (TOML syntax; a bare word is a string) put at the key, and the table read
//! back and validated as a config file would be — so every rule of `fuzzyloop_config` applies
//! and every error names the key.

use fuzzyloop_config::{Config, ConfigError, ValidConfig};

/// Why a `--set` was refused.
#[derive(Debug, thiserror::Error)]
pub enum SetError {
    /// Not `KEY=VALUE`.
    #[error("--set {arg:?}: expected KEY=VALUE, e.g. controller.robust.gamma1=2.5")]
    Syntax {
        /// The argument.
        arg: String,
    },
    /// A part of the key's path is a value, not a table.
    #[error("--set {key}: `{prefix}` is a value, not a table")]
    NotATable {
        /// The key.
        key: String,
        /// Its part that is a value.
        prefix: String,
    },
    /// The value does not fit the key (unknown key, wrong type).
    #[error("--set {key}={value}: {message}")]
    Value {
        /// The key.
        key: String,
        /// The value given.
        value: String,
        /// The config reader's message.
        message: String,
    },
    /// The config with the value breaks a rule.
    #[error("--set {key}: {source}")]
    Invalid {
        /// The key.
        key: String,
        /// The rule.
        source: ConfigError,
    },
    /// The key has moved to a model's or a law's table (docs/config.md).
    #[error("--set {key}: {message}")]
    Moved {
        /// The key.
        key: String,
        /// Where it went (the message a config file with it gets).
        message: String,
    },
    /// The replay cannot change this key (its schedule is of the recorded clock).
    #[error("--set {key}: {reason}")]
    Fixed {
        /// The key.
        key: String,
        /// Why.
        reason: &'static str,
    },
    /// A sweep axis is not `KEY=START:STOP:COUNT`.
    #[error("--sweep {arg:?}: {reason}")]
    Sweep {
        /// The argument.
        arg: String,
        /// What is wrong.
        reason: String,
    },
}

/// Keys a replay cannot change: the schedule is one entry per recorded period on the
/// recorded clock.
const FIXED: &[(&str, &str)] = &[
    (
        "timing.period",
        "the recorded schedule is of the recorded period; a replay keeps it",
    ),
    (
        "timing.duration",
        "a replay runs the recorded periods; its length is the log's",
    ),
];

/// Parse a `--set` value: TOML syntax (numbers, booleans, strings in quotes, arrays, inline
/// tables), else the text as a string (`controller.law=baseline`).
pub fn parse_value(text: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {text}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

/// Split `KEY=VALUE`.
pub fn split(arg: &str) -> Result<(&str, &str), SetError> {
    match arg.split_once('=') {
        Some((k, v)) if !k.trim().is_empty() && !k.split('.').any(str::is_empty) => {
            Ok((k.trim(), v.trim()))
        }
        _ => Err(SetError::Syntax { arg: arg.into() }),
    }
}

/// The value at dotted `key` of `cfg`, if the key is there.
pub fn get(cfg: &Config, key: &str) -> Option<toml::Value> {
    let mut v = toml::Value::try_from(cfg).ok()?;
    for part in key.split('.') {
        v = v.as_table_mut()?.remove(part)?;
    }
    Some(v)
}

/// `cfg` with `value` at dotted `key`, validated.
pub fn set_value(
    cfg: &ValidConfig,
    key: &str,
    value: toml::Value,
) -> Result<ValidConfig, SetError> {
    if let Some((_, reason)) = FIXED.iter().find(|(k, _)| *k == key) {
        return Err(SetError::Fixed {
            key: key.into(),
            reason,
        });
    }
    if let Some((old, new)) = fuzzyloop_config::migrate::moved_key(key) {
        return Err(SetError::Moved {
            key: key.into(),
            message: fuzzyloop_config::migrate::moved_message(old, new),
        });
    }
    let shown = value.to_string();
    let bad = |message: String| SetError::Value {
        key: key.into(),
        value: shown.clone(),
        message,
    };
    let mut root = toml::Value::try_from(&**cfg).map_err(|e| bad(e.to_string()))?;
    let parts: Vec<&str> = key.split('.').collect();
    let mut table = root
        .as_table_mut()
        .ok_or_else(|| bad("the config is not a table".into()))?;
    for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
        // A missing table (an optional one such as plant.arm) is created; the reader then
        // says whether it may exist.
        let entry = table
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = entry.as_table_mut().ok_or_else(|| SetError::NotATable {
            key: key.into(),
            prefix: parts[..=i].join("."),
        })?;
    }
    table.insert(parts[parts.len() - 1].to_string(), value);
    let out: Config = root
        .try_into()
        .map_err(|e: toml::de::Error| bad(e.message().to_string()))?;
    // The selected model's and law's tables are filled (`controller.law=baseline` on a
    // robust run gets the baseline's defaults), then every rule is checked.
    Ok(ValidConfig::new(out)
        .map_err(|source| SetError::Invalid {
            key: key.into(),
            source,
        })?
        .0)
}

/// `cfg` with every `KEY=VALUE` of `assignments` applied in order (each validated, so an
/// error names its own key).
pub fn apply_set(cfg: &ValidConfig, assignments: &[String]) -> Result<ValidConfig, SetError> {
    let mut out = cfg.clone();
    for a in assignments {
        let (key, value) = split(a)?;
        out = set_value(&out, key, parse_value(value))?;
    }
    Ok(out)
}
