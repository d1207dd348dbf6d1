//! What every grip service shares: a Zenoh session from configuration,
//! JSON publishing with the encoding set, validated decoding with counted
//! rejections, liveliness tokens, health queries, tracing and shutdown.

#![warn(missing_docs)]

pub mod counters;
pub mod hosting;
pub mod net;
pub mod options;
pub mod service;
pub mod wire;

pub use counters::{Counters, RejectLog};
pub use hosting::HostingArgs;
pub use net::{open_session, NetworkArgs, Role};
pub use service::{process_main, service_main, CommonArgs, ServiceContext};
pub use wire::{get_all, get_one, get_raw, health_answers, on_robot_messages, put_json, reply_json, serve_health, HealthSource};
pub use zenoh;

use std::time::{SystemTime, UNIX_EPOCH};

/// Seconds since the Unix epoch (stamps of registry records and health).
pub fn unix_now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The exit status of a process that ended on a panic (EX_SOFTWARE).
pub const PANIC_EXIT: i32 = 70;

/// Which panics [`exit_on_panic`] ends the process on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PanicExit {
    /// Every panic: a process with no panic isolation of its own (the router).
    Any,
    /// Panics raised inside Zenoh's crates. A service isolates its own
    /// per-robot loops (a planner loop's panic stops that robot only), but
    /// a panic in one of Zenoh's tasks leaves the session half-dead.
    InZenoh,
}

/// Makes a panic end the process with [`PANIC_EXIT`] after the usual
/// message. Tokio would otherwise end only the panicking task and leave a
/// process that looks alive and serves or routes nothing (seen: an
/// on-board router's liveliness routing, docs/reliability.md); its
/// supervisor (compose's restart policy, systemd) starts it afresh instead.
/// For service processes, not for `grip fleet up`, where one robot's task
/// failing should not end the others.
pub fn exit_on_panic(process: &'static str, which: PanicExit) {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        report(info);
        let file = info.location().map_or("", |l| l.file());
        if which == PanicExit::Any || raised_in_zenoh(file) {
            eprintln!("{process}: a thread panicked at {file}; exiting ({PANIC_EXIT}) to be restarted");
            std::process::exit(PANIC_EXIT);
        }
    }));
}

/// Whether a panic's source file is one of Zenoh's crates (`zenoh-1.10.2/`,
/// `zenoh-transport-1.10.2/`, ... in the cargo registry or a vendored tree).
fn raised_in_zenoh(file: &str) -> bool {
    file.split(['/', '\\']).any(|part| part.starts_with("zenoh") && part.contains('-') && part.ends_with(|c: char| c.is_ascii_digit()))
}

/// Logs to stderr; the level comes from `RUST_LOG` (default `info`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // Colours only on a terminal: docker logs, journald and files get plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).try_init();
}

/// Resolves on Ctrl-C or SIGTERM (what `docker stop` sends).
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    /// Set in the child the test below starts: it is the process that panics.
    const CHILD: &str = "GRIP_NODE_PANIC_CHILD";

    #[test]
    fn a_panic_in_a_spawned_task_ends_the_process() {
        if std::env::var_os(CHILD).is_some() {
            super::exit_on_panic("panic-test", super::PanicExit::Any);
            let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
            rt.block_on(async {
                let _ = tokio::spawn(async { panic!("a task's bug") }).await;
                // Tokio caught it: without the hook the process goes on.
                std::process::exit(0);
            });
            return;
        }
        let me = std::env::current_exe().unwrap();
        let out = std::process::Command::new(me)
            .args(["--exact", "tests::a_panic_in_a_spawned_task_ends_the_process", "--nocapture"])
            .env(CHILD, "1")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(super::PANIC_EXIT), "{stderr}");
        assert!(stderr.contains("a task's bug") && stderr.contains("panic-test: a thread panicked"), "{stderr}");
    }

    #[test]
    fn only_panics_raised_in_zenoh_are_zenohs() {
        let registry = "/root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f";
        assert!(super::raised_in_zenoh(&format!("{registry}/zenoh-1.10.2/src/net/routing/dispatcher/token.rs")));
        assert!(super::raised_in_zenoh(&format!("{registry}/zenoh-transport-1.10.2/src/unicast/mod.rs")));
        assert!(super::raised_in_zenoh("vendor\\zenoh-link-tls-1.10.2\\src\\lib.rs"));
        assert!(!super::raised_in_zenoh("services/planner/src/service.rs"));
        assert!(!super::raised_in_zenoh("crates/runtime/src/zenoh_keys.rs"));
        assert!(!super::raised_in_zenoh(&format!("{registry}/tokio-1.54.2/src/runtime/task/harness.rs")));
        assert!(!super::raised_in_zenoh(""));
    }
}
