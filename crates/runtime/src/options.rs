//! Service options built in code, with the defaults their binaries have.
//!
//! A service's options are a clap `Args` struct, and its defaults live in
//! the `#[arg]` attributes only. Code that runs a service in its own
//! process (`grip fleet up`, the closed-loop evaluations, tests) starts
//! from [`defaults`] and sets fields by name, so a renamed option is a
//! compile error there rather than a run-time refusal of a flag.
//! [`parse_flags`] is for flags a person passes through to a service
//! (`grip eval closed-loop --planner-args ...`).

use anyhow::{anyhow, bail, Result};
use clap::parser::ValueSource;
use clap::{Args, Command, FromArgMatches};

/// What a required option holds until its typed constructor sets it: a
/// path (the only kind of required option the services have).
const REQUIRED_PLACEHOLDER: &str = "-";

/// The options' command, with every required option given a placeholder
/// default, so that no flag is needed to parse it.
fn command<T: Args>() -> Command {
    T::augment_args(Command::new("options")).no_binary_name(true).mut_args(|arg| {
        if arg.is_required_set() {
            arg.required(false).default_value(REQUIRED_PLACEHOLDER)
        } else {
            arg
        }
    })
}

/// The options a service's bare command line gives: each at its default,
/// and each required option (the model directory) at a placeholder the
/// caller's typed constructor replaces (`PlannerOptions::new(model)`).
///
/// # Panics
///
/// If the options cannot take a placeholder for a required value: a
/// defect of the options type that its own unit test shows.
pub fn defaults<T: Args + FromArgMatches>() -> T {
    match parse_flags::<T>(&[] as &[&str], &[]) {
        Ok(options) => options,
        Err(e) => panic!("{}: the options have no defaults: {e:#}", std::any::type_name::<T>()),
    }
}

/// The options as the service's binary would parse `flags` (e.g.
/// `["--samples", "300"]`), the rest at their defaults and required options
/// at placeholders, as with [`defaults`]. `set_by_caller` are the long
/// names (without dashes) of options the caller sets itself after this:
/// naming one in `flags` is refused, as the binary would refuse an option
/// given twice.
pub fn parse_flags<T: Args + FromArgMatches>(flags: &[impl AsRef<str>], set_by_caller: &[&str]) -> Result<T> {
    let mut command = command::<T>();
    for long in set_by_caller {
        if !command.get_arguments().any(|arg| arg.get_long() == Some(*long)) {
            bail!("{}: no option --{long}", std::any::type_name::<T>());
        }
    }
    let argv: Vec<&str> = flags.iter().map(AsRef::as_ref).collect();
    let matches = command.try_get_matches_from_mut(&argv).map_err(|e| anyhow!("options {argv:?}: {}", e.render()))?;
    for arg in command.get_arguments() {
        let given = matches.value_source(arg.get_id().as_str()) == Some(ValueSource::CommandLine);
        if let Some(long) = arg.get_long().filter(|long| given && set_by_caller.contains(long)) {
            bail!("options {argv:?}: --{long} is set by this run itself");
        }
    }
    T::from_arg_matches(&matches).map_err(|e| anyhow!("options {argv:?}: {e}"))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::path::PathBuf;

    #[derive(Debug, Args)]
    struct Example {
        #[arg(long)]
        model: PathBuf,
        #[arg(long, default_value_t = 256)]
        samples: usize,
        #[arg(long = "robot")]
        robots: Vec<String>,
        #[arg(long)]
        fast: bool,
    }

    #[test]
    fn defaults_are_the_attributes_and_a_required_path_a_placeholder() {
        let o: Example = defaults();
        assert_eq!((o.model, o.samples, o.robots.len(), o.fast), (PathBuf::from("-"), 256, 0, false));
    }

    #[test]
    fn flags_parse_over_the_defaults_and_bad_ones_are_named() {
        let o: Example = parse_flags(&["--samples", "300", "--fast"], &[]).unwrap();
        assert_eq!((o.samples, o.fast), (300, true));
        let e = parse_flags::<Example>(&["--samples", "many"], &[]).unwrap_err().to_string();
        assert!(e.contains("--samples") && e.contains("many"), "{e}");
        let e = parse_flags::<Example>(&["--no-such"], &[]).unwrap_err().to_string();
        assert!(e.contains("--no-such"), "{e}");
    }

    #[test]
    fn an_option_the_caller_sets_is_refused_in_the_flags() {
        let e = parse_flags::<Example>(&["--robot", "a"], &["robot", "samples"]).unwrap_err().to_string();
        assert!(e.contains("--robot is set by this run"), "{e}");
        // Its default does not count as given.
        parse_flags::<Example>(&["--fast"], &["samples"]).unwrap();
        // A name that is no option is the caller's mistake, and said so.
        let e = parse_flags::<Example>(&[] as &[&str], &["smaples"]).unwrap_err().to_string();
        assert!(e.contains("no option --smaples"), "{e}");
    }
}
