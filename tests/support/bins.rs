//! The service binaries, for tests that start them as processes.
//!
//! Each service's `main` lives in its own crate (`grip-ingest` builds
//! without candle or plotters), so a test in another package has no
//! `CARGO_BIN_EXE_*` for it. Cargo puts every workspace binary in the
//! profile's directory, the parent of the test executable's `deps/`, and
//! `cargo nextest run --workspace` builds them all first: each service
//! crate has an integration test (its command line's), and Cargo builds a
//! package's binaries for its integration tests.

// A test that cannot find a binary fails there, loudly.
#![allow(clippy::expect_used)]

use std::path::PathBuf;

/// The path of the workspace binary `name` (e.g. `grip-ingest`) built in
/// the same profile as the running test.
///
/// # Panics
///
/// If it is not there, with the command that builds it: a test run of one
/// package (`-p grip`) does not build the other packages' binaries, and a
/// plain `cargo build` builds the registry without the etcd backend that
/// the tests' build has.
pub fn bin(name: &str) -> PathBuf {
    let test_exe = std::env::current_exe().expect("the test's own path");
    // target/<profile>/deps/<test>-<hash> -> target/<profile>/<name>
    let profile_dir = test_exe.parent().and_then(|deps| deps.parent()).expect("the test runs from target/<profile>/deps");
    let path = profile_dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.is_file(),
        "no {}: run the tests with --workspace (`cargo nextest run --workspace -E 'package(grip-tests)'`), which builds every binary as the tests use it (the registry with etcd)",
        path.display()
    );
    path
}

/// Checks a service binary's command line from outside, as an operator
/// meets it: `--version` names the binary and the workspace's version,
/// `--help` opens with `about` and lists the options every service takes
/// and `own_options`, and an unknown option is refused with usage status 2
/// and named.
///
/// # Panics
///
/// On the first of these that does not hold, with what the binary printed.
pub fn assert_command_line(exe: &str, name: &str, about: &str, own_options: &[&str]) {
    use std::process::Command;
    let run = |args: &[&str]| {
        let out = Command::new(exe).args(args).output().unwrap_or_else(|e| panic!("running {exe}: {e}"));
        let text = |bytes: &[u8]| String::from_utf8_lossy(bytes).into_owned();
        (out.status.code(), text(&out.stdout), text(&out.stderr))
    };

    let (status, stdout, stderr) = run(&["--version"]);
    assert_eq!(
        (status, stdout.trim()),
        (Some(0), format!("{name} {}", env!("CARGO_PKG_VERSION")).as_str()),
        "{name} --version; stderr: {stderr}"
    );

    let (status, help, stderr) = run(&["--help"]);
    assert_eq!(status, Some(0), "{name} --help; stderr: {stderr}");
    assert!(help.starts_with(about), "{name} --help does not open with {about:?}:\n{help}");
    assert!(help.contains(&format!("Usage: {name}")), "{name} --help names another program:\n{help}");
    for option in ["--fleet", "--instance", "--zenoh-config", "--connect"].iter().chain(own_options) {
        assert!(
            help.contains(&format!("{option} ")) || help.contains(&format!("{option}\n")),
            "{name} --help does not list {option}:\n{help}"
        );
    }

    let (status, _, stderr) = run(&["--no-such-option"]);
    assert_eq!(status, Some(2), "{name} --no-such-option should be a usage error; stderr: {stderr}");
    assert!(stderr.contains("--no-such-option"), "{name}'s refusal does not name the option: {stderr}");
}
