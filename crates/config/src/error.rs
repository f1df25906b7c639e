//! The errors and warnings of a configuration, and the shape rules shared by its tables.

use fuzzyloop_params::ParamError;

/// A rejected configuration: which key, what value, which rule it breaks.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}")]
    Read {
        /// The path given.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, or a value of the wrong type.
    #[error("invalid config{}: {message}", path.as_ref().map(|p| format!(" {p}")).unwrap_or_default())]
    Parse {
        /// The file, if any.
        path: Option<String>,
        /// The parser's message (names the key and line).
        message: String,
    },
    /// A value breaks a rule.
    #[error("invalid config: `{key}` = {value}: {rule}")]
    Invalid {
        /// Dotted key, e.g. `controller.delta1`.
        key: String,
        /// The offending value as written.
        value: String,
        /// The rule it breaks.
        rule: String,
    },
    /// A value of a file breaks a rule: [`ConfigError::Invalid`] with the file and the line
    /// of the key (none when the key is not in the file: its default breaks the rule).
    #[error("invalid config {path}{}: {}", line.map(|l| format!(" line {l}")).unwrap_or_else(|| " (the key is not in the file: its default)".into()), invalid.to_string().trim_start_matches("invalid config: "))]
    InFile {
        /// The file.
        path: String,
        /// 1-based line of the key, table or array that holds the value.
        line: Option<usize>,
        /// The rule broken (an [`ConfigError::Invalid`]).
        invalid: Box<ConfigError>,
    },
}

pub(crate) fn invalid(
    key: &str,
    value: impl std::fmt::Debug,
    rule: impl Into<String>,
) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        value: format!("{value:?}"),
        rule: rule.into(),
    }
}

/// Something legal but probably not what the user wants.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigWarning {
    /// The key it concerns.
    pub key: String,
    /// What is wrong and what happens.
    pub message: String,
}

impl std::fmt::Display for ConfigWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}`: {}", self.key, self.message)
    }
}

pub(crate) fn within(key: &str, v: f64, (lo, hi): (f64, f64)) -> Result<(), ConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(invalid(key, v, format!("must be within [{lo}, {hi}]")))
    }
}

pub(crate) fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, v, "must be finite and > 0"))
    }
}

/// The shape rule of per-joint keys: exactly one value per joint.
pub(crate) fn joints(key: &str, v: &[f64], n: usize) -> Result<(), ConfigError> {
    if v.len() == n {
        Ok(())
    } else {
        Err(invalid(
            key,
            v,
            format!(
                "needs one value per joint: the plant has n = {n}, {} given",
                v.len()
            ),
        ))
    }
}

pub(crate) const RULE_POSITIVE: &str = "must be finite and > 0";
pub(crate) const RULE_NON_NEGATIVE: &str = "must be finite and >= 0";
pub(crate) const RULE_FINITE: &str = "must be a finite number";

/// A parameter error of a table, under the table's key (`plant`, `controller.robust`).
pub(crate) fn param_error(e: ParamError, table: &str) -> ConfigError {
    let e = e.within(table);
    ConfigError::Invalid {
        key: e.key().to_string(),
        value: e.value().to_string(),
        rule: e.rule().to_string(),
    }
}
