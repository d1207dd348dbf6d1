//! The `grip-adapter` binary's command line, run as a process.

#[test]
fn the_binary_answers_version_and_help_and_names_an_unknown_option() {
    grip_testkit::bins::assert_command_line(
        env!("CARGO_BIN_EXE_grip-adapter"),
        "grip-adapter",
        "grip adapter service",
        &["--model", "--robot", "--buffer"],
    );
}
