//! grip's end-to-end tests, one binary: each of these files linked on its
//! own would be another link of zenoh, candle and MuJoCo's driver code,
//! the slowest step of a CI build. They start the workspace's binaries
//! (`grip_testkit::bins`), which `cargo nextest run --workspace` builds
//! first.

use grip_testkit::{etcd, ports};

mod chaos;
mod compose;
mod compose_etcd;
mod fleet;
mod logs;
mod monitoring;
mod page;
mod ros2;
mod scale;
mod security;
mod sim;
mod view;
