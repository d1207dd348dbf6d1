//! The planner service as its own process; the service is the library,
//! `grip_planner`.

fn main() -> std::process::ExitCode {
    grip_runtime::process_main(
        "grip-planner",
        "grip planner service: one process of the fleet, talking over Zenoh.",
        |common, opts: grip_planner::PlannerOptions| grip_runtime::service_main("planner", common, |ctx| grip_planner::run(ctx, opts)),
    )
}
