//! Our side of the comparison with PyTorch and pytorch_mppi
//! (`crates/rollout/peers/compare.sh` drives it; see docs/benchmarks.md):
//! - `models --out DIR` writes the benchmark's random models as checkpoints
//!   the Python side loads, so both sides run the same weights;
//! - `rollout --model DIR` prints the world-frame rollouts of fixed
//!   controls, which the Python side must reproduce before it is timed;
//! - `time --model DIR ...` times `Mppi::plan` and prints the figures as JSON.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use grip_fe::{Checkpoint, Manifest, Normalization};
use grip_mppi::examples::{benchmark_config, QuadraticGoal};
use grip_mppi::{BatchDynamics, Mppi};
use grip_rollout::{benchmark_model, FeDynamics};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

#[derive(Debug, Parser)]
#[command(about = "grip's MPPI over the function encoder, as the peer comparison runs it")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Write the robot (k = 3, 2 x 16) and paper (k = 8, 2 x 128) models,
    /// random (seed 0) with an average function, to DIR/robot and DIR/paper.
    Models {
        #[arg(long)]
        out: PathBuf,
    },
    /// Print, as JSON, ROWS rollouts of HORIZON steps of fixed controls from
    /// fixed states, alpha 0.2 for every basis, dt 0.1.
    Rollout {
        #[arg(long)]
        model: PathBuf,
        #[arg(long, default_value_t = 8)]
        rows: usize,
        #[arg(long, default_value_t = 25)]
        horizon: usize,
    },
    /// Time MPPI iterations (the benchmark's configuration) and print the
    /// median, 10th and 90th percentile in milliseconds as JSON.
    Time {
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        samples: usize,
        #[arg(long)]
        horizon: usize,
        /// Rollout threads (1 or 2).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        #[arg(long, default_value_t = 50)]
        iterations: usize,
        /// Iterations run first and not timed (buffers, caches, warm start).
        #[arg(long, default_value_t = 5)]
        warmup: usize,
        /// Keep warming up until this long has passed too: an idle core of
        /// a virtual machine (or one at a low clock) takes a few hundred
        /// milliseconds of work to come up to speed.
        #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
        warmup_seconds: f64,
        /// Instruction-set path: avx512, avx2 or portable (default: the CPU's best).
        #[arg(long)]
        isa: Option<grip_fe::Isa>,
    },
}

fn write_models(out: &std::path::Path) -> Result<()> {
    for (name, k, width) in [("robot", 3, 16), ("paper", 8, 128)] {
        let model = benchmark_model(k, width, grip_fe::Integrator::Rk4, false)?;
        let manifest = Manifest {
            normalization: Normalization::identity(&model.arch),
            training: serde_json::json!({ "random": { "seed": 0 } }),
            data: serde_json::json!("none: random weights for the peer comparison"),
            ..Manifest::for_model(&model, 0.1, vec![1e-4; 6])
        };
        let dir = out.join(name);
        Checkpoint::new(model, manifest)?.save(&dir).with_context(|| format!("writing {}", dir.display()))?;
    }
    Ok(())
}

fn dynamics(dir: &std::path::Path, capacity: usize, threads: usize) -> Result<FeDynamics> {
    let checkpoint = Checkpoint::load(dir).with_context(|| format!("loading the model in {}", dir.display()))?;
    let k = checkpoint.model.arch.num_basis;
    let mut d = FeDynamics::with_threads(Arc::new(checkpoint.model), capacity, threads)?;
    d.set_alpha(&vec![0.2; k])?;
    Ok(d)
}

fn rollout(dir: &std::path::Path, rows: usize, horizon: usize) -> Result<serde_json::Value> {
    let mut d = dynamics(dir, rows, 1)?;
    let mut states: Vec<f32> = (0..rows).flat_map(|r| [0.1 * r as f32, -0.05 * r as f32, 0.3 * r as f32 - 1.0, 0.5, 0.0, 0.1]).collect();
    let mut trajectory = vec![states.clone()];
    let mut next = vec![0.0; states.len()];
    let mut controls_all = Vec::new();
    for t in 0..horizon {
        let controls: Vec<f32> =
            (0..rows).flat_map(|r| [1.5 * (0.3 * t as f32 + r as f32).sin(), 1.5 * (0.2 * t as f32 + 0.5 * r as f32).cos()]).collect();
        d.step(&states, &controls, 0.1, &mut next)?;
        std::mem::swap(&mut states, &mut next);
        trajectory.push(states.clone());
        controls_all.push(controls);
    }
    Ok(serde_json::json!({ "alpha": 0.2, "dt": 0.1, "controls": controls_all, "states": trajectory }))
}

fn time(
    dir: &std::path::Path,
    samples: usize,
    horizon: usize,
    threads: usize,
    iterations: usize,
    warmup: usize,
    warmup_seconds: f64,
    isa: Option<grip_fe::Isa>,
) -> Result<serde_json::Value> {
    if iterations == 0 {
        bail!("--iterations must be at least 1");
    }
    let mut d = dynamics(dir, samples, threads)?;
    if let Some(isa) = isa {
        d.set_isa(isa);
    }
    let mut mppi = Mppi::new(benchmark_config(samples, horizon), 2)?;
    let cost = QuadraticGoal { goal: [5.0, 0.0] };
    let x0 = [0.0f32, 0.0, 0.0, 0.5, 0.0, 0.0];
    let warming = Instant::now();
    let mut warmed = 0;
    while warmed < warmup || warming.elapsed().as_secs_f64() < warmup_seconds {
        std::hint::black_box(mppi.plan(&x0, &mut d, &cost)?.cost);
        warmed += 1;
    }
    let mut ms = Vec::with_capacity(iterations);
    for _ in 0..iterations {
        let start = Instant::now();
        std::hint::black_box(mppi.plan(&x0, &mut d, &cost)?.cost);
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    Ok(
        serde_json::json!({ "median_ms": at(0.5), "p10_ms": at(0.1), "p90_ms": at(0.9), "iterations": iterations, "warmup_iterations": warmed, "threads": d.threads(), "isa": d.isa().name() }),
    )
}

fn main() -> Result<()> {
    let value = match Cli::parse().command {
        Command::Models { out } => return write_models(&out),
        Command::Rollout { model, rows, horizon } => rollout(&model, rows, horizon)?,
        Command::Time { model, samples, horizon, threads, iterations, warmup, warmup_seconds, isa } => {
            time(&model, samples, horizon, threads, iterations, warmup, warmup_seconds, isa)?
        }
    };
    println!("{value}");
    Ok(())
}
