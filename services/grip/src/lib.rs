//! The `grip` command line as a library: `main.rs` only calls [`cli::main`],
//! and tests drive the same functions in-process.

pub mod cli;
pub mod closed_loop;
pub mod dataset;
pub mod deploy;
pub mod eval_closed_loop;
pub mod eval_fleet;
pub mod eval_kstep;
pub mod eval_stream;
pub mod eval_vdp;
pub mod fleet;
pub mod fleet_log;
pub mod local_fleet;
pub mod models;
pub mod online;
pub mod operator;
pub mod plot;
pub mod plot_intervals;
pub mod plot_map;
pub mod report;
pub mod stats;
pub mod synthetic;
pub mod train_data;
pub mod train_skid;
pub mod vdp;
pub mod view;
