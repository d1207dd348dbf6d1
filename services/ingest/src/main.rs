//! The ingest service as its own process; the service is the library,
//! `grip_ingest`.

fn main() -> std::process::ExitCode {
    grip_runtime::process_main(
        "grip-ingest",
        "grip ingest service: one process of the fleet, talking over Zenoh.",
        |common, opts: grip_ingest::IngestOptions| grip_runtime::service_main("ingest", common, |ctx| grip_ingest::run(ctx, opts)),
    )
}
