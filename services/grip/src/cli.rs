//! Argument parsing, progress display and the top-level error print.

use crate::eval_vdp::{self, Event, VdpOptions, METHODS};
use crate::report;
use anyhow::Result;
use clap::{Args, Parser, Subcommand, ValueEnum};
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
    /// Train a model: `grip train --data a.mcap b.mcap ...` (robot logs,
    /// one function per terrain), or `grip train skid` (the analytic plant).
    Train(TrainArgs),
    /// Robot logs: import into MCAP datasets, and inspect them.
    #[command(subcommand)]
    Data(crate::dataset::DataCommand),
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
    /// Serve the fleet live to Foxglove: every robot's pose, plan and
    /// estimate on a Foxglove WebSocket server (docs/operators.md).
    View(crate::view::ViewArgs),
    /// The docker-compose fleet's files (see deploy/README.md).
    #[command(subcommand)]
    Deploy(Deploy),
    /// Print a shell completion script: `grip completions bash >
    /// ~/.local/share/bash-completion/completions/grip` (zsh: a file
    /// `_grip` on $fpath; fish: ~/.config/fish/completions/grip.fish).
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

#[derive(Debug, Subcommand)]
enum Deploy {
    /// Write docker-compose.yml, the scenario and every process's Zenoh
    /// configuration (TLS, access control) for N robots.
    Render(crate::deploy::RenderArgs),
    /// Print the certificate names deploy/certs.sh must make for N robots.
    Certs {
        #[arg(long, default_value_t = 3, env = "ROBOTS")]
        robots: usize,
    },
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct TrainArgs {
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

#[derive(Debug, Subcommand)]
enum Eval {
    /// Van der Pol with mu switching (1.0 -> 2.8 -> 0.7): FE+RLS vs batch-FE
    /// oracle, static neural ODE and online MAML, as in the seed paper.
    Vdp(VdpArgs),
    /// One-step prediction error over robot logs: FE-RLS from zero, batch-FE
    /// oracle, static NODE, online MAML; on each terrain's held-out block,
    /// or whole files with terrain switches marked (--whole).
    Stream(StreamArgs),
    /// k-step prediction from random starts in each terrain's held-out block,
    /// integrating the recorded commands; median and 10th-90th percentile.
    Kstep(KstepArgs),
    /// The MuJoCo plant in lockstep with ingest, estimator (or, for MAML, the
    /// adapter), registry and a lockstep planner, once per model and run:
    /// completion, collisions, time to finish, tracking error, prediction
    /// error around terrain changes.
    ClosedLoop(ClosedLoopArgs),
    /// Fleet seeding: the same loop with FE-RLS, registry on against off;
    /// what a robot gains on a terrain another robot crossed first.
    Seeding(SeedingArgs),
    /// Fleet learning: N robots (2, 4, 8) over a lap of pavement, turf,
    /// gravel and ice, turf getting wet mid-run, one robot heavier; registry
    /// on against off, several seeds. Acceptance of honest contributions,
    /// calibration of their covariances, time to the wet turf's new version,
    /// seeded against lone arrivals (90th percentile), entry error against
    /// contributions. Writes summary.md/json, CSVs and plots.
    Fleet(FleetArgs),
}

#[derive(Debug, Args)]
struct FleetArgs {
    /// Fleet sizes, comma-separated (2 to 16 each).
    #[arg(long, value_delimiter = ',', default_value = "2,4,8")]
    robots: Vec<usize>,
    /// Seeds per fleet size; each runs with the registry and alone.
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Laps of the course (east and back) per robot.
    #[arg(long, default_value_t = 1)]
    laps: usize,
    /// Sim second at which turf gets wet (friction 0.45 -> 0.12).
    #[arg(long, default_value_t = 40.0)]
    change_at: f64,
    /// Payload (kg) on robot-2, in fleets of four or more.
    #[arg(long, default_value_t = 25.0)]
    payload: f64,
    /// An estimator option for every run (repeatable), e.g.
    /// `--estimator-arg=--report-block=30`.
    #[arg(long = "estimator-arg", value_name = "ARG", allow_hyphen_values = true)]
    estimator_args: Vec<String>,
    #[arg(long, default_value = "runs/eval-fleet")]
    out: PathBuf,
    #[command(flatten)]
    sim: SimArgs,
}

#[derive(Debug, Args)]
struct SimArgs {
    /// Python interpreter with grip-sim installed (`pip install ./simulator`);
    /// default: $GRIP_PYTHON, else python3.
    #[arg(long, value_name = "PATH")]
    python: Option<PathBuf>,
    /// Sim seconds before a run is cut off (counted as not finished).
    #[arg(long, default_value_t = 120.0)]
    max_time: f64,
    /// MPPI samples per planner iteration.
    #[arg(long, default_value_t = 256)]
    samples: usize,
    /// Threads the planner's rollouts run on (1 or 2).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    rollout_threads: u8,
    /// The planner rolls out with the inference-only fast tanh (its `--fast-tanh`).
    #[arg(long)]
    fast_tanh: bool,
    /// Function-encoder checkpoint (FE-RLS).
    #[arg(long, default_value = "models/sim-fe")]
    fe: PathBuf,
    /// The plant is a ROS 2 robot instead of speaking grip's JSON: rmw_zenoh
    /// keys of Jazzy (TwistStamped commands) or Humble (hash-less keys, Twist),
    /// or zenoh-bridge-ros2dds keys. Ingest and the planner then reach it
    /// through a robots file written into the run's folder (docs/ros2.md).
    #[arg(long, value_enum, value_name = "KEYS")]
    ros2: Option<crate::closed_loop::RosKeys>,
}

#[derive(Debug, Args)]
struct ClosedLoopArgs {
    #[arg(long, default_value = "simulator/scenarios/obstacle-course.json")]
    scenario: PathBuf,
    /// Models behind the planner, comma-separated: fe-rls, node, maml;
    /// `fe-rls+cvar`, `fe-rls+expected` and `fe-rls+speed-scaling` plan
    /// over the coefficients' uncertainty (the planner's --uncertainty).
    #[arg(long, value_delimiter = ',', default_value = "fe-rls,node,maml")]
    models: Vec<String>,
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// A planner option for every run (repeatable), e.g.
    /// `--planner-arg=--covariance-scale=4`.
    #[arg(long = "planner-arg", value_name = "ARG", allow_hyphen_values = true)]
    planner_args: Vec<String>,
    /// An estimator option for every run (repeatable), e.g.
    /// `--estimator-arg=--reset-covariance-on-terrain-change`.
    #[arg(long = "estimator-arg", value_name = "ARG", allow_hyphen_values = true)]
    estimator_args: Vec<String>,
    /// A run left the course when the robot got farther than this (m) from
    /// the waypoint polyline.
    #[arg(long, value_name = "METRES", default_value_t = 1.5)]
    departure: f64,
    /// Static neural ODE checkpoint.
    #[arg(long, default_value = "models/sim-node")]
    node: PathBuf,
    /// Meta-trained MAML checkpoint (adapted online by the adapter).
    #[arg(long, default_value = "models/sim-maml")]
    maml: PathBuf,
    #[arg(long, default_value = "runs/closed-loop")]
    out: PathBuf,
    #[command(flatten)]
    sim: SimArgs,
}

#[derive(Debug, Args)]
struct SeedingArgs {
    #[arg(long, default_value = "simulator/scenarios/fleet-ice.json")]
    scenario: PathBuf,
    /// The robot that reaches the terrain second.
    #[arg(long, default_value = "robot-b")]
    robot: String,
    #[arg(long, default_value = "ice")]
    terrain: String,
    #[arg(long, default_value_t = 10)]
    runs: usize,
    #[arg(long, default_value = "runs/seeding")]
    out: PathBuf,
    #[command(flatten)]
    sim: SimArgs,
}

#[derive(Debug, Args)]
struct OnlineArgs {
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

impl OnlineArgs {
    fn config(&self) -> crate::online::OnlineConfig {
        crate::online::OnlineConfig {
            forgetting: self.forgetting,
            gate_probability: (self.gate > 0.0).then_some(self.gate),
            noise_scale: self.noise_scale,
            maml_buffer: self.maml_buffer,
        }
    }
}

#[derive(Debug, Args)]
struct StreamArgs {
    /// Datasets to stream: the ones the models were trained on (their
    /// held-out blocks), or with --whole any recording.
    #[arg(long, required = true, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Folder written by `grip train --data` (split.json, seed-<s>/).
    #[arg(long, default_value = "runs/logs/models")]
    models: PathBuf,
    #[arg(long, default_value = "runs/logs/stream")]
    out: PathBuf,
    /// Stream whole files in time order (terrain switches marked) instead
    /// of the held-out blocks: any recording, seen in training or not.
    #[arg(long)]
    whole: bool,
    /// Window (s) over which "within FACTOR of the oracle" is judged.
    #[arg(long, default_value_t = 2.0)]
    window: f64,
    /// "Reached the oracle" means a mean error within this factor of the oracle's.
    #[arg(long, default_value_t = 1.5)]
    factor: f64,
    #[command(flatten)]
    online: OnlineArgs,
}

#[derive(Debug, Args)]
struct KstepArgs {
    /// Datasets: the ones the models were trained on (their held-out
    /// blocks), or with --whole any recording.
    #[arg(long, required = true, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Whole files, streamed in time order, with each terrain's starts
    /// drawn over the file (each window inside one run of its terrain):
    /// any recording, seen in training or not.
    #[arg(long)]
    whole: bool,
    #[arg(long, default_value = "runs/logs/models")]
    models: PathBuf,
    #[arg(long, default_value = "runs/logs/kstep")]
    out: PathBuf,
    /// Random start times per terrain.
    #[arg(long, default_value_t = 30)]
    starts: usize,
    /// Steps integrated ahead from each start.
    #[arg(long, default_value_t = 15)]
    horizon: usize,
    /// Starts lie at least this far (s) into the block.
    #[arg(long, default_value_t = 5.0)]
    warmup: f64,
    /// Seed of the start times.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Roll out with the planner's inference-only fast tanh (`--fast-tanh`)
    /// instead of the training's, to measure what it costs in accuracy.
    #[arg(long)]
    fast_tanh: bool,
    #[command(flatten)]
    online: OnlineArgs,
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
    #[command(flatten)]
    online: OnlineArgs,
}

/// Parses, runs, prints an error once; exit code 1 on failure.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    // SAFETY: nothing has started a thread yet (parsing starts none).
    unsafe { grip_train::tune_process(cli.command.widest_trained_layer()) };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // The cause chain on one line, as the services print it; `{:?}`
            // would add a stack trace wherever RUST_BACKTRACE is set.
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

impl Command {
    /// The widest hidden layer the command trains, 0 if it trains none: it
    /// decides how many threads candle's products use.
    fn widest_trained_layer(&self) -> usize {
        match self {
            Command::Eval(Eval::Vdp(a)) if a.models.is_none() => eval_vdp::sizes(a.quick, 0).0.hidden.into_iter().max().unwrap_or(0),
            Command::Train(TrainArgs { command: Some(Train::Skid(a)), .. }) => a.width,
            Command::Train(TrainArgs { command: None, data }) => data.width,
            _ => 0,
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(TrainArgs { command: Some(Train::Skid(a)), .. }) => train_skid_cli(a),
        Command::Train(TrainArgs { command: None, data }) => train_data_cli(data),
        Command::Data(c) => crate::dataset::run(c),
        Command::Eval(Eval::Stream(a)) => eval_stream_cli(a),
        Command::Eval(Eval::Kstep(a)) => eval_kstep_cli(a),
        Command::Eval(Eval::ClosedLoop(a)) => {
            let planners = a.models.iter().map(|m| crate::eval_closed_loop::PlannerVariant::parse(m)).collect::<Result<Vec<_>>>()?;
            if !(a.departure.is_finite() && a.departure > 0.0) {
                anyhow::bail!("--departure: {} must be finite and > 0", a.departure);
            }
            let s = a.sim;
            crate::eval_closed_loop::closed_loop(&crate::eval_closed_loop::ClosedLoopOptions {
                scenario: a.scenario,
                planners,
                planner_args: a.planner_args,
                estimator_args: a.estimator_args,
                departure: a.departure,
                runs: a.runs,
                fe: s.fe.clone(),
                node: a.node,
                maml: a.maml,
                sim: sim(&s)?,
                out: a.out,
            })
        }
        Command::Eval(Eval::Seeding(a)) => {
            let s = a.sim;
            crate::eval_closed_loop::seeding(&crate::eval_closed_loop::SeedingOptions {
                scenario: a.scenario,
                robot: a.robot,
                terrain: a.terrain,
                runs: a.runs,
                fe: s.fe.clone(),
                sim: sim(&s)?,
                out: a.out,
            })
        }
        Command::Eval(Eval::Fleet(a)) => {
            let s = a.sim;
            crate::eval_fleet::fleet(&crate::eval_fleet::FleetOptions {
                robots: a.robots,
                runs: a.runs,
                laps: a.laps,
                change_at: a.change_at,
                payload: a.payload,
                fe: s.fe.clone(),
                sim: sim(&s)?,
                estimator_args: a.estimator_args,
                out: a.out,
            })
        }
        Command::Fleet(c) => crate::fleet::run(c),
        Command::Query(a) => crate::operator::query(a),
        Command::Watch(a) => crate::operator::watch(a),
        Command::Registry(c) => crate::operator::registry(c),
        Command::Goal(a) => crate::operator::goal(a),
        Command::View(a) => crate::view::run(a),
        Command::Deploy(Deploy::Render(a)) => crate::deploy::run(a),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut <Cli as clap::CommandFactory>::command(), "grip", &mut std::io::stdout());
            Ok(())
        }
        Command::Deploy(Deploy::Certs { robots }) => {
            println!("{}", crate::deploy::certificate_names(robots)?.join(" "));
            Ok(())
        }
        Command::Eval(Eval::Vdp(a)) => {
            let mut opts = VdpOptions::new(a.quick, a.out);
            opts.seeds = a.seeds;
            opts.first_seed = a.first_seed;
            opts.models = a.models;
            opts.mus = a.mus;
            opts.segment_steps = a.segment_steps;
            let online = a.online.config();
            opts.forgetting = online.forgetting;
            opts.maml_buffer = online.maml_buffer;
            opts.steps = a.steps;
            opts.gate_probability = online.gate_probability;
            opts.noise_scale = online.noise_scale;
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

fn train_data_cli(a: DataTrainArgs) -> Result<()> {
    let opts = crate::train_data::DataTrainOptions {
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
    let mut stages = Stages::default();
    let sets = crate::train_data::train(&opts, &mut |seed, p| {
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

fn spinner(prefix: &str) -> ProgressBar {
    let b = ProgressBar::new_spinner().with_prefix(prefix.to_owned());
    b.set_style(
        ProgressStyle::with_template("{prefix:>8} {spinner} {msg} ({elapsed})").unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    b.enable_steady_tick(std::time::Duration::from_millis(200));
    b
}

fn seconds(v: Option<f64>) -> String {
    v.map_or("never".into(), |s| format!("{s:.1} s"))
}

fn eval_stream_cli(a: StreamArgs) -> Result<()> {
    let opts = crate::eval_stream::LogEvalOptions {
        models: a.models,
        data: a.data,
        out: a.out,
        whole: a.whole,
        online: a.online.config(),
        window_seconds: a.window,
        factor: a.factor,
    };
    let bar = spinner("stream");
    let summary = crate::eval_stream::run(&opts, &mut |m| bar.set_message(m.to_owned()))?;
    bar.finish_and_clear();
    print!("{}", stream_table(&summary.table, opts.whole));
    println!(
        "(MSE: mean one-step squared error; alpha = 0: the average function alone; medians over {} seed(s))",
        summary.table.first().map_or(0, |r| r.seeds)
    );
    println!("wrote {}/summary.json, errors.csv and one PNG per stream", opts.out.display());
    Ok(())
}

/// `eval stream`'s table: in whole-file mode one row per terrain run, with
/// the second it starts at.
fn stream_table(rows: &[crate::eval_stream::TableRow], whole: bool) -> String {
    let mut header = vec!["stream", "terrain"];
    if whole {
        header.push("from (s)");
    }
    header.extend(["seconds", "FE-RLS", "oracle", "NODE", "MAML", "alpha = 0", "FE to 1.5x", "FE/NODE", "MAML to 1.5x"]);
    let cells = rows
        .iter()
        .map(|r| {
            let mut c = vec![r.file.clone(), r.terrain.clone().unwrap_or_else(|| "-".into())];
            if whole {
                c.push(format!("{:.1}", r.starts_at));
            }
            c.push(format!("{:.1}", r.seconds));
            c.extend(r.mse.values().chain([&r.mse_alpha_zero]).map(|m| format!("{m:.3e}")));
            c.extend([seconds(r.fe_rls_seconds_to_oracle), format!("{:.3}", r.fe_rls_over_node), seconds(r.maml_seconds_to_oracle)]);
            c
        })
        .collect();
    text_table(&header, cells)
}

/// Columns padded to their widest cell, the first left-aligned and the
/// rest right-aligned; a row with a different number of cells than the
/// header is a bug in the caller.
fn text_table(header: &[&str], rows: Vec<Vec<String>>) -> String {
    let lines: Vec<Vec<String>> = std::iter::once(header.iter().map(|h| h.to_string()).collect()).chain(rows).collect();
    debug_assert!(lines.iter().all(|l| l.len() == header.len()), "a row of the table has more or fewer cells than its header");
    let widths: Vec<usize> =
        (0..header.len()).map(|c| lines.iter().filter_map(|l| l.get(c)).map(|s| s.chars().count()).max().unwrap_or(0)).collect();
    let mut out = String::new();
    for line in &lines {
        let cells: Vec<String> =
            line.iter().zip(&widths).enumerate().map(|(c, (v, w))| if c == 0 { format!("{v:<w$}") } else { format!("{v:>w$}") }).collect();
        out.push_str(cells.join("  ").trim_end());
        out.push('\n');
    }
    out
}

fn eval_kstep_cli(a: KstepArgs) -> Result<()> {
    let opts = crate::eval_kstep::KstepOptions {
        models: a.models,
        data: a.data,
        out: a.out,
        starts: a.starts,
        horizon: a.horizon,
        warmup_seconds: a.warmup,
        seed: a.seed,
        online: a.online.config(),
        fast_tanh: a.fast_tanh,
        whole: a.whole,
    };
    let bar = spinner("kstep");
    let summary = crate::eval_kstep::run(&opts, &mut |m| bar.set_message(m.to_owned()))?;
    bar.finish_and_clear();
    println!("{}-step accumulated MSE, median [10th, 90th percentile] over starts and seeds", opts.horizon);
    let cell = |v: [f64; 3]| format!("{:.2e} [{:.1e}, {:.1e}]", v[1], v[0], v[2]);
    let rows = summary.table.iter().map(|r| std::iter::once(r.function.clone()).chain(r.accumulated.map(cell)).collect()).collect();
    print!("{}", text_table(&["terrain", "FE-RLS", "oracle", "NODE", "MAML"], rows));
    println!("wrote {}/summary.json, kstep.csv, kstep.png", opts.out.display());
    Ok(())
}

/// One progress bar per stage of a long run (seed x model, stream), each
/// finished when the next begins.
#[derive(Default)]
struct Stages {
    bars: MultiProgress,
    current: Option<(String, ProgressBar)>,
}

impl Stages {
    /// The bar of stage `label`, started (and the previous one finished) on its first call.
    fn bar(&mut self, label: String, total: usize) -> ProgressBar {
        match &self.current {
            Some((l, b)) if *l == label => b.clone(),
            _ => {
                self.finish();
                let b = self.bars.add(ProgressBar::new(total as u64).with_style(bar_style()).with_prefix(label.clone()));
                self.current = Some((label, b.clone()));
                b
            }
        }
    }

    fn finish(&mut self) {
        if let Some((_, b)) = self.current.take() {
            b.finish();
        }
    }
}

/// The settings every closed-loop run of an evaluation shares.
fn sim(s: &SimArgs) -> Result<crate::closed_loop::SimSettings> {
    check_max_time(s.max_time)?;
    Ok(crate::closed_loop::SimSettings {
        python: crate::closed_loop::python(s.python.as_deref()),
        max_time: s.max_time,
        samples: s.samples,
        rollout_threads: s.rollout_threads,
        fast_tanh: s.fast_tanh,
        ros2: s.ros2,
    })
}

fn check_max_time(t: f64) -> Result<()> {
    if !(t > 0.0 && t <= 3600.0) {
        anyhow::bail!("--max-time {t}: must be in (0, 3600] sim seconds");
    }
    Ok(())
}

/// A bar over `total` items of `unit`, with the current item as its message.
pub(crate) fn progress(total: u64, unit: &str) -> ProgressBar {
    ProgressBar::new(total).with_style(bar_style()).with_prefix(unit.to_owned())
}

pub(crate) fn bar_style() -> ProgressStyle {
    ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} {msg} (eta {eta})")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

fn eval_vdp_cli(opts: &VdpOptions) -> Result<()> {
    let mut stages = Stages::default();
    let results = eval_vdp::run(opts, &mut |event| match event {
        Event::Training { seed, progress } => {
            let b = stages.bar(format!("seed {seed} {}", progress.model), progress.total);
            b.set_position(progress.step as u64);
            if progress.step % 10 == 0 || progress.validation.is_some() {
                let val = progress.validation.map(|v| format!(" val {v:.2e}")).unwrap_or_default();
                b.set_message(format!("loss {:.2e}{val}", progress.loss));
            }
        }
        Event::Streaming { seed, step, total } => {
            stages.bar(format!("seed {seed} stream"), total).set_position(step as u64);
        }
    })?;
    stages.finish();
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_commands_name_their_widest_layer_and_others_none() {
        // A command line that does not parse reads as usize::MAX, which no assertion expects.
        let widest = |args: &[&str]| Cli::try_parse_from(args).map_or(usize::MAX, |c| c.command.widest_trained_layer());
        assert_eq!(widest(&["grip", "eval", "vdp", "--quick"]), 32);
        assert_eq!(widest(&["grip", "eval", "vdp"]), 128);
        assert_eq!(widest(&["grip", "eval", "vdp", "--models", "m"]), 0, "loading models trains nothing");
        assert_eq!(widest(&["grip", "train", "--data", "a.mcap", "--width", "256"]), 256);
        assert_eq!(widest(&["grip", "registry", "list"]), 0);
        assert_eq!(grip_train::matmul_threads(32), 1);
    }

    fn row(terrain: Option<&str>, reach: Option<f64>) -> crate::eval_stream::TableRow {
        crate::eval_stream::TableRow {
            file: "ice-log".into(),
            terrain: terrain.map(str::to_owned),
            starts_at: 12.5,
            seconds: 30.0,
            mse: crate::online::PerMethod([1e-3, 5e-4, 2e-3, 3e-3]),
            mse_alpha_zero: 4e-3,
            fe_rls_seconds_to_oracle: reach,
            maml_seconds_to_oracle: None,
            fe_rls_over_node: 0.5,
            seeds: 3,
        }
    }

    #[test]
    fn the_stream_table_labels_every_column() {
        for whole in [false, true] {
            let text = stream_table(&[row(Some("ice"), Some(0.0)), row(None, Some(1.25))], whole);
            let lines: Vec<&str> = text.lines().collect();
            assert_eq!(lines.len(), 3, "{text}");
            // Columns are separated by two spaces; cells hold at most one.
            let columns = |line: &str| line.split("  ").filter(|c| !c.trim().is_empty()).count();
            assert_eq!(columns(lines[0]), if whole { 12 } else { 11 }, "{text}");
            for line in &lines[1..] {
                assert_eq!(columns(line), columns(lines[0]), "{text}");
            }
            assert!(lines[0].contains("alpha = 0") && lines[1].contains("4.000e-3"), "{text}");
            assert_eq!(lines[1].contains("12.5"), whole, "{text}");
            assert!(lines[1].contains("0.0 s") && !text.contains("-0.0"), "{text}");
            assert!(lines[2].contains(" - ") && lines[2].contains("never"), "{text}");
        }
    }

    #[test]
    fn a_text_table_pads_each_column_to_its_widest_cell() {
        let text = text_table(&["name", "value"], vec![vec!["a".into(), "1".into()], vec!["longer".into(), "12345678".into()]]);
        assert_eq!(text, "name       value\na              1\nlonger  12345678\n");
    }
}
