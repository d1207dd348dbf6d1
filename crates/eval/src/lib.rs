//! grip's evaluations that need no Zenoh, and the training runs behind
//! them: the seed paper's four online predictors and the batch oracle
//! ([`online`]), the Van der Pol experiment ([`vdp`]), one-step and k-step
//! prediction over robot logs ([`stream`], [`kstep`]), training on
//! recorded datasets and on the analytic skid-steer plant ([`training`],
//! [`skid`]), and the statistics, metrics and plots every evaluation
//! shares. The `grip` command line parses arguments and prints tables over
//! these; the closed-loop evaluations, which run a fleet over Zenoh, live
//! in `grip::closed_loop` and use the statistics and plots from here.

#![warn(missing_docs)]

pub mod kstep;
pub mod metrics;
pub mod models;
pub mod online;
pub mod plot;
pub mod skid;
pub mod stats;
pub mod stream;
pub mod training;
pub mod vdp;

use anyhow::{Context, Result};
use std::path::Path;

/// [`grip_fe::write_atomic`] (a reader sees the old file or the whole new
/// one), its error naming the file: every report, CSV and plot goes
/// through it.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    grip_fe::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}
