//! `grip eval`: each evaluation's arguments, its progress display and its
//! tables. The evaluations themselves are grip_eval's (Van der Pol, the
//! log streams, k-step) and [`crate::closed_loop`]'s (the runs over Zenoh).
//!
//! One file: the six subcommands' arguments share `OnlineArgs` (the
//! online methods' settings) and `SimArgs` (the closed loop's), and what
//! each prints is a few lines over grip_eval's results; about 45 of the
//! lines are tests of the tables.

use crate::cli::{spinner, text_table, Stages};
use crate::closed_loop::{evaluation, fleet_evaluation, seeding};
use anyhow::Result;
use clap::{Args, Subcommand};
use grip_eval::vdp::{self, report, Event, VdpOptions, METHODS};
use std::path::PathBuf;

/// `grip eval`: one subcommand per evaluation.
#[derive(Debug, Subcommand)]
pub(crate) enum Eval {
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

/// `grip eval fleet`'s arguments.
#[derive(Debug, Args)]
pub(crate) struct FleetArgs {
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

/// `grip eval closed-loop`'s arguments.
#[derive(Debug, Args)]
pub(crate) struct ClosedLoopArgs {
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

/// `grip eval seeding`'s arguments.
#[derive(Debug, Args)]
pub(crate) struct SeedingArgs {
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
    fn config(&self) -> grip_eval::online::OnlineConfig {
        grip_eval::online::OnlineConfig {
            forgetting: self.forgetting,
            gate_probability: (self.gate > 0.0).then_some(self.gate),
            noise_scale: self.noise_scale,
            maml_buffer: self.maml_buffer,
        }
    }
}

/// `grip eval stream`'s arguments.
#[derive(Debug, Args)]
pub(crate) struct StreamArgs {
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

/// `grip eval kstep`'s arguments.
#[derive(Debug, Args)]
pub(crate) struct KstepArgs {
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

/// `grip eval vdp`'s arguments.
#[derive(Debug, Args)]
pub(crate) struct VdpArgs {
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

impl Eval {
    /// The widest hidden layer this evaluation trains, 0 if it trains none.
    pub(crate) fn widest_trained_layer(&self) -> usize {
        match self {
            Eval::Vdp(a) if a.models.is_none() => vdp::sizes(a.quick, 0).0.hidden.into_iter().max().unwrap_or(0),
            _ => 0,
        }
    }
}

/// Runs the evaluation, prints its table and where its files went.
pub(crate) fn run(e: Eval) -> Result<()> {
    match e {
        Eval::Stream(a) => stream(a),
        Eval::Kstep(a) => kstep(a),
        Eval::ClosedLoop(a) => {
            let planners = a.models.iter().map(|m| evaluation::PlannerVariant::parse(m)).collect::<Result<Vec<_>>>()?;
            if !(a.departure.is_finite() && a.departure > 0.0) {
                anyhow::bail!("--departure: {} must be finite and > 0", a.departure);
            }
            let s = a.sim;
            evaluation::closed_loop(&evaluation::ClosedLoopOptions {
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
        Eval::Seeding(a) => {
            let s = a.sim;
            seeding::seeding(&seeding::SeedingOptions {
                scenario: a.scenario,
                robot: a.robot,
                terrain: a.terrain,
                runs: a.runs,
                fe: s.fe.clone(),
                sim: sim(&s)?,
                out: a.out,
            })
        }
        Eval::Fleet(a) => {
            let s = a.sim;
            fleet_evaluation::fleet(&fleet_evaluation::FleetOptions {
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
        Eval::Vdp(a) => {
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
            van_der_pol(&opts)
        }
    }
}

fn seconds(v: Option<f64>) -> String {
    v.map_or("never".into(), |s| format!("{s:.1} s"))
}

fn stream(a: StreamArgs) -> Result<()> {
    let opts = grip_eval::stream::LogEvalOptions {
        models: a.models,
        data: a.data,
        out: a.out,
        whole: a.whole,
        online: a.online.config(),
        window_seconds: a.window,
        factor: a.factor,
    };
    let bar = spinner("stream");
    let summary = grip_eval::stream::run(&opts, &mut |m| bar.set_message(m.to_owned()))?;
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
fn stream_table(rows: &[grip_eval::stream::TableRow], whole: bool) -> String {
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

fn kstep(a: KstepArgs) -> Result<()> {
    let opts = grip_eval::kstep::KstepOptions {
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
    let summary = grip_eval::kstep::run(&opts, &mut |m| bar.set_message(m.to_owned()))?;
    bar.finish_and_clear();
    println!("{}-step accumulated MSE, median [10th, 90th percentile] over starts and seeds", opts.horizon);
    let cell = |v: [f64; 3]| format!("{:.2e} [{:.1e}, {:.1e}]", v[1], v[0], v[2]);
    let rows = summary.table.iter().map(|r| std::iter::once(r.function.clone()).chain(r.accumulated.map(cell)).collect()).collect();
    print!("{}", text_table(&["terrain", "FE-RLS", "oracle", "NODE", "MAML"], rows));
    println!("wrote {}/summary.json, kstep.csv, kstep.png", opts.out.display());
    Ok(())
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

fn van_der_pol(opts: &VdpOptions) -> Result<()> {
    let mut stages = Stages::default();
    let results = vdp::run(opts, &mut |event| match event {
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

    fn row(terrain: Option<&str>, reach: Option<f64>) -> grip_eval::stream::TableRow {
        grip_eval::stream::TableRow {
            file: "ice-log".into(),
            terrain: terrain.map(str::to_owned),
            starts_at: 12.5,
            seconds: 30.0,
            mse: grip_eval::online::PerMethod([1e-3, 5e-4, 2e-3, 3e-3]),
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
}
