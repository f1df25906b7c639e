//! `fuzzyloop` as a library: the CLI ([`cli::main`], which the executable `src/main.rs` calls)
//! and the types others read, first of all the run report ([`report::RunReport`], the schema of
//! `<run_dir>/report.json`). Integration tests read the report through it, so a renamed field
//! fails to compile instead of failing at run time.
//!
//! ```no_run
//! let report = fuzzyloop::report::RunReport::read(std::path::Path::new("runs/x/report.json"))?;
//! println!("{} deadline misses", report.deadlines.misses);
//! # Ok::<(), anyhow::Error>(())
//! ```

mod bench;
mod bench_controllers;
mod bench_ipc;
mod bench_multihost;
pub mod cli;
mod deploy;
mod external;
mod interop;
mod live;
mod machine;
mod outdir;
mod plot;
mod replay;
mod replay_plot;
pub mod report;
pub mod response;
mod run;
mod sim;
