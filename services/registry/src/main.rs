//! The registry service as its own process; the service is the library,
//! `grip_registry`.

fn main() -> std::process::ExitCode {
    grip_runtime::process_main(
        "grip-registry",
        "grip registry service: one process of the fleet, talking over Zenoh.",
        |common, opts: grip_registry::RegistryOptions| grip_runtime::service_main("registry", common, |ctx| grip_registry::run(ctx, opts)),
    )
}
