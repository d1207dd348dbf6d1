//! The estimator service as its own process; the service is the library,
//! `grip_estimator`.

fn main() -> std::process::ExitCode {
    grip_runtime::process_main(
        "grip-estimator",
        "grip estimator service: one process of the fleet, talking over Zenoh.",
        |common, opts: grip_estimator::EstimatorOptions| {
            grip_runtime::service_main("estimator", common, |ctx| grip_estimator::run(ctx, opts))
        },
    )
}
