//! The plant service as its own process; the service is the library,
//! `grip_plant`.

fn main() -> std::process::ExitCode {
    grip_runtime::process_main(
        "grip-plant",
        "grip plant service: one process of the fleet, talking over Zenoh.",
        |common, opts: grip_plant::PlantOptions| grip_runtime::service_main("plant", common, |ctx| grip_plant::run(ctx, opts)),
    )
}
