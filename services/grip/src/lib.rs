//! The `grip` command line as a library: `main.rs` only calls [`cli::main`],
//! and tests drive the same functions in-process. One module per
//! subcommand owns its arguments and output; the evaluations that need no
//! Zenoh live in grip_eval, the ones that run a fleet in [`closed_loop`].

#![warn(missing_docs)]

pub mod cli;
pub mod closed_loop;
pub mod dataset;
pub mod deploy;
pub mod eval;
pub mod fleet;
pub mod local_fleet;
pub mod operator;
pub mod recorder;
pub mod synthetic;
pub mod train;
pub mod view;
