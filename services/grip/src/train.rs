//! `grip train`: its arguments, its progress bars and what it prints; the
//! training itself is grip_eval's ([`grip_eval::training`], [`grip_eval::skid`]).

use anyhow::Result;
use clap::{Args, Subcommand, ValueEnum};
use indicatif::ProgressBar;
use std::path::PathBuf;

/// `grip train`: on recorded datasets, or a subcommand.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct TrainArgs {
    #[command(subcommand)]
    command: Option<Train>,
    #[command(flatten)]
    data: DataTrainArgs,
}

#[derive(Debug, Args)]
struct DataTrainArgs {
    /// Datasets from `grip data import`; each terrain of each file is one function.
    #[arg(long, required = true, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Output folder: split.json and seed-<s>/{fe,node,maml}.
    #[arg(long, default_value = "runs/logs/models")]
    out: PathBuf,
    /// Number of seeds (each trains its own three models).
    #[arg(long, default_value_t = 1)]
    seeds: usize,
    /// The first seed (seeds first..first+N).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Number of basis functions k.
    #[arg(long, default_value_t = 8)]
    num_basis: usize,
    /// Width of the two hidden layers.
    #[arg(long, default_value_t = 32)]
    width: usize,
    /// How each MLP's dx/dt is integrated over a step, for all three models:
    /// rk4 (the paper's, four evaluations) or euler (the discrete-step
    /// variant, one evaluation, a quarter of the cost; see docs/benchmarks.md
    /// for its k-step accuracy).
    #[arg(long, value_enum, default_value_t = IntegratorArg::Rk4)]
    integrator: IntegratorArg,
    /// The function encoder's bases share one hidden trunk, each its own
    /// linear output head (the baselines stay one MLP, parameter-matched).
    /// With --integrator euler the planner evaluates the trunk once a step
    /// for all bases; with rk4 every basis still has its own stages.
    #[arg(long)]
    shared_trunk: bool,
    /// Adam steps per model (about 20 min per seed for all three models on two cores).
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 3e-3)]
    learning_rate: f64,
    /// Fraction of each terrain's transitions, at its end, held out for the evaluations.
    #[arg(long, default_value_t = 0.2)]
    holdout: f64,
    /// Length (s) of the time blocks the rest is cut into for validation.
    #[arg(long, default_value_t = 10.0)]
    block_seconds: f64,
    /// Every this-many-th block validates (early stopping); the others train.
    #[arg(long, default_value_t = 5)]
    val_every: usize,
}

/// `grip_fe::Integrator` on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum IntegratorArg {
    Rk4,
    Euler,
}

impl From<IntegratorArg> for grip_fe::Integrator {
    fn from(a: IntegratorArg) -> Self {
        match a {
            IntegratorArg::Rk4 => grip_fe::Integrator::Rk4,
            IntegratorArg::Euler => grip_fe::Integrator::Euler,
        }
    }
}

#[derive(Debug, Subcommand)]
enum Train {
    /// Function encoder for the analytic skid-steer plant, one function per
    /// friction coefficient (the model the local fleet runs).
    Skid(SkidArgs),
}

#[derive(Debug, Args)]
struct SkidArgs {
    /// Checkpoint directory to write.
    #[arg(long, default_value = "models/skid-fe")]
    out: PathBuf,
    #[arg(long, default_value_t = 1500)]
    steps: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of basis functions k.
    #[arg(long, default_value_t = 4)]
    num_basis: usize,
    /// Width of the two hidden layers.
    #[arg(long, default_value_t = 32)]
    width: usize,
}

impl TrainArgs {
    /// The widest hidden layer this command trains: it decides how many
    /// threads candle's products use.
    pub fn widest_trained_layer(&self) -> usize {
        match &self.command {
            Some(Train::Skid(a)) => a.width,
            None => self.data.width,
        }
    }
}

/// Trains what the arguments ask for and prints where it went.
pub fn run(a: TrainArgs) -> Result<()> {
    match a.command {
        Some(Train::Skid(s)) => skid(s),
        None => on_datasets(a.data),
    }
}

fn skid(a: SkidArgs) -> Result<()> {
    let opts = grip_eval::skid::SkidOptions { seed: a.seed, steps: a.steps, num_basis: a.num_basis, width: a.width, ..Default::default() };
    let bar = ProgressBar::new(opts.steps as u64).with_style(crate::cli::bar_style()).with_prefix("skid fe");
    let checkpoint = grip_eval::skid::train(&opts, &mut |p| {
        bar.set_position(p.step as u64);
        if let Some(v) = p.validation {
            bar.set_message(format!("loss {:.2e} val {v:.2e}", p.loss));
        }
    })?;
    bar.finish();
    checkpoint.save(&a.out)?;
    println!("wrote {} (model {}, residual variance {:?})", a.out.display(), checkpoint.id(), checkpoint.manifest.residual_variance);
    Ok(())
}

fn on_datasets(a: DataTrainArgs) -> Result<()> {
    let opts = grip_eval::training::DataTrainOptions {
        data: a.data,
        out: a.out,
        seeds: a.seeds,
        first_seed: a.first_seed,
        num_basis: a.num_basis,
        width: a.width,
        integrator: a.integrator.into(),
        shared_trunk: a.shared_trunk,
        steps: a.steps,
        learning_rate: a.learning_rate,
        holdout: a.holdout,
        block_seconds: a.block_seconds,
        val_every: a.val_every,
        min_transitions: 50,
    };
    let mut stages = crate::cli::Stages::default();
    let sets = grip_eval::training::train(&opts, &mut |seed, p| {
        let b = stages.bar(format!("seed {seed} {}", p.model), p.total);
        b.set_position(p.step as u64);
        if let Some(v) = p.validation {
            b.set_message(format!("loss {:.2e} val {v:.2e}", p.loss));
        }
    })?;
    stages.finish();
    for (s, set) in sets.iter().enumerate() {
        let val = |c: &grip_fe::Checkpoint| c.manifest.training["best_validation_relative_mse"].as_f64().unwrap_or(f64::NAN);
        println!(
            "seed {}: fe {} (validation relative MSE {:.4}), node {:.4}, maml {:.4}",
            opts.first_seed + s as u64,
            set.fe.id(),
            val(&set.fe),
            val(&set.node),
            val(&set.maml)
        );
    }
    println!("wrote {}/split.json and seed-<s>/{{fe,node,maml}}", opts.out.display());
    Ok(())
}
