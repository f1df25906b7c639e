//! Keys that moved into a model's or a law's table (the registry, docs/extending.md): a file
//! that still has one is refused with the key's new place, instead of serde's bare "unknown
//! field".

use crate::error::ConfigError;

/// (old key, new key) — the motor's parameters moved to `[plant.motor]`, the paper laws'
/// to `[controller.robust]` / `[controller.baseline]`.
const MOVED: &[(&str, &str)] = &[
    ("plant.inertia", "plant.motor.inertia"),
    ("plant.sigma0", "plant.motor.friction.sigma0"),
    ("plant.sigma1", "plant.motor.friction.sigma1"),
    ("plant.sigma2", "plant.motor.friction.sigma2"),
    ("plant.coulomb", "plant.motor.friction.coulomb"),
    ("plant.stiction", "plant.motor.friction.stiction"),
    (
        "plant.stribeck_velocity",
        "plant.motor.friction.stribeck_velocity",
    ),
    (
        "controller.lambda",
        "controller.robust.lambda (and controller.baseline.lambda)",
    ),
    (
        "controller.k",
        "controller.robust.k (and controller.baseline.k)",
    ),
    ("controller.bounds", "controller.robust.bounds"),
    ("controller.gamma1", "controller.robust.gamma1"),
    ("controller.gamma2", "controller.robust.gamma2"),
    ("controller.sigma1", "controller.robust.sigma1"),
    ("controller.sigma2", "controller.robust.sigma2"),
    ("controller.delta1", "controller.robust.delta1"),
    ("controller.delta2", "controller.robust.delta2"),
    ("controller.rho0", "controller.robust.rho0"),
    ("controller.eps0", "controller.robust.eps0"),
    ("controller.rho_w", "controller.robust.rho_w"),
    ("controller.eps_n", "controller.robust.eps_n"),
    (
        "controller.freeze_adaptation_on_miss",
        "controller.robust.freeze_adaptation_on_miss",
    ),
    ("controller.fls", "controller.robust.fls"),
];

/// The moved key that `key` (dotted, as `--set` takes it) is or lies under, and its new place:
/// `controller.fls.centres` is under `controller.fls`.
pub fn moved_key(key: &str) -> Option<(&'static str, &'static str)> {
    MOVED
        .iter()
        .find(|(old, _)| {
            key == *old
                || key
                    .strip_prefix(old)
                    .is_some_and(|rest| rest.starts_with('.'))
        })
        .copied()
}

/// What a moved key's refusal says.
pub fn moved_message(old: &str, new: &str) -> String {
    format!(
        "`{old}` has moved to `{new}` (each plant model and each law has its own table: docs/config.md)"
    )
}

/// Refuse a file with a moved key, naming where it went. Text that is not TOML is left to the
/// parser's own error.
pub(crate) fn check_moved_keys(text: &str, path: Option<&str>) -> Result<(), ConfigError> {
    let Ok(table) = text.parse::<toml::Table>() else {
        return Ok(());
    };
    for (old, new) in MOVED {
        let (section, key) = old.split_once('.').unwrap_or(("", old));
        let found = table
            .get(section)
            .and_then(|s| s.as_table())
            .is_some_and(|s| s.contains_key(key));
        if found {
            return Err(ConfigError::Parse {
                path: path.map(str::to_string),
                message: moved_message(old, new),
            });
        }
    }
    Ok(())
}
