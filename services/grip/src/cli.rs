//! The top of the command line: the subcommands, each a module that owns its
//! arguments and its output ([`crate::train`], [`crate::eval`],
//! [`crate::dataset`], [`crate::fleet`], [`crate::operator`], [`crate::view`],
//! [`crate::deploy`]), the progress bars and tables they share, and the
//! top-level error print.

use anyhow::Result;
use clap::{Parser, Subcommand};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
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
    Eval(crate::eval::Eval),
    /// Train a model: `grip train --data a.mcap b.mcap ...` (robot logs,
    /// one function per terrain), or `grip train skid` (the analytic plant).
    Train(crate::train::TrainArgs),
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
            Command::Eval(e) => e.widest_trained_layer(),
            Command::Train(a) => a.widest_trained_layer(),
            _ => 0,
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(a) => crate::train::run(a),
        Command::Eval(e) => crate::eval::run(e),
        Command::Data(c) => crate::dataset::run(c),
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
    }
}

/// A spinner for work of unknown length, with the current step as its message.
pub(crate) fn spinner(prefix: &str) -> ProgressBar {
    let b = ProgressBar::new_spinner().with_prefix(prefix.to_owned());
    b.set_style(
        ProgressStyle::with_template("{prefix:>8} {spinner} {msg} ({elapsed})").unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    b.enable_steady_tick(std::time::Duration::from_millis(200));
    b
}

/// Columns padded to their widest cell, the first left-aligned and the
/// rest right-aligned; a row with a different number of cells than the
/// header is a bug in the caller.
pub(crate) fn text_table(header: &[&str], rows: Vec<Vec<String>>) -> String {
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

/// One progress bar per stage of a long run (seed x model, stream), each
/// finished when the next begins.
#[derive(Default)]
pub(crate) struct Stages {
    bars: MultiProgress,
    current: Option<(String, ProgressBar)>,
}

impl Stages {
    /// The bar of stage `label`, started (and the previous one finished) on its first call.
    pub(crate) fn bar(&mut self, label: String, total: usize) -> ProgressBar {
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

    pub(crate) fn finish(&mut self) {
        if let Some((_, b)) = self.current.take() {
            b.finish();
        }
    }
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

    #[test]
    fn a_text_table_pads_each_column_to_its_widest_cell() {
        let text = text_table(&["name", "value"], vec![vec!["a".into(), "1".into()], vec!["longer".into(), "12345678".into()]]);
        assert_eq!(text, "name       value\na              1\nlonger  12345678\n");
    }
}
