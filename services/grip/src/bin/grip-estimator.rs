//! The estimator service as its own process (see `grip_estimator`).

use clap::Parser;

/// grip estimator service: one process of the fleet, talking over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "grip-estimator", version)]
struct Args {
    #[command(flatten)]
    common: grip_node::CommonArgs,
    #[command(flatten)]
    opts: grip_estimator::EstimatorOptions,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match grip_node::service_main("estimator", args.common, |ctx| grip_estimator::run(ctx, args.opts)).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
