//! The processes a test starts, one guard for all of them: each child's
//! stderr goes to `<dir>/<name>.log`; on drop every child is killed and
//! reaped, so a failed assertion leaves no process behind; and when the
//! drop happens because the test panicked, the tail of every child's log is
//! printed, so the failure report says what the services saw.

// A test that cannot start its children fails there, loudly.
#![allow(clippy::expect_used)]

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// Lines of each child's log printed when the test fails.
const TAIL_ON_FAILURE: usize = 30;

/// The children of one test, by name.
#[derive(Debug, Default)]
pub struct Children {
    children: Vec<(String, Child)>,
    /// Where [`Children::spawn`] put each child's log, for the failure print.
    logs: Vec<(String, PathBuf)>,
}

impl Children {
    /// Starts `exe` as the child `name` (replacing one of that name), its
    /// stderr in `dir/<name>.log` ([`log_tails`]), `RUST_LOG=info`.
    pub fn spawn(&mut self, dir: &Path, name: &str, exe: impl AsRef<OsStr>, args: &[String]) {
        let path = dir.join(format!("{name}.log"));
        let log = std::fs::File::create(&path).unwrap_or_else(|e| panic!("creating {}: {e}", path.display()));
        let child = Command::new(exe)
            .args(args)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("spawning {name}: {e}"));
        self.logs.retain(|(n, _)| n != name);
        self.logs.push((name.to_owned(), path));
        self.adopt(name, child);
    }

    /// Takes `child`, started by the test itself (e.g. with its stdout
    /// piped), into the guard as `name`, replacing one of that name.
    pub fn adopt(&mut self, name: &str, child: Child) {
        self.children.retain(|(n, _)| n != name);
        self.children.push((name.to_owned(), child));
    }

    /// Names of the children that have exited.
    pub fn dead(&mut self) -> Vec<String> {
        self.children.iter_mut().filter_map(|(n, c)| c.try_wait().expect("waiting on a child").map(|_| n.clone())).collect()
    }

    /// Sends `name` SIGKILL (no destructor, no flush runs) and reaps it.
    pub fn kill9(&mut self, name: &str) {
        let (_, child) = self.children.iter_mut().find(|(n, _)| n == name).unwrap_or_else(|| panic!("no child {name}"));
        child.kill().expect("SIGKILL");
        child.wait().expect("reaping the killed child");
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        if std::thread::panicking() {
            for (name, path) in &self.logs {
                eprintln!("--- {name} ({}), last {TAIL_ON_FAILURE} lines\n{}", path.display(), tail(path, TAIL_ON_FAILURE));
            }
        }
    }
}

/// The last `lines` of each named child's log in `dir`, for a failure message.
pub fn log_tails(dir: &Path, names: &[&str], lines: usize) -> String {
    names.iter().map(|n| format!("--- {n}\n{}", tail(&dir.join(format!("{n}.log")), lines))).collect::<Vec<_>>().join("\n")
}

/// The last `lines` lines of the file at `path` (empty if unreadable).
fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let last: Vec<&str> = text.lines().rev().take(lines).collect();
    last.into_iter().rev().collect::<Vec<_>>().join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn children_are_killed_on_drop_and_tails_keep_the_last_lines() {
        let dir = std::env::temp_dir().join(format!("grip-testkit-children-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let mut kids = Children::default();
        let script = "echo one >&2; echo two >&2; echo three >&2; exec sleep 600";
        kids.spawn(&dir, "sleeper", "sh", &["-c".into(), script.into()]);
        assert!(kids.dead().is_empty());
        let pid = kids.children[0].1.id();
        // The log is complete once the shell has exec'd sleep; wait for it.
        let log = dir.join("sleeper.log");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
        while std::fs::read_to_string(&log).unwrap_or_default().lines().count() < 3 {
            assert!(std::time::Instant::now() < deadline, "the child never wrote its log");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        assert_eq!(log_tails(&dir, &["sleeper"], 2), "--- sleeper\ntwo\nthree");
        kids.spawn(&dir, "other", "sleep", &["600".into()]);
        kids.kill9("other");
        assert_eq!(kids.dead(), vec!["other".to_owned()]);
        drop(kids);
        // Reaped: no process of that pid is left (not even a zombie).
        assert!(!Path::new(&format!("/proc/{pid}")).exists(), "child {pid} outlived its guard");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
