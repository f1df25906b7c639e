//! The three real-time processes of a fuzzyloop instance — plant emulator, controller,
//! logger — as library entry points. The `fuzzyloop` executable runs one of them when it is
//! started under the role's name (argv[0] `fuzzyloop-plant`, `fuzzyloop-controller`,
//! `fuzzyloop-logger`; that is how `fuzzyloop run` and the systemd units start them) or as
//! `fuzzyloop plant|controller|logger [ARGS]`. Each `main` takes the role's command line,
//! program name first, and parses it with the role's own options.
//!
//! This package carries no plotting or progress-bar code: that stays in the CLI.

pub mod common;
pub mod controller;
pub mod logger;
pub mod mcap_log;
pub mod plant;
pub mod segments;
pub mod step_trace;
pub mod summary;

/// A role's entry point: its command line, program name first.
pub type RoleMain = fn(Vec<std::ffi::OsString>) -> std::process::ExitCode;

/// The roles, by the process name each runs under.
pub const ROLES: [(&str, RoleMain); 3] = [
    ("fuzzyloop-plant", plant::main),
    ("fuzzyloop-controller", controller::main),
    ("fuzzyloop-logger", logger::main),
];
