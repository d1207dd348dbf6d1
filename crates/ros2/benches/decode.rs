//! Decoding ROS 2 odometry as ingest and the planner do: CDR to
//! `Ros2Odometry`, and all the way to a checked grip `Odometry`
//! (`convert::odometry`). Goal: >= 1 M messages/s on one core.
//! `cargo bench -p grip-ros2 --bench decode`; figures in docs/benchmarks.md.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use grip_ros2::cdr::{self, Ros2Odometry, Stamp};
use grip_ros2::convert;
use std::hint::black_box;

fn odometry() -> Vec<u8> {
    cdr::encode_odometry(&Ros2Odometry {
        stamp: Stamp { sec: 1_700_000_000, nanosec: 250_000_000 },
        frame_id: "odom".into(),
        child_frame_id: "base_link".into(),
        position: [1.5, -2.0, 0.0],
        orientation: cdr::yaw_quaternion(0.4),
        pose_covariance: [0.01; 36],
        linear: [0.8, 0.0, 0.0],
        angular: [0.0, 0.0, 0.3],
        twist_covariance: [0.01; 36],
    })
}

fn bench(c: &mut Criterion) {
    let bytes = odometry();
    let mut g = c.benchmark_group("ros2_odometry");
    g.throughput(Throughput::Elements(1));
    g.bench_function("cdr_decode", |b| b.iter(|| cdr::decode_odometry(black_box(&bytes))));
    g.bench_function("to_grip_checked", |b| b.iter(|| convert::odometry("robot-a", "/robot_a/odom", black_box(&bytes), 7)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
