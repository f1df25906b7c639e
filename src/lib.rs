//! Shared pieces of the fuzzyloop binaries: the common command line of the three services,
//! signal handling, summaries, and the `fuzzyloop` CLI's commands.

pub mod service;
