#![allow(clippy::unwrap_used)]
use super::*;
use grip_fe::{Architecture, Manifest};
use grip_train::TrainConfig;

/// A small meta model and its checkpoint, with inner steps and rate chosen
/// so five steps visibly fit a constant offset (y_scale normalises the loss).
fn checkpoint(inner_learning_rate: f64) -> Arc<Checkpoint> {
    let arch = Architecture::single_network(ModelKind::Maml, 6, 2, &[16]);
    let model = Model::seeded_uniform(arch, 3).unwrap();
    let config = TrainConfig { inner_steps: 5, inner_learning_rate, ..TrainConfig::default() };
    let training = serde_json::json!({ "config": config, "y_scale": 1e-3 });
    let manifest = Manifest { training, ..Manifest::for_model(&model, 0.1, vec![0.0; 6]) };
    Arc::new(Checkpoint::new(model, manifest).unwrap())
}

/// The meta model's own prediction plus a constant offset: the "terrain"
/// the meta weights do not know.
fn transition(ck: &Checkpoint, seq: u64, offset: f64) -> Transition {
    let s = seq as f64;
    let state = vec![0.0, 0.0, 0.0, 0.5 + 0.3 * (0.7 * s).sin(), 0.05 * (0.3 * s).cos(), 0.4 * (0.5 * s).sin()];
    let control = vec![0.6 + 0.2 * (0.4 * s).cos(), 0.3 * (0.9 * s).sin()];
    let (x, u): (Vec<f32>, Vec<f32>) = (state.iter().map(|&v| v as f32).collect(), control.iter().map(|&v| v as f32).collect());
    let mut ws = PhiWorkspace::new(&ck.model);
    let (mut phi, mut inc) = (vec![0.0; 6], vec![0.0; 6]);
    ck.model.predict_increment(&[1.0], &x, &u, 0.1, &mut ws, &mut phi, &mut inc).unwrap();
    let next = state.iter().zip(&inc).map(|(a, d)| a + f64::from(*d) + offset).collect();
    Transition { schema_version: SCHEMA_VERSION, robot: "r".into(), seq, stamp: s * 0.1, dt: 0.1, state, control, next, terrain: None }
}

#[test]
fn adapting_lowers_the_error_on_a_terrain_the_meta_weights_do_not_know() {
    let ck = checkpoint(0.05);
    let mut a = RobotAdapter::new("r", ck.clone(), AdapterConfig { buffer: 20, every: 1 }).unwrap();
    let errors: Vec<f64> = (1..=30).map(|s| a.observe(&transition(&ck, s, 0.02)).unwrap().weights.prediction_error).collect();
    // The first prediction is the meta model's: off by the offset in all six dimensions.
    assert!((errors[0] - 6.0 * 0.02f64.powi(2)).abs() < 1e-6, "{}", errors[0]);
    let late = errors[20..].iter().sum::<f64>() / 10.0;
    assert!(late < 0.5 * errors[0], "error did not fall: {} -> {late}", errors[0]);
    assert_ne!(a.current(), &ck.model);
}

#[test]
fn the_published_weights_are_the_current_model_and_carry_the_transition() {
    let ck = checkpoint(0.05);
    let mut a = RobotAdapter::new("r", ck.clone(), AdapterConfig { buffer: 20, every: 2 }).unwrap();
    let first = a.observe(&transition(&ck, 1, 0.02)).unwrap();
    // every = 2: the first transition is remembered, not yet adapted on.
    assert!(!first.adapted);
    assert_eq!(first.weights.params, ck.model.params());
    let second = a.observe(&transition(&ck, 2, 0.02)).unwrap();
    assert!(second.adapted && !second.diverged);
    assert_eq!(ck.model.with_params(&second.weights.params).unwrap(), *a.current());
    let w = &second.weights;
    assert_eq!((w.seq, w.samples, w.steps, &w.model_id), (2, 2, 5, ck.id()));
    assert!((w.stamp - 0.3).abs() < 1e-12, "end of the transition: {}", w.stamp);
}

#[test]
fn bad_transitions_change_nothing() {
    let ck = checkpoint(0.05);
    let mut a = RobotAdapter::new("r", ck.clone(), AdapterConfig::default()).unwrap();
    a.observe(&transition(&ck, 5, 0.02)).unwrap();
    let before = a.current().clone();
    let mut other = transition(&ck, 6, 0.02);
    other.robot = "q".into();
    assert_eq!(a.observe(&other).unwrap_err().reason(), "wrong_robot");
    assert_eq!(a.observe(&transition(&ck, 5, 0.02)).unwrap_err().reason(), "stale_seq");
    assert_eq!(a.current(), &before);
    // The buffer did not take them either: the next one is its second sample.
    assert_eq!(a.observe(&transition(&ck, 6, 0.02)).unwrap().weights.samples, 2);
}

#[test]
fn a_diverging_step_keeps_the_last_good_weights() {
    // A learning rate that sends the weights to infinity.
    let ck = checkpoint(1e30);
    let mut a = RobotAdapter::new("r", ck.clone(), AdapterConfig::default()).unwrap();
    let step = a.observe(&transition(&ck, 1, 0.5)).unwrap();
    assert!(step.diverged && !step.adapted);
    assert_eq!(a.current(), &ck.model);
    assert!(step.weights.params.iter().all(|p| p.is_finite()));
}

#[test]
fn only_maml_checkpoints_and_positive_periods_are_accepted() {
    let ck = checkpoint(0.05);
    assert!(RobotAdapter::new("r", ck.clone(), AdapterConfig { buffer: 20, every: 0 }).is_err());
    assert!(RobotAdapter::new("r", ck.clone(), AdapterConfig { buffer: 0, every: 1 }).is_err());
    let mut fe = (*ck).clone();
    fe.model.arch.kind = ModelKind::FunctionEncoder;
    assert!(RobotAdapter::new("r", Arc::new(fe), AdapterConfig::default()).unwrap_err().contains("MAML"));
}
