//! The adapter service as its own process; the service is the library,
//! `grip_adapter`.

fn main() -> std::process::ExitCode {
    grip_runtime::process_main(
        "grip-adapter",
        "grip adapter service: online MAML for the planner, talking over Zenoh.",
        |common, opts: grip_adapter::AdapterOptions| grip_runtime::service_main("adapter", common, |ctx| grip_adapter::run(ctx, opts)),
    )
}
