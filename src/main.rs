//! `fuzzyloop`: the command-line front end, and the one executable of all three processes.
//! Started as `fuzzyloop-plant`, `fuzzyloop-controller` or `fuzzyloop-logger` (argv[0], as
//! `fuzzyloop run` and the systemd units do), it runs that role; `fuzzyloop plant|controller|
//! logger [ARGS]` does the same for a human. Otherwise: `run` supervises the three processes,
//! `sim` runs the paper's simulation offline, `config print` shows the effective configuration.
//!
//! Everything is in the library (`src/lib.rs`, the CLI in `src/cli.rs`); the executable adds
//! only what belongs to a process: the global allocator.

/// Counts system-allocator calls and serves the loop's small allocations from a pre-faulted
/// pool while a real-time loop has armed it; otherwise it delegates to `System`, so the CLI's
/// own commands are unaffected.
#[global_allocator]
static ALLOC: fuzzyloop_rt::CountingAllocator = fuzzyloop_rt::CountingAllocator;

fn main() -> std::process::ExitCode {
    fuzzyloop::cli::main()
}
