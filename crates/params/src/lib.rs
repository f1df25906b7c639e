//! The error a parameter check returns, naming its key relative to the table that holds it
//! (`inertia`, `mass[1]`, `friction[0].stiction`), so that each crate validates its own
//! parameters and the config crate only prefixes the table (`plant.arm.`, `controller.pid.`).
//! Used only when a configuration is checked, never in a period.
//!
//! ```
//! use fuzzyloop_params::{ParamError, positive, per_joint};
//! assert!(positive("inertia", 0.0023).is_ok());
//! let e = positive("inertia", -1.0).unwrap_err();
//! assert_eq!(e.key(), "inertia");
//! let e = per_joint::<2>("mass", &[1.0]).unwrap_err();
//! assert_eq!(e.to_string(), "mass = [1.0]: needs one value per joint: the plant has n = 2, 1 given");
//! assert_eq!(e.within("plant.arm").key(), "plant.arm.mass");
//! ```
#![no_std]
extern crate alloc;

use alloc::format;
use alloc::string::{String, ToString};
use core::fmt;

/// Must be finite and > 0.
pub const RULE_POSITIVE: &str = "must be finite and > 0";
/// Must be finite and ≥ 0.
pub const RULE_NON_NEGATIVE: &str = "must be finite and >= 0";
/// Must be finite.
pub const RULE_FINITE: &str = "must be a finite number";

/// A parameter that breaks a rule: its key (dotted, relative to the table being checked), the
/// value as written and the rule.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    key: String,
    value: String,
    rule: String,
    /// The key is already the full key (`plant.motor.inertia` from a check of the
    /// controller's table): [`within`](Self::within) leaves it as it is.
    absolute: bool,
}

impl ParamError {
    /// `key` = `value` breaks `rule`.
    pub fn new(key: impl Into<String>, value: impl fmt::Debug, rule: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            value: format!("{value:?}"),
            rule: rule.into(),
            absolute: false,
        }
    }

    /// An error whose `key` is a full key (from the root of the configuration), whatever
    /// table is being checked.
    pub fn absolute(
        key: impl Into<String>,
        value: impl fmt::Debug,
        rule: impl Into<String>,
    ) -> Self {
        Self {
            absolute: true,
            ..Self::new(key, value, rule)
        }
    }

    /// The same error under the table `prefix` (`plant.arm` + `mass[1]` = `plant.arm.mass[1]`).
    pub fn within(self, prefix: &str) -> Self {
        let key = if prefix.is_empty() || self.absolute {
            self.key
        } else if self.key.is_empty() {
            prefix.to_string()
        } else {
            format!("{prefix}.{}", self.key)
        };
        Self { key, ..self }
    }

    /// The offending key.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The value as written (Debug form).
    pub fn value(&self) -> &str {
        &self.value
    }

    /// The rule it breaks.
    pub fn rule(&self) -> &str {
        &self.rule
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: {}", self.key, self.value, self.rule)
    }
}

impl core::error::Error for ParamError {}

/// `v` finite and > 0.
pub fn positive(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(key, v, RULE_POSITIVE))
    }
}

/// `v` finite and ≥ 0.
pub fn non_negative(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(key, v, RULE_NON_NEGATIVE))
    }
}

/// `v` finite.
pub fn finite(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ParamError::new(key, v, RULE_FINITE))
    }
}

/// `v` within `[lo, hi]` (finite), else the rule names the bound and its `why`.
pub fn within(key: &str, v: f64, lo: f64, hi: f64, why: &str) -> Result<(), ParamError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(ParamError::new(
            key,
            v,
            format!("must be within [{lo:e}, {hi:e}] ({why})"),
        ))
    }
}

/// One value per joint of a plant with N joints, as an array.
pub fn per_joint<const N: usize>(key: &str, v: &[f64]) -> Result<[f64; N], ParamError> {
    if v.len() != N {
        return Err(ParamError::new(
            key,
            v,
            format!(
                "needs one value per joint: the plant has n = {N}, {} given",
                v.len()
            ),
        ));
    }
    Ok(core::array::from_fn(|j| v[j]))
}

/// Every entry of `v` finite and > 0; the error names `key[j]`.
pub fn positive_each(key: &str, v: &[f64]) -> Result<(), ParamError> {
    for (j, x) in v.iter().enumerate() {
        positive(&format!("{key}[{j}]"), *x)?;
    }
    Ok(())
}
