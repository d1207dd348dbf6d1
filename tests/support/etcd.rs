//! A real etcd cluster on loopback for a test (Debian's `etcd-server`,
//! which `.ci/run` installs): each node on reserved ports, killed on drop.
//! The registry's etcd tests and the end-to-end tests use it.

// A test that cannot start etcd fails there, loudly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::ports::{reserve_port, ReservedPort};
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// One etcd node, killed on drop.
#[derive(Debug)]
pub struct Node {
    /// The node's etcd name, `n0`, `n1`, ... (its data and log in `dir`).
    pub name: String,
    child: Child,
    /// The port its clients connect to on 127.0.0.1, held while the node lives.
    pub client: ReservedPort,
    _peer: ReservedPort,
}

impl Node {
    /// Stops the node without closing anything (SIGSTOP): its connections
    /// stay open and nothing answers, as a frozen process or a gray
    /// failure looks to a client.
    pub fn freeze(&self) {
        let status = Command::new("kill").args(["-STOP", &self.child.id().to_string()]).status().unwrap();
        assert!(status.success(), "kill -STOP {}", self.name);
    }
}

impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// An etcd cluster of `n` nodes with data in `dir`.
pub fn cluster(dir: &Path, n: usize) -> Vec<Node> {
    let ports: Vec<(ReservedPort, ReservedPort)> = (0..n).map(|_| (reserve_port(), reserve_port())).collect();
    let initial: Vec<String> = ports.iter().enumerate().map(|(i, (_, p))| format!("n{i}=http://127.0.0.1:{}", p.port)).collect();
    ports
        .into_iter()
        .enumerate()
        .map(|(i, (client, peer))| {
            let name = format!("n{i}");
            let url = |p: u16| format!("http://127.0.0.1:{p}");
            let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
            let child = Command::new("etcd")
                .args(["--name", &name, "--data-dir"])
                .arg(dir.join(&name))
                .args(["--listen-client-urls", &url(client.port), "--advertise-client-urls", &url(client.port)])
                .args(["--listen-peer-urls", &url(peer.port), "--initial-advertise-peer-urls", &url(peer.port)])
                .args(["--initial-cluster", &initial.join(","), "--initial-cluster-state", "new"])
                // The registry pings every second a node it waits on.
                .args(["--grpc-keepalive-min-time", "1s"])
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()
                .unwrap_or_else(|e| panic!("starting etcd ({e}): these tests need Debian's etcd-server (apt-get install etcd-server)"));
            Node { name, child, client, _peer: peer }
        })
        .collect()
}

/// The nodes' client addresses, `127.0.0.1:<port>`, as the registry's
/// `--etcd` takes them.
pub fn endpoints(nodes: &[Node]) -> Vec<String> {
    nodes.iter().map(|n| format!("127.0.0.1:{}", n.client.port)).collect()
}
