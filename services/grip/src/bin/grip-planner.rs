//! The planner service as its own process (see `grip_planner`).

use clap::Parser;

/// grip planner service: one process of the fleet, talking over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "grip-planner", version)]
struct Args {
    #[command(flatten)]
    common: grip_node::CommonArgs,
    #[command(flatten)]
    opts: grip_planner::PlannerOptions,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match grip_node::service_main("planner", args.common, |ctx| grip_planner::run(ctx, args.opts)).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
