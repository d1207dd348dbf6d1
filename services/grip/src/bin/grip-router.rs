//! The fleet's Zenoh router as its own process (see `grip_router`).

use clap::Parser;

/// grip router: Zenoh in router mode (TLS, access control from
/// --zenoh-config) with health and an optional read-only HTTP gateway.
#[derive(Debug, Parser)]
#[command(name = "grip-router", version)]
struct Args {
    #[command(flatten)]
    common: grip_node::CommonArgs,
    #[command(flatten)]
    opts: grip_router::RouterOptions,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match grip_router::run_process(args.common, args.opts).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
