//! Every service's counters and gauges in the OpenMetrics text format
//! (what Prometheus scrapes), from the `Health` replies the gateway
//! collects. Pure formatting, no I/O.
//!
//! A counter `rejected.bad_json` becomes the family `grip_rejected_bad_json`
//! with the sample `grip_rejected_bad_json_total`; a gauge `iteration_ms.last`
//! the family `grip_iteration_ms_last`. Each sample is labelled with the
//! fleet, the service and the instance (in the compose fleet a robot's
//! services are instances named after the robot); a service whose
//! instance names a robot the gateway sees also gets `robot`. Every
//! service also gives `grip_up` (1 when its status is ok, else 0) and
//! `grip_uptime_seconds`.
//!
//! Per robot, whichever service or process serves it, the gateway adds
//! what it sees of the robot's streams (`grip_robot_*`, labelled by fleet
//! and robot): seconds since its last odometry, estimate and plan, whether
//! the planner stopped it, trace P, mean NIS and gated updates over the
//! last minute, collisions. A killed planner shows as a growing
//! `grip_robot_plan_age_seconds` even where one planner serves many robots
//! (the local fleet), which no service's own counters can say.

use crate::live::RobotMetrics;
use grip_proto::msg::{Health, HealthStatus};
use std::collections::BTreeMap;
use std::fmt::Write;

/// The media type of [`openmetrics`]'s text.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// `grip_` and `name` with every character a metric name may not hold as `_`.
fn family_name(name: &str) -> String {
    let mut out = String::from("grip_");
    out.extend(name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' }));
    out
}

/// A label value with `\`, `"` and newlines escaped.
fn label_value(v: &str) -> String {
    v.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

fn number(v: f64) -> String {
    if v.is_nan() {
        "NaN".to_owned()
    } else if v.is_infinite() {
        if v > 0.0 { "+Inf" } else { "-Inf" }.to_owned()
    } else {
        format!("{v}")
    }
}

#[derive(Default)]
struct Family {
    kind: &'static str,
    help: &'static str,
    samples: Vec<String>,
}

/// The OpenMetrics exposition of `health` (one reply per service
/// instance) and of `robots`, ending in `# EOF`. Families are sorted by
/// name; a gauge whose name any service's counter holds is named
/// `<family>_gauge`.
pub fn openmetrics(fleet: &str, health: &[Health], robots: &[RobotMetrics]) -> String {
    let mut families: BTreeMap<String, Family> = BTreeMap::new();
    // The robots' names, sorted, to look instances up in.
    let mut robots = robots.to_vec();
    robots.sort_by(|a, b| a.robot.cmp(&b.robot));
    let robots = robots.as_slice();
    let mut add = |name: String, kind: &'static str, help: &'static str, suffix: &str, labels: &str, value: String| {
        let name = match families.get(&name) {
            Some(f) if f.kind != kind => format!("{name}_{kind}"),
            _ => name,
        };
        let family = families.entry(name.clone()).or_insert_with(|| Family { kind, help, samples: Vec::new() });
        family.samples.push(format!("{name}{suffix}{{{labels}}} {value}"));
    };
    let fleet = label_value(fleet);
    let is_robot = |name: &str| robots.binary_search_by(|r| r.robot.as_str().cmp(name)).is_ok();
    let labels: Vec<String> = health
        .iter()
        .map(|h| {
            let mut l = format!("fleet=\"{fleet}\",service=\"{}\",instance=\"{}\"", label_value(&h.service), label_value(&h.instance));
            if is_robot(&h.instance) {
                let _ = write!(l, ",robot=\"{}\"", label_value(&h.instance));
            }
            l
        })
        .collect();
    // Every counter before any gauge: a name both use is the counter's in
    // every service, whichever service answered first.
    for (h, labels) in health.iter().zip(&labels) {
        for (name, value) in &h.counters {
            add(family_name(name), "counter", "a grip service counter", "_total", labels, value.to_string());
        }
    }
    for (h, labels) in health.iter().zip(&labels) {
        let up = if h.status == HealthStatus::Ok { "1" } else { "0" };
        add("grip_up".into(), "gauge", "1 when the service reports ok", "", labels, up.into());
        add("grip_uptime_seconds".into(), "gauge", "seconds since the service started", "", labels, number(h.uptime_s));
        for (name, value) in &h.gauges {
            add(family_name(name), "gauge", "a grip service gauge", "", labels, number(*value));
        }
    }
    for r in robots {
        let labels = format!("fleet=\"{fleet}\",robot=\"{}\"", label_value(&r.robot));
        let mut gauge = |name: &str, help: &'static str, value: Option<f64>| {
            if let Some(v) = value {
                add(name.to_owned(), "gauge", help, "", &labels, number(v));
            }
        };
        gauge("grip_robot_odometry_age_seconds", "seconds since the gateway last heard the robot's odometry", r.odometry_age_s);
        gauge("grip_robot_estimate_age_seconds", "seconds since the robot's last coefficient estimate", r.estimate_age_s);
        gauge("grip_robot_plan_age_seconds", "seconds since the robot's last plan", r.plan_age_s);
        gauge(
            "grip_robot_plan_stopped",
            "1 when the last plan stopped the robot",
            r.plan_age_s.map(|_| f64::from(u8::from(r.plan_stopped))),
        );
        gauge("grip_robot_trace_p", "trace of the coefficient covariance P", r.trace_p);
        gauge("grip_robot_mean_nis", "mean normalised innovation squared over the last minute", r.mean_nis);
        gauge("grip_robot_gated_last_minute", "updates the innovation gate held back in the last minute", Some(r.gated as f64));
        add("grip_robot_collisions".into(), "counter", "collisions the gateway saw", "_total", &labels, r.collisions.to_string());
    }
    let mut out = String::new();
    for (name, f) in &families {
        let _ = writeln!(out, "# TYPE {name} {}\n# HELP {name} {}", f.kind, f.help);
        for s in &f.samples {
            out.push_str(s);
            out.push('\n');
        }
    }
    out.push_str("# EOF\n");
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_proto::SCHEMA_VERSION;

    fn health(service: &str, instance: &str, status: HealthStatus) -> Health {
        Health {
            schema_version: SCHEMA_VERSION,
            service: service.into(),
            instance: instance.into(),
            uptime_s: 12.5,
            status,
            counters: BTreeMap::from([("rejected.bad_json".to_owned(), 3), ("iterations".to_owned(), 40)]),
            gauges: BTreeMap::from([("iteration_ms.last".to_owned(), 6.25), ("iterations".to_owned(), f64::NAN)]),
        }
    }

    #[test]
    fn counters_and_gauges_become_labelled_families() {
        let text = openmetrics(
            "demo",
            &[health("planner", "robot-1", HealthStatus::Ok), health("planner", "robot-\"2\"", HealthStatus::Degraded("slow".into()))],
            &[],
        );
        let l1 = r#"fleet="demo",service="planner",instance="robot-1""#;
        let l2 = r#"fleet="demo",service="planner",instance="robot-\"2\"""#;
        for line in [
            format!("grip_rejected_bad_json_total{{{l1}}} 3"),
            format!("grip_rejected_bad_json_total{{{l2}}} 3"),
            format!("grip_iteration_ms_last{{{l1}}} 6.25"),
            format!("grip_up{{{l1}}} 1"),
            format!("grip_up{{{l2}}} 0"),
            format!("grip_uptime_seconds{{{l1}}} 12.5"),
            // The gauge that shares a counter's name gets its own family.
            format!("grip_iterations_gauge{{{l1}}} NaN"),
            "# TYPE grip_rejected_bad_json counter".to_owned(),
            "# TYPE grip_iterations_gauge gauge".to_owned(),
        ] {
            assert!(text.lines().any(|l| l == line), "no line {line:?} in\n{text}");
        }
        // One TYPE line per family, each family's samples together, EOF last.
        assert_eq!(text.matches("# TYPE grip_up gauge").count(), 1, "{text}");
        let up: Vec<usize> = text.lines().enumerate().filter(|(_, l)| l.starts_with("grip_up{")).map(|(i, _)| i).collect();
        assert_eq!(up[1], up[0] + 1, "{text}");
        assert!(text.ends_with("# EOF\n"));
        // Every sample's name is a legal metric name.
        for l in text.lines().filter(|l| !l.starts_with('#')) {
            let name = &l[..l.find('{').unwrap()];
            assert!(name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'), "{name}");
        }
    }

    #[test]
    fn each_robot_the_gateway_sees_gets_its_own_families_and_its_services_a_robot_label() {
        let robot = |name: &str, plan_age_s: Option<f64>| RobotMetrics {
            robot: name.into(),
            odometry_age_s: Some(0.5),
            estimate_age_s: None,
            plan_age_s,
            plan_stopped: true,
            trace_p: Some(0.25),
            mean_nis: None,
            gated: 2,
            collisions: 4,
        };
        let text = openmetrics(
            "demo",
            &[health("planner", "robot-1", HealthStatus::Ok), health("planner", "planner", HealthStatus::Ok)],
            &[robot("robot-2", None), robot("robot-1", Some(7.5))],
        );
        for line in [
            r#"grip_up{fleet="demo",service="planner",instance="robot-1",robot="robot-1"} 1"#,
            // An instance that serves every robot (the local fleet) has no robot label.
            r#"grip_up{fleet="demo",service="planner",instance="planner"} 1"#,
            r#"grip_robot_plan_age_seconds{fleet="demo",robot="robot-1"} 7.5"#,
            r#"grip_robot_plan_stopped{fleet="demo",robot="robot-1"} 1"#,
            r#"grip_robot_odometry_age_seconds{fleet="demo",robot="robot-2"} 0.5"#,
            r#"grip_robot_trace_p{fleet="demo",robot="robot-2"} 0.25"#,
            r#"grip_robot_gated_last_minute{fleet="demo",robot="robot-2"} 2"#,
            r#"grip_robot_collisions_total{fleet="demo",robot="robot-1"} 4"#,
            "# TYPE grip_robot_collisions counter",
        ] {
            assert!(text.lines().any(|l| l == line), "no line {line:?} in\n{text}");
        }
        // What is not known yet is no sample (not a made-up zero).
        for absent in
            [r#"grip_robot_plan_age_seconds{fleet="demo",robot="robot-2"}"#, "grip_robot_mean_nis{", "grip_robot_estimate_age_seconds{"]
        {
            assert!(!text.contains(absent), "{absent} in\n{text}");
        }
    }

    #[test]
    fn nothing_answering_is_an_empty_exposition() {
        assert_eq!(openmetrics("demo", &[], &[]), "# EOF\n");
        assert_eq!(number(f64::INFINITY), "+Inf");
        assert_eq!(number(f64::NEG_INFINITY), "-Inf");
    }
}
