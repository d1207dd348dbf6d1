//! The `grip` command line as a library: `main.rs` only calls [`cli::main`],
//! and tests drive the same functions in-process.

pub mod cli;
pub mod eval_vdp;
pub mod models;
pub mod plot;
pub mod report;
pub mod vdp;
