//! What the planner tests share: a loopback Zenoh session, waits on the
//! samples a test subscribed to, and a function-encoder model whose
//! prediction is known (a linear vehicle).
#![allow(dead_code, clippy::unwrap_used)]

use grip_fe::{Architecture, Checkpoint, Manifest, Model, Normalization};
use grip_proto::decode;
use grip_proto::msg::{PlanStatus, PlanSummary};
use grip_runtime::zenoh::{self, sample::Sample, Session};
use std::path::Path;
use std::time::Duration;

pub type Sub = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<Sample>>;

/// A peer session on its own loopback port, no scouting.
pub async fn session() -> Session {
    let config = zenoh::Config::from_json5(
        r#"{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:0"] }, scouting: { multicast: { enabled: false } } }"#,
    )
    .unwrap();
    zenoh::open(config).await.unwrap()
}

/// The next sample on `sub` that `pick` takes, within 10 s.
pub async fn wait_for_sample<T>(sub: &Sub, what: &str, mut pick: impl FnMut(&Sample) -> Option<T>) -> T {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let sample = tokio::time::timeout_at(deadline, sub.recv_async()).await.unwrap_or_else(|_| panic!("timed out waiting for {what}"));
        if let Some(t) = pick(&sample.unwrap()) {
            return t;
        }
    }
}

/// The next payload on `sub` that `pick` takes, within 10 s.
pub async fn wait_for<T>(sub: &Sub, what: &str, mut pick: impl FnMut(&[u8]) -> Option<T>) -> T {
    wait_for_sample(sub, what, |s| pick(&s.payload().to_bytes())).await
}

/// The next plan summary with status `want`, within 10 s.
pub async fn wait_status(plans: &Sub, want: PlanStatus) -> PlanSummary {
    wait_for(plans, &format!("{want:?}"), |b| decode::<PlanSummary>(b).ok().filter(|p| p.status == want)).await
}

/// No hidden layer, so each MLP is linear. The vehicle part, in the
/// step's body frame: dpose/dt = (vx, vy, wz), first-order motors
/// (tau 0.25 s for speed, 0.15 s for yaw rate, as the grass skid-steer
/// plant) and lateral damping. `average`: the vehicle is the average
/// function (and the one basis is zero); otherwise it is the basis, and
/// alpha = [1] is needed to move.
pub fn linear_vehicle(average: bool) -> Model {
    let arch = Architecture { average_function: average, ..Architecture::function_encoder(6, 2, 1, &[]) };
    let mut model = Model::zeros(arch).unwrap();
    let vehicle = if average { &mut model.average.as_mut().unwrap().layers[0] } else { &mut model.bases[0].layers[0] };
    // weight[input * 6 + output]; inputs [x, y, yaw, vx, vy, wz, u_lin, u_ang].
    for (input, output, w) in
        [(3, 0, 1.0), (4, 1, 1.0), (5, 2, 1.0), (6, 3, 4.0), (3, 3, -4.0), (4, 4, -7.0), (7, 5, 1.0 / 0.15), (5, 5, -1.0 / 0.15)]
    {
        vehicle.weight[input * 6 + output] = w;
    }
    model
}

pub fn save(model: Model, dir: &Path) -> Checkpoint {
    let manifest = Manifest { normalization: Normalization::identity(&model.arch), ..Manifest::for_model(&model, 0.1, vec![1e-4; 6]) };
    let checkpoint = Checkpoint::new(model, manifest).unwrap();
    checkpoint.save(dir).unwrap();
    checkpoint
}
