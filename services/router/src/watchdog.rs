//! A router whose routing broke exits, so that its supervisor starts it
//! afresh. Zenoh 1.10's router-mode link-state routing can lose a node
//! when several routers connect at once or a link comes back after a
//! partition (seen in CI and locally: an on-board router at start, the
//! fleet router restarting with three robots reconnecting, an on-board
//! router rejoining after 30 s cut off). From then on it routes nothing
//! to that node: the robot behind it never plans or contributes again,
//! with no process dead (docs/reliability.md). Restarting the router
//! rebuilds the graph; the router keeps no state, and compose restarts it
//! on failure.
//!
//! Two kinds of Zenoh error say so. `Network graph doesn't contain
//! destination node` stops the router at once (never seen to heal). The
//! errors of declarations and links the graph does not know (`Could not
//! find corresponding link in routers network`, `Queryable from unknown
//! router`, `zenoh::bug: Unknown source ZID`, ...) can come in a burst
//! while a link is re-established, so they stop it only when they go on:
//! still logged [`BROKEN_FOR`] after the first, with no quiet gap of
//! [`QUIET_RESETS`] between (after a rejoin, one router logged them 355
//! times over the next minute and never routed to the registry again).
//!
//! The errors can also stop while the graph stays broken (in CI: a burst
//! as an on-board router rejoined after 9 s cut off, another 40 s later,
//! and nothing routed in between). So an on-board router also asks its
//! uplink's health once a second ([`watch_uplink`]): unanswered
//! [`UPLINK_MISSES`] times in a row over an open link, it stops too.

use std::sync::Mutex;
use std::time::{Duration, Instant};
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::filter::LevelFilter;
use tracing_subscriber::layer::{Context, SubscriberExt};
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

/// What Zenoh logs when its routing graph lost a node it routes to.
const BROKEN_GRAPH: &str = "Network graph doesn't contain destination node";

/// What Zenoh logs of declarations and links its routing graph does not
/// know: a burst is a race while a link comes back, a stream is a graph
/// that lost a router.
const UNKNOWN_TO_GRAPH: [&str; 5] = [
    "Could not find corresponding link in routers network",
    "from unknown router",
    "Received router declaration with unknown routing context id",
    "Cannot find link",
    "Unknown source ZID",
];

/// How long errors of [`UNKNOWN_TO_GRAPH`] must go on before the router stops.
pub const BROKEN_FOR: Duration = Duration::from_secs(5);

/// A gap this long without them starts the count again.
pub const QUIET_RESETS: Duration = Duration::from_secs(10);

/// The exit status of a router that stopped for a broken graph (EX_TEMPFAIL).
pub const BROKEN_GRAPH_EXIT: i32 = 75;

/// Unanswered uplink health queries in a row (one a second) that stop
/// the router: more than Zenoh's link lease (10 s), so that a link cut
/// without a word (a partition) is closed, and no longer counts, first.
pub const UPLINK_MISSES: u32 = 15;

/// Counts the uplink's unanswered health queries while a link is open.
#[derive(Debug, Default)]
struct UplinkProbe {
    misses: u32,
}

impl UplinkProbe {
    /// One probe: whether a link to a router was open, whether the uplink
    /// answered; whether the routing to it is broken.
    fn record(&mut self, linked: bool, answered: bool) -> bool {
        if !linked || answered {
            self.misses = 0;
            return false;
        }
        self.misses += 1;
        self.misses >= UPLINK_MISSES
    }
}

/// Asks `key` (the uplink router's health) once a second for ever; exits
/// ([`BROKEN_GRAPH_EXIT`]) when it goes unanswered [`UPLINK_MISSES`] times
/// in a row while a link to a router is open.
pub async fn watch_uplink(session: zenoh::Session, key: String) {
    let mut probe = UplinkProbe::default();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        tick.tick().await;
        let linked = session.info().routers_zid().await.next().is_some();
        let answered = linked && grip_runtime::health_answers(&session, &key, Duration::from_millis(900)).await;
        if probe.record(linked, answered) {
            eprintln!(
                "grip-router: {key} went unanswered {UPLINK_MISSES} s in a row over an open link: the routing graph lost the uplink; exiting ({BROKEN_GRAPH_EXIT}) to be restarted"
            );
            std::process::exit(BROKEN_GRAPH_EXIT);
        }
    }
}

/// What one of Zenoh's errors says about the routing graph.
#[derive(Debug, PartialEq, Eq)]
enum Verdict {
    Fine,
    /// Broken for good: stop now.
    Broken,
    /// Broken if it goes on.
    Suspect,
}

fn verdict(level: &Level, target: &str, message: &str) -> Verdict {
    let zenohs = target.starts_with("zenoh::net") || target == "zenoh::bug";
    if *level != Level::ERROR || !zenohs {
        Verdict::Fine
    } else if message.contains(BROKEN_GRAPH) {
        Verdict::Broken
    } else if UNKNOWN_TO_GRAPH.iter().any(|m| message.contains(m)) {
        Verdict::Suspect
    } else {
        Verdict::Fine
    }
}

/// A run of suspect errors: when it began and when the last one came.
#[derive(Debug, Default)]
struct Streak {
    since: Option<(Instant, Instant)>,
}

impl Streak {
    /// Counts one suspect error at `now`; whether the graph is now broken.
    fn suspect(&mut self, now: Instant) -> bool {
        let first = match self.since {
            Some((first, last)) if now.saturating_duration_since(last) < QUIET_RESETS => first,
            _ => now,
        };
        self.since = Some((first, now));
        now.saturating_duration_since(first) >= BROKEN_FOR
    }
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

#[derive(Default)]
struct BrokenGraphExit {
    streak: Mutex<Streak>,
}

impl<S: Subscriber> Layer<S> for BrokenGraphExit {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        if *meta.level() != Level::ERROR {
            return;
        }
        let mut message = Message::default();
        event.record(&mut message);
        let broken = match verdict(meta.level(), meta.target(), &message.0) {
            Verdict::Fine => false,
            Verdict::Broken => true,
            Verdict::Suspect => self.streak.lock().unwrap_or_else(|p| p.into_inner()).suspect(Instant::now()),
        };
        if broken {
            eprintln!("grip-router: the routing graph lost a node ({}); exiting ({BROKEN_GRAPH_EXIT}) to be restarted", message.0);
            std::process::exit(BROKEN_GRAPH_EXIT);
        }
    }
}

/// The services' log format and filter (`grip_runtime::init_tracing`), plus
/// the broken-graph exit, which sees Zenoh's errors whatever RUST_LOG says.
pub fn init_tracing() {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let log = tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_ansi(ansi).with_filter(filter);
    // Its own filter: errors only, so Zenoh's trace and debug callsites stay off.
    let exit = BrokenGraphExit::default().with_filter(LevelFilter::ERROR);
    let _ = tracing_subscriber::registry().with(log).with(exit).try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_zenohs_routing_errors_count() {
        let target = "zenoh::net::routing::hat::router::token";
        let message = "Network graph doesn't contain destination node node_id=2";
        assert_eq!(verdict(&Level::ERROR, target, message), Verdict::Broken);
        assert_eq!(verdict(&Level::WARN, target, message), Verdict::Fine);
        assert_eq!(verdict(&Level::ERROR, "grip_router", message), Verdict::Fine);
        assert_eq!(verdict(&Level::ERROR, target, "Queryable undeclaration in router region with no info"), Verdict::Fine);
        let hat = "zenoh::net::routing::hat::router";
        assert_eq!(
            verdict(&Level::ERROR, hat, "Could not find corresponding link in routers network for north/64f60a94:8"),
            Verdict::Suspect
        );
        assert_eq!(
            verdict(&Level::ERROR, "zenoh::net::routing::hat::router::queries", "Queryable from unknown router node_id=0"),
            Verdict::Suspect
        );
        assert_eq!(verdict(&Level::ERROR, "zenoh::net::protocol::network", "Cannot find link 0"), Verdict::Suspect);
        assert_eq!(verdict(&Level::ERROR, "zenoh::bug", "Unknown source ZID"), Verdict::Suspect);
        assert_eq!(verdict(&Level::WARN, "zenoh::bug", "Unknown source ZID"), Verdict::Fine);
    }

    #[test]
    fn an_uplink_unanswered_over_an_open_link_stops_the_router_a_cut_link_does_not() {
        // Cut off: the link closes (after the lease), nothing counts.
        let mut cut = UplinkProbe::default();
        assert!((0..100).all(|i| !cut.record(i < 10, false)));
        // Answered now and then: the count starts again.
        let mut flaky = UplinkProbe::default();
        assert!((0..100).all(|i| !flaky.record(true, i % (UPLINK_MISSES as usize - 1) == 0)));
        // Linked and never answered: broken at the UPLINK_MISSES-th probe.
        let mut broken = UplinkProbe::default();
        assert!((1..UPLINK_MISSES).all(|_| !broken.record(true, false)));
        assert!(broken.record(true, false));
    }

    #[test]
    fn suspect_errors_stop_the_router_only_when_they_go_on() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        // A burst while a link comes back, then quiet: never broken.
        let mut burst = Streak::default();
        assert!((0..50).all(|i| !burst.suspect(at(i * 10))));
        // The same errors again after a quiet gap start a new count.
        assert!(!burst.suspect(at(500) + QUIET_RESETS + BROKEN_FOR));
        // A stream, one a second: broken once it has lasted BROKEN_FOR.
        let mut stream = Streak::default();
        let secs = BROKEN_FOR.as_secs();
        assert!((0..secs).all(|s| !stream.suspect(at(s * 1000))));
        assert!(stream.suspect(at(secs * 1000)));
    }
}
