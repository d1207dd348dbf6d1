//! The plant service as its own process (see `grip_plant`).

use clap::Parser;

/// grip plant service: one process of the fleet, talking over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "grip-plant", version)]
struct Args {
    #[command(flatten)]
    common: grip_node::CommonArgs,
    #[command(flatten)]
    opts: grip_plant::PlantOptions,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match grip_node::service_main("plant", args.common, |ctx| grip_plant::run(ctx, args.opts)).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
