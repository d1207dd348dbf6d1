//! Argument parsing, progress display and the top-level error print.

use crate::eval_vdp::{self, Event, VdpOptions, METHODS};
use crate::report;
use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(name = "grip", version, about = "Online terrain adaptation of learned robot dynamics (function encoders + RLS)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run an evaluation and write its summary, CSV and plot.
    #[command(subcommand)]
    Eval(Eval),
    /// Train a model.
    #[command(subcommand)]
    Train(Train),
    /// Run or inspect a fleet.
    #[command(subcommand)]
    Fleet(crate::fleet::FleetCommand),
    /// Live coefficients, covariance and health of one robot's estimator.
    Query(crate::operator::QueryArgs),
    /// A live terminal view of one robot: alpha, trace of P, innovation, terrain.
    Watch(crate::operator::WatchArgs),
    /// The fleet's coefficient registry.
    #[command(subcommand)]
    Registry(crate::operator::RegistryCommand),
    /// Send a robot to (X, Y) in the world frame.
    Goal(crate::operator::GoalArgs),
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

#[derive(Debug, Subcommand)]
enum Eval {
    /// Van der Pol with mu switching (1.0 -> 2.8 -> 0.7): FE+RLS vs batch-FE
    /// oracle, static neural ODE and online MAML, as in the seed paper.
    Vdp(VdpArgs),
}

#[derive(Debug, Args)]
struct VdpArgs {
    /// Small models and short training (about a minute per seed on 2 cores);
    /// without it the paper's sizes are used (k = 8, 2x128, 10,000 steps: hours).
    #[arg(long)]
    quick: bool,
    /// Override the number of training steps (quick: 1,500; paper: 10,000).
    #[arg(long)]
    steps: Option<usize>,
    /// Override the Adam learning rate (quick: 3e-3; paper: 1e-3).
    #[arg(long)]
    learning_rate: Option<f64>,
    /// Number of seeds (each trains its own models).
    #[arg(long, default_value_t = 1)]
    seeds: usize,
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Output folder for summary.json, error_over_time.{csv,png} and models/.
    #[arg(long, default_value = "runs/vdp")]
    out: PathBuf,
    /// Load trained models from DIR/seed-<s>/{fe,node,maml} instead of training.
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
    /// mu of each segment of the test stream.
    #[arg(long, value_delimiter = ',', default_value = "1.0,2.8,0.7")]
    mus: Vec<f64>,
    /// Samples per segment (dt = 0.1 s each).
    #[arg(long, default_value_t = 200)]
    segment_steps: usize,
    /// RLS forgetting factor gamma.
    #[arg(long, default_value_t = 0.95)]
    forgetting: f64,
    /// RLS innovation-gate probability (chi-square); 0 turns the gate off.
    #[arg(long, default_value_t = 0.999)]
    gate: f64,
    /// Scale on the model's residual variance used as RLS noise R.
    #[arg(long, default_value_t = 1.0)]
    noise_scale: f64,
    /// Recent samples MAML adapts on before each prediction.
    #[arg(long, default_value_t = 50)]
    maml_buffer: usize,
}

/// Parses, runs, prints an error once; exit code 1 on failure.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    grip_train::tune_allocator();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:?}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(Train::Skid(a)) => train_skid_cli(a),
        Command::Fleet(c) => crate::fleet::run(c),
        Command::Query(a) => crate::operator::query(a),
        Command::Watch(a) => crate::operator::watch(a),
        Command::Registry(c) => crate::operator::registry(c),
        Command::Goal(a) => crate::operator::goal(a),
        Command::Eval(Eval::Vdp(a)) => {
            let mut opts = VdpOptions::new(a.quick, a.out);
            opts.seeds = a.seeds;
            opts.first_seed = a.first_seed;
            opts.models = a.models;
            opts.mus = a.mus;
            opts.segment_steps = a.segment_steps;
            opts.forgetting = a.forgetting;
            opts.maml_buffer = a.maml_buffer;
            opts.steps = a.steps;
            opts.gate_probability = (a.gate > 0.0).then_some(a.gate);
            opts.noise_scale = a.noise_scale;
            opts.learning_rate = a.learning_rate;
            eval_vdp_cli(&opts)
        }
    }
}

fn train_skid_cli(a: SkidArgs) -> Result<()> {
    let opts =
        crate::train_skid::SkidOptions { seed: a.seed, steps: a.steps, num_basis: a.num_basis, width: a.width, ..Default::default() };
    let bar = ProgressBar::new(opts.steps as u64).with_style(bar_style()).with_prefix("skid fe");
    let checkpoint = crate::train_skid::train(&opts, &mut |p| {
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

pub(crate) fn bar_style() -> ProgressStyle {
    ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} {msg} (eta {eta})")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

fn eval_vdp_cli(opts: &VdpOptions) -> Result<()> {
    let bars = MultiProgress::new();
    let style = bar_style();
    let mut current: Option<(String, ProgressBar)> = None;
    let mut bar_for = |label: String, total: usize| -> ProgressBar {
        match &current {
            Some((l, b)) if *l == label => b.clone(),
            _ => {
                if let Some((_, b)) = current.take() {
                    b.finish();
                }
                let b = bars.add(ProgressBar::new(total as u64).with_style(style.clone()).with_prefix(label.clone()));
                current = Some((label, b.clone()));
                b
            }
        }
    };
    let results = eval_vdp::run(opts, &mut |event| match event {
        Event::Training { seed, progress } => {
            let b = bar_for(format!("seed {seed} {}", progress.model), progress.total);
            b.set_position(progress.step as u64);
            if progress.step % 10 == 0 || progress.validation.is_some() {
                let val = progress.validation.map(|v| format!(" val {v:.2e}")).unwrap_or_default();
                b.set_message(format!("loss {:.2e}{val}", progress.loss));
            }
        }
        Event::Streaming { seed, step, total } => {
            bar_for(format!("seed {seed} stream"), total).set_position(step as u64);
        }
    })?;
    if let Some((_, b)) = current.take() {
        b.finish();
    }
    report::write_all(opts, &results)?;
    let summary = report::summarize(opts, &results);
    println!("\nVan der Pol, mu = {:?}, {} samples per segment, {} seed(s)", opts.mus, opts.segment_steps, opts.seeds);
    println!("{:<8} {:>5} {:>12} {:>12} {:>12} {:>18}", "method", "mu", "MSE median", "MSE min", "MSE max", "to 1.5x oracle");
    for m in METHODS {
        for a in summary.aggregate.iter().filter(|a| a.method == m) {
            let reach = a.samples_to_oracle_worst.map_or("never".into(), |w| format!("<= {w} samples"));
            println!("{:<8} {:>5} {:>12.3e} {:>12.3e} {:>12.3e} {:>18}", a.method, a.mu, a.mse_median, a.mse_min, a.mse_max, reach);
        }
    }
    let c = &summary.checks;
    println!(
        "\nFE-RLS within 1.5x oracle within {} samples of every switch: {}",
        report::ADAPT_BUDGET,
        if c.fe_rls_reaches_oracle { "yes" } else { "NO" }
    );
    println!(
        "FE-RLS out-of-range MSE <= {} x static NODE: {} (worst ratio {:.3})",
        report::NODE_FACTOR,
        if c.fe_rls_beats_node_out_of_range { "yes" } else { "NO" },
        c.worst_out_of_range_ratio
    );
    println!("wrote {}/summary.json, error_over_time.csv, error_over_time.png", opts.out.display());
    Ok(())
}
