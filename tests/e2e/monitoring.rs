//! The compose fleet's monitoring files, checked by Prometheus' own tool
//! (Debian's, unpacked by deploy/debian-bin.sh): the alert rules
//! against their unit tests, and the rendered prometheus.yml as
//! Prometheus parses it. The compose test (`compose::`) then runs them in
//! the real Prometheus against the real fleet.

use crate::compose::run;
use grip_testkit::repo;
use std::process::Command;

#[test]
fn the_alert_rules_pass_their_unit_tests_and_the_rendered_config_parses() {
    let repo = repo();
    let out = run(Command::new(repo.join("deploy/debian-bin.sh"))
        .args(["prometheus", "target/prometheus", "prometheus", "promtool"])
        .current_dir(&repo));
    let promtool = repo.join(String::from_utf8_lossy(&out.stdout).trim()).join("promtool");
    let rules = repo.join("services/grip/prometheus");
    let tested = run(Command::new(&promtool).args(["test", "rules", "alerts.test.yml"]).current_dir(&rules));
    let report = String::from_utf8_lossy(&tested.stdout);
    assert!(report.contains("SUCCESS"), "promtool test rules: {report}");
    let checked = run(Command::new(&promtool).args(["check", "rules", "alerts.yml"]).current_dir(&rules));
    assert!(String::from_utf8_lossy(&checked.stdout).contains("7 rules found"), "{}", String::from_utf8_lossy(&checked.stdout));
    // The committed render (its paths are the container's, so syntax only).
    run(Command::new(&promtool).args(["check", "config", "--syntax-only", "deploy/prometheus/prometheus.yml"]).current_dir(&repo));
}
