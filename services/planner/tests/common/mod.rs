//! A function-encoder model whose prediction is known: a linear vehicle.
#![allow(dead_code, clippy::unwrap_used)]

use grip_fe::{Activation, Architecture, Checkpoint, Integrator, Manifest, Model, ModelKind, Normalization};
use std::path::Path;

/// No hidden layer, so each MLP is linear. The vehicle part, in the
/// step's body frame: dpose/dt = (vx, vy, wz), first-order motors
/// (tau 0.25 s for speed, 0.15 s for yaw rate, as the grass skid-steer
/// plant) and lateral damping. `average`: the vehicle is the average
/// function (and the one basis is zero); otherwise it is the basis, and
/// alpha = [1] is needed to move.
pub fn linear_vehicle(average: bool) -> Model {
    let arch = Architecture {
        kind: ModelKind::FunctionEncoder,
        state_dim: 6,
        control_dim: 2,
        num_basis: 1,
        hidden: vec![],
        activation: Activation::Tanh,
        average_function: average,
        integrator: Integrator::Rk4,
        shared_trunk: false,
    };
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
    let manifest = Manifest {
        schema_version: grip_proto::SCHEMA_VERSION,
        model_id: String::new(),
        normalization: Normalization::identity(&model.arch),
        architecture: model.arch.clone(),
        dt: 0.1,
        residual_variance: vec![1e-4; 6],
        training: serde_json::Value::Null,
        data: serde_json::Value::Null,
    };
    let checkpoint = Checkpoint::new(model, manifest).unwrap();
    checkpoint.save(dir).unwrap();
    checkpoint
}
