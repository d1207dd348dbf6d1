//! The ingest service as its own process (see `grip_ingest`).

use clap::Parser;

/// grip ingest service: one process of the fleet, talking over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "grip-ingest", version)]
struct Args {
    #[command(flatten)]
    common: grip_node::CommonArgs,
    #[command(flatten)]
    opts: grip_ingest::IngestOptions,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match grip_node::service_main("ingest", args.common, |ctx| grip_ingest::run(ctx, args.opts)).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
