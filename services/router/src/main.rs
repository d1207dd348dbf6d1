//! The fleet's Zenoh router as its own process; the router is the library,
//! `grip_router`.

fn main() -> std::process::ExitCode {
    grip_runtime::process_main(
        "grip-router",
        "grip router: Zenoh in router mode (TLS, access control from --zenoh-config) with health and an optional read-only HTTP gateway.",
        grip_router::run_process,
    )
}
