//! The adapter service (the MAML baseline) as its own process (see `grip_adapter`).

use clap::Parser;

/// grip adapter service: online MAML for the planner, talking over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "grip-adapter", version)]
struct Args {
    #[command(flatten)]
    common: grip_node::CommonArgs,
    #[command(flatten)]
    opts: grip_adapter::AdapterOptions,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match grip_node::service_main("adapter", args.common, |ctx| grip_adapter::run(ctx, args.opts)).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
