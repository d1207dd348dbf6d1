//! A router whose routing graph broke exits, so that its supervisor starts
//! it afresh. Zenoh 1.10's router-mode link-state routing can lose a node
//! when several routers connect at once (seen twice in CI: an on-board
//! router at start, and the fleet router restarting with three robots
//! reconnecting). It logs `Network graph doesn't contain destination node`
//! at ERROR and from then on routes nothing to that node: the robot behind
//! it never plans or contributes again, with no process dead
//! (docs/reliability.md). Restarting the router rebuilds the graph; the
//! router keeps no state, and compose restarts it on failure.

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::filter::LevelFilter;
use tracing_subscriber::layer::{Context, SubscriberExt};
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

/// What Zenoh logs when its routing graph lost a node it routes to.
const BROKEN_GRAPH: &str = "Network graph doesn't contain destination node";

/// The exit status of a router that stopped for a broken graph (EX_TEMPFAIL).
pub const BROKEN_GRAPH_EXIT: i32 = 75;

/// Whether an event says the routing graph is broken.
fn is_broken_graph(level: &Level, target: &str, message: &str) -> bool {
    *level == Level::ERROR && target.starts_with("zenoh::net::routing") && message.contains(BROKEN_GRAPH)
}

#[derive(Default)]
struct Message(String);

impl Visit for Message {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }

    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0.push_str(&format!("{value:?}"));
        }
    }
}

struct BrokenGraphExit;

impl<S: Subscriber> Layer<S> for BrokenGraphExit {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        if *meta.level() != Level::ERROR {
            return;
        }
        let mut message = Message::default();
        event.record(&mut message);
        if is_broken_graph(meta.level(), meta.target(), &message.0) {
            eprintln!("grip-router: the routing graph lost a node ({}); exiting to be restarted", message.0);
            std::process::exit(BROKEN_GRAPH_EXIT);
        }
    }
}

/// The services' log format and filter (`grip_node::init_tracing`), plus
/// the broken-graph exit, which sees Zenoh's errors whatever RUST_LOG says.
pub fn init_tracing() {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let log = tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_filter(filter);
    // Its own filter: errors only, so Zenoh's trace and debug callsites stay off.
    let exit = BrokenGraphExit.with_filter(LevelFilter::ERROR);
    let _ = tracing_subscriber::registry().with(log).with(exit).try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_zenohs_broken_graph_error_stops_the_router() {
        let target = "zenoh::net::routing::hat::router::token";
        let message = "Network graph doesn't contain destination node node_id=2";
        assert!(is_broken_graph(&Level::ERROR, target, message));
        assert!(!is_broken_graph(&Level::WARN, target, message));
        assert!(!is_broken_graph(&Level::ERROR, "grip_router", message));
        assert!(!is_broken_graph(&Level::ERROR, target, "Queryable undeclaration in router region with no info"));
    }
}
