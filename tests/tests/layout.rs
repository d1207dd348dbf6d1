//! The house rules of the source tree that a reviewer would otherwise
//! check by hand: the crates' layers point downward (docs/architecture.md),
//! a file over 500 lines says at its top why it is one file, and every
//! library crate warns on a missing doc (which CI's `clippy -D warnings`
//! turns into an error).

use std::path::{Path, PathBuf};

/// Lines above which a file must give its reason (`One file: ...`).
const LONG_FILE: usize = 500;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every `.rs` file of the repository outside build outputs.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        if path.is_dir() {
            if !matches!(name.to_str(), Some("target" | ".git" | "runs" | "node_modules")) {
                rust_files(&path, out);
            }
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The comment lines a file opens with (inner attributes and blank lines
/// may sit among them).
fn leading_comment(text: &str) -> String {
    text.lines()
        .take_while(|l| {
            let l = l.trim_start();
            l.is_empty() || l.starts_with("//") || l.starts_with("#![")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn every_long_file_says_why_it_is_one_file() {
    let mut files = Vec::new();
    rust_files(&root(), &mut files);
    assert!(files.len() > 100, "found only {} .rs files under {}", files.len(), root().display());
    let unexplained: Vec<String> = files
        .iter()
        .filter_map(|p| {
            let text = std::fs::read_to_string(p).ok()?;
            let lines = text.lines().count();
            (lines > LONG_FILE && !leading_comment(&text).contains("One file:")).then(|| format!("{} ({lines} lines)", p.display()))
        })
        .collect();
    assert!(
        unexplained.is_empty(),
        "files over {LONG_FILE} lines without a `One file:` reason in their leading comment:\n{}",
        unexplained.join("\n")
    );
}

/// The workspace members' folders, from the root Cargo.toml.
fn members() -> Vec<String> {
    let manifest = std::fs::read_to_string(root().join("Cargo.toml")).unwrap_or_default();
    let members = manifest.split("members = [").nth(1).and_then(|s| s.split(']').next()).unwrap_or_default();
    let dirs: Vec<String> = members.split(',').map(|m| m.trim().trim_matches('"').to_owned()).filter(|m| !m.is_empty()).collect();
    assert!(dirs.len() > 10, "no workspace members read from Cargo.toml: {members:?}");
    dirs
}

/// A member's package name and the crates its `[dependencies]` name (not
/// the dev-dependencies: tests may reach across layers).
fn package_and_dependencies(dir: &str) -> (String, Vec<String>) {
    let manifest = std::fs::read_to_string(root().join(dir).join("Cargo.toml")).unwrap_or_default();
    let name = manifest
        .lines()
        .find_map(|l| l.strip_prefix("name = "))
        .map(|n| n.trim_matches('"').to_owned())
        .unwrap_or_else(|| panic!("{dir}/Cargo.toml names no package"));
    let deps = manifest
        .split("\n[dependencies]\n")
        .nth(1)
        .map(|s| {
            s.lines()
                .take_while(|l| !l.starts_with('['))
                .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
                .filter_map(|l| l.split(['.', '=', ' ']).next().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default();
    (name, deps)
}

/// The floor of a grip crate: a normal dependency goes to a lower floor,
/// or to the same floor only where that floor allows it.
fn floor(package: &str) -> Option<(u8, bool)> {
    // (floor, may depend on its own floor)
    Some(match package {
        "grip-proto" | "grip-ros2" => (0, true),
        "grip-fe" | "grip-rls" | "grip-train" | "grip-world" | "grip-mppi" | "grip-rollout" | "grip-data" | "grip-eval" => (1, true),
        "grip-runtime" => (2, false),
        "grip-ingest" | "grip-estimator" | "grip-adapter" | "grip-registry" | "grip-planner" | "grip-plant" | "grip-router" => (3, false),
        "grip" => (4, false),
        "grip-tests" | "grip-testkit" => (5, false),
        _ => return None,
    })
}

#[test]
fn the_layers_point_downward_and_the_algorithms_do_no_network_io() {
    let (mut wrong, mut grip_edges) = (Vec::new(), 0);
    for dir in members() {
        let (package, deps) = package_and_dependencies(&dir);
        grip_edges += deps.iter().filter(|d| floor(d).is_some()).count();
        let Some((mine, same_floor)) = floor(&package) else {
            wrong.push(format!("{package}: a crate docs/architecture.md does not place on a floor"));
            continue;
        };
        for dep in &deps {
            match floor(dep) {
                Some((theirs, _)) if theirs > mine || (theirs == mine && !same_floor) => {
                    wrong.push(format!("{package} (floor {mine}) depends on {dep} (floor {theirs})"))
                }
                // Below the runtime nothing opens a session: no Zenoh, no
                // async runtime (grip-ros2's Zenoh side is an opt-in feature).
                None if mine <= 1 && (dep == "tokio" || (dep == "zenoh" && package != "grip-ros2")) => {
                    wrong.push(format!("{package} (floor {mine}) depends on {dep}"))
                }
                _ => {}
            }
        }
    }
    // The grip-to-grip edges of the workspace (60 when this was written): a
    // manifest that was not read would pass vacuously.
    assert!(grip_edges > 40, "read only {grip_edges} dependencies between grip crates");
    assert!(wrong.is_empty(), "dependencies against the layers of docs/architecture.md:\n{}", wrong.join("\n"));
}

#[test]
fn every_library_crate_warns_on_missing_docs() {
    let mut missing = Vec::new();
    for dir in members() {
        let dir = dir.as_str();
        let manifest = std::fs::read_to_string(root().join(dir).join("Cargo.toml")).unwrap_or_default();
        // A [lib] may name its own path (the test kit's is lib.rs at its root).
        let lib = manifest
            .split("[lib]")
            .nth(1)
            .and_then(|s| s.lines().skip(1).take_while(|l| !l.starts_with('[')).find(|l| l.trim_start().starts_with("path")))
            .and_then(|l| l.split('"').nth(1))
            .unwrap_or("src/lib.rs");
        let path = root().join(dir).join(lib);
        let Ok(text) = std::fs::read_to_string(&path) else { continue };
        if !leading_comment(&text).contains("#![warn(missing_docs)]") {
            missing.push(path.display().to_string());
        }
    }
    assert!(missing.is_empty(), "library crates without #![warn(missing_docs)] at their top:\n{}", missing.join("\n"));
}

#[test]
fn the_leading_comment_stops_at_the_first_item() {
    let text = "//! Doc.\n//!\n//! One file: because.\n#![warn(missing_docs)]\n\nuse std::fmt;\n// One file: too late.\n";
    let head = leading_comment(text);
    assert!(head.contains("One file: because.") && head.contains("#![warn(missing_docs)]"));
    assert!(!head.contains("too late"));
}
