//! The registry service as its own process (see `grip_registry`).

use clap::Parser;

/// grip registry service: one process of the fleet, talking over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "grip-registry", version)]
struct Args {
    #[command(flatten)]
    common: grip_node::CommonArgs,
    #[command(flatten)]
    opts: grip_registry::RegistryOptions,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match grip_node::service_main("registry", args.common, |ctx| grip_registry::run(ctx, args.opts)).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
