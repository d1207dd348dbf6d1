//! The command line as a user meets it: help that answers, and bad input
//! that fails at once with an error naming what was wrong.
#![allow(clippy::unwrap_used)]

use std::process::Command;

/// Runs grip as a user whose shell sets `RUST_BACKTRACE=1` (many do, and
/// these machines do): errors must still read as one message.
fn grip(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_grip")).args(args).env("RUST_BACKTRACE", "1").output().unwrap();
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
        // The local fleet's page has no token: never on the network.
        (vec!["fleet", "up", "--page", "0.0.0.0:8000", "--out", out], "loopback only"),
        (vec!["fleet", "synthetic", "--robots", "0"], "--robots"),
        (vec!["fleet", "synthetic", "--rate", "0"], "--rate"),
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
    // The cause chain on the error's one line, and no stack trace.
    let error = text.lines().find(|l| l.starts_with("error: ")).unwrap_or_default();
    assert!(error.contains("loading the fe model") && error.contains("no-such-models"), "{text}");
    assert!(!text.contains("backtrace"), "{text}");
    // Nothing half-written: no summary without results.
    assert!(!dir.path().join("summary.json").exists());
}

/// An operator command that hears nobody says so and exits non-zero
/// (a script must not read an empty fleet as an empty answer).
#[test]
fn operator_commands_fail_when_nothing_answers() {
    // A port nobody listens on, a fleet name nobody uses.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let fleet = format!("nobody-{}", std::process::id());
    let endpoint = format!("tcp/127.0.0.1:{port}");
    for (args, needle) in [
        (vec!["fleet", "status"], "nothing alive"),
        (vec!["fleet", "status", "--json"], "nothing alive"),
        (vec!["registry", "list"], "no registry answered"),
        (vec!["registry", "history", "0fe8347bb78a597c86382b4694b4a3fb", "ice"], "no registry answered"),
    ] {
        let mut all = args.clone();
        all.extend(["--fleet", &fleet, "--connect", &endpoint]);
        let (ok, text) = grip(&all);
        assert!(!ok, "{args:?} succeeded with nobody there:\n{text}");
        assert!(text.contains(needle), "{args:?}: the error does not say {needle:?}:\n{text}");
    }
}

/// `grip completions SHELL` prints a script that knows the subcommands.
#[test]
fn shell_completions_know_the_subcommands() {
    for shell in ["bash", "zsh", "fish"] {
        let (ok, text) = grip(&["completions", shell]);
        assert!(ok, "{shell}: {text}");
        for sub in ["registry", "watch", "eval", "closed-loop"] {
            assert!(text.contains(sub), "{shell} completions lack {sub}");
        }
    }
    let (ok, text) = grip(&["completions", "tcsh"]);
    assert!(!ok && text.contains("tcsh"), "{text}");
}
