//! The `grip` command line as a library: `main.rs` only calls [`cli::main`],
//! and tests drive the same functions in-process.

pub mod cli;
pub mod eval_vdp;
pub mod fleet;
pub mod fleet_log;
pub mod models;
pub mod operator;
pub mod plot;
pub mod report;
pub mod train_skid;
pub mod vdp;
