//! The autodiff pass is right (finite differences) and agrees with the fast
//! inference path of grip-fe (1e-5 relative).
#![allow(clippy::unwrap_used)]

use grip_fe::{Activation, Architecture, Integrator, PhiWorkspace};
use grip_train::fe::FeNet;
use grip_train::samples::{normalization, Batch, FunctionData};
use grip_train::stacked::{to_model, Rows};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn arch(activation: Activation, average: bool) -> Architecture {
    Architecture { activation, average_function: average, ..Architecture::function_encoder(2, 1, 3, &[6, 5]) }
}

fn data(rng: &mut ChaCha8Rng, functions: usize, rows: usize) -> Vec<FunctionData> {
    (0..functions)
        .map(|f| {
            let mut d = FunctionData::new(format!("f{f}"), 2, 1);
            for _ in 0..rows {
                let x = [rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32)];
                let u = [rng.random_range(-1.0..1.0f32)];
                let y = [0.1 * x[1], 0.1 * (-(f as f32 + 1.0) * x[0] + u[0])];
                d.push(&x, &u, 0.1, &y);
            }
            d
        })
        .collect()
}

/// The variants: RK4 or Euler, separate MLPs or a shared trunk.
fn variants(a: Architecture) -> [Architecture; 3] {
    [
        a.clone(),
        Architecture { integrator: Integrator::Euler, ..a.clone() },
        Architecture { integrator: Integrator::Euler, shared_trunk: true, ..a },
    ]
}

#[test]
fn fe_loss_gradient_matches_finite_differences() {
    for a in variants(arch(Activation::Tanh, true)) {
        fe_loss_gradient_matches_finite_differences_for(a);
    }
    // RK4 through a shared trunk: each stage's states differ per basis.
    fe_loss_gradient_matches_finite_differences_for(Architecture { shared_trunk: true, ..arch(Activation::Tanh, true) });
}

fn fe_loss_gradient_matches_finite_differences_for(a: Architecture) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let fns = data(&mut rng, 2, 12);
    let norm = normalization(&a, &fns).unwrap();
    let (bases, average, trunk) = grip_train::fe::fe_networks(&a, &norm, &mut rng).unwrap();
    assert_eq!(trunk.is_some(), a.shared_trunk);
    let net = FeNet { bases, average, y_scale: 1e-2, lambda: 1e-3, basis_norm_weight: 0.1 };
    let mut batch = Batch::default();
    for f in &fns {
        for r in 0..12 {
            batch.push_row(f, r);
        }
    }
    let loss = |net: &FeNet| f64::from(net.loss(&batch, 2, 6, 6, 2, 1).unwrap().total.to_scalar::<f32>().unwrap());
    let grads = net.loss(&batch, 2, 6, 6, 2, 1).unwrap().total.backward().unwrap();
    let mut vars = net.bases.vars();
    vars.extend(net.average.as_ref().unwrap().vars());
    vars.extend(trunk.iter().flat_map(|t| t.vars()));
    let mut checked = 0;
    for v in &vars {
        let g = grads.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let shape = v.as_tensor().shape().clone();
        let orig = v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        for idx in (0..orig.len()).step_by(3) {
            let eps = 2e-3f32;
            let set = |delta: f32| {
                let mut w = orig.clone();
                w[idx] += delta;
                v.set(&candle_core::Tensor::from_vec(w, shape.clone(), &candle_core::Device::Cpu).unwrap()).unwrap();
                loss(&net)
            };
            let fd = (set(eps) - set(-eps)) / (2.0 * f64::from(eps));
            set(0.0);
            let ad = f64::from(g[idx]);
            let scale = fd.abs().max(ad.abs()).max(1e-2);
            assert!((fd - ad).abs() / scale < 0.03, "{a:?} weight {idx}: autodiff {ad} vs finite difference {fd}");
            checked += 1;
        }
    }
    assert!(checked > 20);
}

#[test]
fn training_forward_matches_fast_inference() {
    let shapes = [Activation::Tanh, Activation::Relu].map(|act| Architecture { hidden: vec![32, 32], ..arch(act, true) });
    let shared_rk4 = Architecture { shared_trunk: true, ..shapes[0].clone() };
    for a in shapes.into_iter().flat_map(variants).chain([shared_rk4]) {
        let act = a.activation;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let fns = data(&mut rng, 2, 50);
        let norm = normalization(&a, &fns).unwrap();
        let (bases, avg, _) = grip_train::fe::fe_networks(&a, &norm, &mut rng).unwrap();
        let avg = avg.unwrap();
        let model = to_model(&a, &norm, &bases, Some(&avg)).unwrap();
        assert_eq!(model.trunk.is_some(), a.shared_trunk);
        let f = &fns[0];
        let rows = Rows::new(&bases, &f.x, &f.u, &f.dt, 2, 1).unwrap();
        let inc = bases.increment(&rows).unwrap().to_vec3::<f32>().unwrap(); // [k][R][n]
        let avg_inc = avg.increment(&rows).unwrap().to_vec3::<f32>().unwrap();
        let mut ws = PhiWorkspace::new(&model);
        let (mut phi, mut out) = (vec![0f32; 6], vec![0f32; 2]);
        let mut worst = 0f32;
        for r in 0..f.len() {
            let (x, u, dt, _) = f.row(r);
            model.phi(x, u, dt, &mut ws, &mut phi).unwrap();
            model.average_increment(x, u, dt, &mut ws, &mut out).unwrap();
            for i in 0..2 {
                for j in 0..3 {
                    let (fast, train) = (phi[i * 3 + j], inc[j][r][i]);
                    worst = worst.max((fast - train).abs() / (train.abs().max(fast.abs()) + 1e-3));
                }
                worst = worst.max((out[i] - avg_inc[0][r][i]).abs() / (out[i].abs() + 1e-3));
            }
        }
        assert!(worst < 1e-5, "{act:?} {:?} trunk {}: worst relative difference {worst}", a.integrator, a.shared_trunk);
    }
}

#[test]
fn trainers_reject_bad_input_with_clear_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let a = arch(Activation::Tanh, false);
    let config = grip_train::TrainConfig { steps: 2, functions_per_batch: 2, example_points: 4, query_points: 4, ..Default::default() };
    let good = data(&mut rng, 2, 10);
    let err = |r: Result<grip_train::Trained, grip_train::TrainError>| r.unwrap_err().to_string();

    let mut nan = good.clone();
    nan[1].y[3] = f32::NAN;
    let e = err(grip_train::fe::train_function_encoder(&a, &config, &nan, &[], &mut |_| {}));
    assert!(e.contains("\"f1\"") && e.contains("NaN"), "{e}");

    let wrong = vec![FunctionData::new("short", 3, 1)];
    let e = err(grip_train::fe::train_function_encoder(&a, &config, &wrong, &[], &mut |_| {}));
    assert!(e.contains("dims"), "{e}");

    let bad_config = grip_train::TrainConfig { learning_rate: -1.0, ..config.clone() };
    let e = err(grip_train::fe::train_function_encoder(&a, &bad_config, &good, &[], &mut |_| {}));
    assert!(e.contains("learning_rate"), "{e}");

    let e = err(grip_train::node::train_neural_ode(&a, &config, &good, &[], &mut |_| {}));
    assert!(e.contains("NeuralOde"), "{e}");

    // And a good call trains, reporting every step.
    let mut steps = 0;
    let trained = grip_train::fe::train_function_encoder(&a, &config, &good, &[], &mut |_| steps += 1).unwrap();
    assert_eq!(steps, 2);
    assert_eq!(trained.residual_variance.len(), 2);
}
