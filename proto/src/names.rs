//! Names that become key-expression chunks: fleet, robot, terrain, service.
//! They must not contain `/`, `*`, `$`, `?` or `#`, so a name can never
//! widen a subscription or address another robot's keys.

use thiserror::Error;

/// Longest name accepted; keys stay short and logs stay readable.
pub const MAX_NAME_LEN: usize = 64;

/// What [`check_name`] accepts, as a regular expression (for keys.json and
/// the JSON Schemas; the check itself does not use a regex engine).
pub const NAME_PATTERN: &str = "^[a-z0-9_-]+$";

/// A name that [`check_name`] refused.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("{what} name {got:?} is invalid: use 1..={MAX_NAME_LEN} characters from [a-z0-9_-]")]
pub struct NameError {
    /// What the name was for (`fleet`, `robot`, `terrain`, `service`,
    /// `instance`...).
    pub what: &'static str,
    /// The refused name, cut to `MAX_NAME_LEN + 8` characters to keep messages
    /// short.
    pub got: String,
}

/// Checks that `name` is a safe single key chunk: lowercase ASCII letters,
/// digits, `_` and `-`.
pub fn check_name(what: &'static str, name: &str) -> Result<(), NameError> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(NameError { what, got: name.chars().take(MAX_NAME_LEN + 8).collect() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_that_could_widen_a_key_are_refused() {
        assert!(check_name("robot", "jackal-1").is_ok());
        for bad in ["", "a/b", "*", "**", "a$b", "Robot", "a b", &"x".repeat(65)] {
            assert!(check_name("robot", bad).is_err(), "{bad:?} accepted");
        }
    }
}
