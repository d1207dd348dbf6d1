//! Zenoh configurations with TLS on every link and client certificates
//! (mutual TLS): the fleet router, a robot's on-board router, and the
//! clients that connect to either. File paths are as the process sees
//! them (inside its container).

use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// One party's certificate files, signed by the fleet's CA.
#[derive(Clone, Debug)]
pub struct Credentials {
    /// The fleet CA's certificate (PEM), which every peer's must chain to.
    pub ca: PathBuf,
    /// This party's certificate (PEM); its common name is the identity
    /// access control knows it by.
    pub cert: PathBuf,
    /// The certificate's private key (PEM).
    pub key: PathBuf,
}

impl Credentials {
    /// `<dir>/ca.pem`, `<dir>/<name>.pem`, `<dir>/<name>.key`, as
    /// `deploy/certs.sh` writes them.
    pub fn in_dir(dir: &Path, name: &str) -> Self {
        Credentials { ca: dir.join("ca.pem"), cert: dir.join(format!("{name}.pem")), key: dir.join(format!("{name}.key")) }
    }

    fn link(&self) -> Value {
        let s = |p: &Path| p.display().to_string();
        json!({ "tls": {
            "root_ca_certificate": s(&self.ca),
            "listen_certificate": s(&self.cert),
            "listen_private_key": s(&self.key),
            "connect_certificate": s(&self.cert),
            "connect_private_key": s(&self.key),
            "enable_mtls": true,
            "verify_name_on_connect": true,
        }})
    }
}

fn base(mode: &str, listen: &[String], connect: &[String], creds: &Credentials) -> Value {
    json!({
        "mode": mode,
        "listen": { "endpoints": listen },
        // A client retries its router forever instead of failing at start
        // (compose starts containers in any order; routers restart), every
        // 250 ms at first and at most every second, so a restarted router
        // is found again within a second (Zenoh's default backs off to 4 s).
        "connect": {
            "endpoints": connect, "timeout_ms": -1, "exit_on_failure": false,
            "retry": { "period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2 },
        },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "transport": { "link": creds.link() },
    })
}

/// A router: listens (and connects, for an on-board router's uplink)
/// over TLS, with this access control.
pub fn router(listen: &[String], connect: &[String], creds: &Credentials, access_control: Value) -> Value {
    let mut config = base("router", listen, connect, creds);
    config["access_control"] = access_control;
    config
}

/// A client of one router.
pub fn client(connect: &[String], creds: &Credentials) -> Value {
    base("client", &[], connect, creds)
}
