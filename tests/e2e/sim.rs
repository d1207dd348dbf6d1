//! The MuJoCo plant (Python, `simulator/`) in the loop. The test makes its
//! own Python environment on first use (`simulator/ensure_env.py`: a venv
//! under target/ with grip-sim installed editable), so the README's test
//! command needs nothing installed by hand.

#![allow(clippy::unwrap_used)]

use grip_testkit::bins::bin;
use grip_testkit::repo;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The interpreter of the test environment, made on first use.
fn python() -> PathBuf {
    let ensure = repo().join("simulator/ensure_env.py");
    let env = Path::new(env!("CARGO_TARGET_TMPDIR")).join("grip-pyenv");
    let out = Command::new("python3").arg(&ensure).arg(&env).output().unwrap_or_else(|e| panic!("cannot run python3 ({e})"));
    assert!(out.status.success(), "{} failed:\n{}", ensure.display(), String::from_utf8_lossy(&out.stderr));
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}

#[test]
fn the_simulator_unit_tests_pass() {
    let out = Command::new(python()).args(["-m", "unittest", "discover", "-s", "simulator/tests"]).current_dir(repo()).output().unwrap();
    assert!(out.status.success(), "python unit tests failed:\n{}", String::from_utf8_lossy(&out.stderr));
}

/// Lockstep, the shipped model, the obstacle course: the loop closes, the
/// robot reaches its goal without touching an obstacle, and the
/// coefficients move once it is on ice.
/// One `grip eval closed-loop` run of `model` on the obstacle course, cut
/// off after `max_time` sim s: the run's entry of summary.json, and the
/// output folder (which must outlive the checks).
fn one_run(model: &str, max_time: &str) -> (serde_json::Value, tempfile::TempDir) {
    let out = tempfile::tempdir().unwrap();
    eval(&["closed-loop", "--models", model, "--runs", "1", "--max-time", max_time], out.path());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap()).unwrap();
    (summary["runs"][0].clone(), out)
}

/// `grip eval <args> --python <the test environment> --out <out>`, which
/// must succeed; its stdout.
fn eval(args: &[&str], out: &Path) -> String {
    let run = Command::new(bin("grip"))
        .current_dir(repo())
        .arg("eval")
        .args(args)
        .arg("--python")
        .arg(python())
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(run.status.success(), "grip eval {args:?} failed:\n{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    stdout
}

#[test]
fn the_lockstep_loop_closes_on_the_obstacle_course() {
    let (r, out) = one_run("fe-rls", "90");
    assert_eq!(r["completed"], true, "{r}");
    assert_eq!(r["collisions"], 0, "{r}");
    let changes = r["changes"].as_array().unwrap();
    let onto_ice = changes.iter().find(|c| c["to"] == "ice").unwrap_or_else(|| panic!("never reached ice: {r}"));
    assert!(onto_ice["coefficient_shift"].as_f64().unwrap() > 0.05, "coefficients did not move on ice: {onto_ice}");
    assert!(out.path().join("trajectories.png").exists());
}

/// The same loop with the plant as a ROS 2 Jazzy robot on rmw_zenoh:
/// ingest learns from its `nav_msgs/Odometry`, terrain `std_msgs/String`
/// and `cmd_vel_out`, the planner drives it with `TwistStamped` on its
/// `cmd_vel`, nothing of grip's JSON between plant and services. It must
/// finish as the JSON plant does.
#[test]
fn the_lockstep_loop_closes_with_the_plant_as_a_ros2_robot() {
    let out = tempfile::tempdir().unwrap();
    eval(&["closed-loop", "--models", "fe-rls", "--runs", "1", "--max-time", "90", "--ros2", "jazzy"], out.path());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap()).unwrap();
    let r = &summary["runs"][0];
    assert_eq!(r["completed"], true, "{r}");
    assert_eq!(r["collisions"], 0, "{r}");
    let changes = r["changes"].as_array().unwrap();
    let onto_ice = changes.iter().find(|c| c["to"] == "ice").unwrap_or_else(|| panic!("the terrain label never said ice: {r}"));
    assert!(onto_ice["coefficient_shift"].as_f64().unwrap() > 0.05, "coefficients did not move on ice: {onto_ice}");
    let robots = std::fs::read_to_string(out.path().join("fe-rls-00/robots.json")).unwrap();
    assert!(robots.contains("/robot_a"), "{robots}");
}

/// Humble's hash-less keys with plain `Twist` commands, and the DDS
/// bridge's keys (no type in the key, no attachments): the plant is
/// learned from and driven either way.
#[test]
fn the_plant_as_a_humble_or_bridged_ros2_robot_is_driven() {
    for keys in ["humble", "bridge"] {
        let out = tempfile::tempdir().unwrap();
        eval(&["closed-loop", "--models", "fe-rls", "--runs", "1", "--max-time", "20", "--ros2", keys], out.path());
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["settings"]["ros2"], keys, "the run's settings are not in summary.json: {}", summary["settings"]);
        let r = &summary["runs"][0];
        // 20 sim s at dt 0.1: up to ~200 transitions, each with the estimator's prediction.
        assert!(r["predicted"].as_u64().unwrap() >= 150, "{keys}: too few transitions learned from: {r}");
        assert!(r["tracking_error"].as_f64().unwrap() < 2.0, "{keys}: the robot left its route: {r}");
        assert_eq!(r["collisions"], 0, "{keys}: {r}");
        // Driven: the plant's own trace has the robot well down the course (x grows along it).
        let trace = std::fs::read_to_string(out.path().join("fe-rls-00/trace.csv")).unwrap();
        let x = trace.lines().last().and_then(|l| l.split(',').nth(2)).and_then(|x| x.parse::<f64>().ok());
        assert!(x.is_some_and(|x| x > 5.0), "{keys}: the robot did not get far: last trace row {:?}", trace.lines().last());
    }
}

/// The MAML baseline behind the planner: the adapter answers (nearly)
/// every transition with adapted weights while the loop runs.
#[test]
fn the_maml_baseline_adapts_in_the_loop() {
    let (r, _out) = one_run("maml", "20");
    assert_eq!(r["model"], "maml", "{r}");
    // 20 sim s at dt 0.1: up to ~200 transitions.
    assert!(r["predicted"].as_u64().unwrap() >= 150, "the adapter answered too few transitions: {r}");
    let e = r["prediction_error"].as_f64().unwrap();
    assert!(e.is_finite() && e > 0.0, "{r}");
    assert!(r["tracking_error"].as_f64().unwrap() < 2.0, "the robot left its route: {r}");
}

#[test]
fn a_malformed_scenario_names_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo().join("simulator/scenarios/obstacle-course.json")).unwrap();
    let bad = text.replacen("\"radius\": 0.5", "\"radius\": -0.5", 1);
    assert_ne!(bad, text, "the scenario no longer has the radius this test breaks");
    let path = dir.path().join("bad.json");
    std::fs::write(&path, bad).unwrap();
    let run = Command::new(bin("grip"))
        .args(["eval", "closed-loop", "--runs", "1", "--scenario"])
        .arg(&path)
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("obstacles[0].radius"), "{err}");
    // And the plant says the same about the same file.
    let check = Command::new(python()).args(["-m", "grip_sim", "check"]).arg(&path).current_dir(repo()).output().unwrap();
    assert!(!check.status.success());
    let msg = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    assert!(msg.contains("obstacles[0].radius"), "{msg}");
}

/// The short version of `grip eval fleet` (docs/fleet.md has the long one):
/// two robots, one seed, 60 sim s. The registry run seeds the robot that
/// comes second, fuses honest reports, and every output is written.
#[test]
fn the_fleet_evaluation_runs_and_seeds_the_second_robot() {
    let out = tempfile::tempdir().unwrap();
    let stdout = eval(&["fleet", "--robots", "2", "--runs", "1", "--max-time", "60", "--change-at", "30", "--samples", "128"], out.path());
    for file in ["summary.md", "summary.json", "arrivals.csv", "contributions.csv", "nis.csv", "knowledge.csv", "versions.csv"] {
        assert!(out.path().join(file).exists(), "{file} missing:\n{stdout}");
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap()).unwrap();
    let two = &summary["robots_2"];
    assert!(two["paired_arrivals"].as_u64().unwrap() >= 2, "robot-1 arrived nowhere after robot-0: {two}");
    assert!(two["seeded_arrivals"].as_u64().unwrap() >= 1, "the second robot was never seeded: {two}");
    let (fused, all) = (two["accepted_unchanged"].as_u64().unwrap(), two["contributions_unchanged"].as_u64().unwrap());
    assert!(all >= 5 && fused >= all / 2, "{fused} of {all} honest contributions fused: {two}");
    assert!(summary["calibration"]["pairs"].as_u64().unwrap() >= 1, "{summary}");
    // The floor under any seed is measured beside the seeded and lone errors.
    let oracle = two["first_window_error_p90"]["oracle"].as_f64().unwrap();
    assert!(oracle.is_finite() && oracle > 0.0, "the visits' oracle over the first 2 s: {two}");
    let contributions = std::fs::read_to_string(out.path().join("contributions.csv")).unwrap();
    assert!(contributions.lines().count() > all as usize, "one line per contribution and a header");
}
