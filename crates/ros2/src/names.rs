//! ROS 2 names: namespaces, topics and how a relative topic resolves
//! against a robot's namespace (the rules of `rcl`'s name validation,
//! without `~` and substitutions, which a robot file has no use for).

use crate::Refusal;

/// Longest fully qualified topic name grip accepts (DDS's limit is 256
/// bytes with the `rt/` prefix).
pub const MAX_NAME_LEN: usize = 247;

/// Checks one name made of `/`-separated tokens: each non-empty, of ASCII
/// letters, digits and `_`, not starting with a digit; no `__`.
fn check_tokens(what: &str, name: &str, tokens: &str) -> Result<(), Refusal> {
    for token in tokens.split('/') {
        let bad = if token.is_empty() {
            Some("an empty token (a double or trailing '/')")
        } else if token.starts_with(|c: char| c.is_ascii_digit()) {
            Some("a token starting with a digit")
        } else if !token.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
            Some("a character other than letters, digits, '_' and '/'")
        } else if token.contains("__") {
            Some("'__' (reserved)")
        } else {
            None
        };
        if let Some(why) = bad {
            return Err(Refusal::new("bad_name", format!("{what} {name:?} has {why}")));
        }
    }
    Ok(())
}

/// A namespace, normalised to `/a/b` (`/` for the root). `a/b` is taken as `/a/b`.
pub fn namespace(ns: &str) -> Result<String, Refusal> {
    let trimmed = ns.trim_start_matches('/');
    if trimmed.is_empty() {
        return Ok("/".into());
    }
    check_tokens("namespace", ns, trimmed)?;
    Ok(format!("/{trimmed}"))
}

/// The fully qualified name of `topic` in namespace `ns` (already
/// normalised by [`namespace`]): `/ns/topic` for a relative topic, the
/// topic itself for an absolute one (`/odom`).
pub fn resolve(ns: &str, topic: &str) -> Result<String, Refusal> {
    let full = match topic.strip_prefix('/') {
        Some(abs) => {
            check_tokens("topic", topic, abs)?;
            topic.to_owned()
        }
        None => {
            check_tokens("topic", topic, topic)?;
            if ns == "/" {
                format!("/{topic}")
            } else {
                format!("{ns}/{topic}")
            }
        }
    };
    if full.len() > MAX_NAME_LEN {
        return Err(Refusal::new("bad_name", format!("topic {full:?} is longer than {MAX_NAME_LEN} bytes")));
    }
    Ok(full)
}

/// A node name: one token.
pub fn node_name(name: &str) -> Result<(), Refusal> {
    if name.contains('/') {
        return Err(Refusal::new("bad_name", format!("node name {name:?} contains '/'")));
    }
    check_tokens("node name", name, name)
}

/// rmw_zenoh's form of a name inside a liveliness token: every `/` as `%`.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn relative_topics_resolve_in_nested_namespaces() {
        assert_eq!(namespace("/site_a/bot1").unwrap(), "/site_a/bot1");
        assert_eq!(namespace("site_a/bot1").unwrap(), "/site_a/bot1");
        assert_eq!(namespace("").unwrap(), "/");
        assert_eq!(resolve("/site_a/bot1", "odom").unwrap(), "/site_a/bot1/odom");
        assert_eq!(resolve("/site_a/bot1", "/odom").unwrap(), "/odom");
        assert_eq!(resolve("/", "cmd_vel").unwrap(), "/cmd_vel");
        assert_eq!(resolve("/a", "diff_drive/cmd_vel").unwrap(), "/a/diff_drive/cmd_vel");
        assert_eq!(mangle("/site_a/bot1/odom"), "%site_a%bot1%odom");
    }

    #[test]
    fn names_that_are_not_ros_names_are_refused_with_the_reason() {
        for (ns, why) in [("/a//b", "empty token"), ("/1bot", "digit"), ("/a b", "character"), ("/a*", "character"), ("/a/", "empty")] {
            let err = namespace(ns).unwrap_err();
            assert!(err.detail.contains(why), "{ns}: {err}");
        }
        assert!(resolve("/a", "odom/").is_err());
        assert!(resolve("/a", "~/odom").is_err());
        assert!(resolve("/a", &"x".repeat(300)).unwrap_err().detail.contains("longer"));
        assert!(node_name("grip/planner").is_err());
        assert!(node_name("grip_planner").is_ok());
    }
}
