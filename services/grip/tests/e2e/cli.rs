//! The command line as a user meets it: help that answers, and bad input
//! that fails at once with an error naming what was wrong.
#![allow(clippy::unwrap_used)]

use std::process::Command;

fn grip(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_grip")).args(args).output().unwrap();
    (out.status.success(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

#[test]
fn help_lists_the_evaluation_and_its_options() {
    let (ok, text) = grip(&["eval", "vdp", "--help"]);
    assert!(ok, "{text}");
    for flag in ["--quick", "--seeds", "--models", "--mus", "--forgetting", "--gate"] {
        assert!(text.contains(flag), "help lacks {flag}:\n{text}");
    }
}

#[test]
fn bad_options_fail_with_the_option_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    for (args, needle) in [
        (vec!["eval", "vdp", "--quick", "--seeds", "0", "--out", out], "--seeds"),
        (vec!["eval", "vdp", "--quick", "--forgetting", "1.5", "--out", out], "--forgetting"),
        (vec!["eval", "vdp", "--quick", "--mus", "1.0,-2", "--out", out], "--mus"),
        (vec!["eval", "vdp", "--quick", "--segment-steps", "5", "--out", out], "--segment-steps"),
        (vec!["eval", "vdp", "--seeds", "many"], "--seeds"),
    ] {
        let (ok, text) = grip(&args);
        assert!(!ok, "{args:?} should fail");
        assert!(text.contains(needle), "{args:?}: error does not name {needle}:\n{text}");
    }
}

#[test]
fn missing_models_name_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let models = dir.path().join("no-such-models");
    let (ok, text) = grip(&["eval", "vdp", "--quick", "--models", models.to_str().unwrap(), "--out", dir.path().to_str().unwrap()]);
    assert!(!ok);
    assert!(text.contains("no-such-models") && text.contains("loading the fe model"), "{text}");
    // Nothing half-written: no summary without results.
    assert!(!dir.path().join("summary.json").exists());
}
