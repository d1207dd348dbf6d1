//! The fast paths (single-sample kernels in both ISAs, GEMM batches) agree
//! with the scalar reference, and checkpoints round-trip bit for bit.
#![allow(clippy::unwrap_used)]

use grip_fe::{
    Activation, Architecture, BatchKernel, BatchWorkspace, Checkpoint, Integrator, Isa, Manifest, Model, ModelKind, PhiWorkspace, TanhForm,
};

fn lcg(seed: &mut u64) -> f32 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*seed >> 33) as f32 / (1u64 << 31) as f32) * 2.0 - 1.0
}

fn random_model(arch: Architecture, seed: u64) -> Model {
    let mut s = seed;
    let mut m = Model::zeros(arch).unwrap();
    for mlp in m.mlps_mut() {
        for layer in &mut mlp.layers {
            let scale = 1.5 / (layer.inputs as f32).sqrt();
            layer.weight.iter_mut().for_each(|w| *w = lcg(&mut s) * scale);
            layer.bias.iter_mut().for_each(|b| *b = lcg(&mut s) * 0.1);
        }
    }
    let d = m.arch.input_dim();
    m.norm.input_mean = (0..d).map(|i| 0.1 * i as f32).collect();
    m.norm.input_std = (0..d).map(|i| 1.0 + 0.5 * i as f32).collect();
    m.norm.output_scale = (0..m.arch.state_dim).map(|i| 0.5 + i as f32).collect();
    m
}

fn arch(k: usize, hidden: Vec<usize>, activation: Activation, average: bool) -> Architecture {
    Architecture { hidden, activation, average_function: average, ..Architecture::function_encoder(6, 2, k, &[]) }
}

fn euler(a: Architecture) -> Architecture {
    Architecture { integrator: Integrator::Euler, ..a }
}

fn trunk(a: Architecture) -> Architecture {
    Architecture { shared_trunk: true, ..a }
}

fn rel_close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1e-3 + a.abs().max(b.abs()))
}

#[test]
fn phi_matches_reference_in_every_isa() {
    let shapes = [
        arch(3, vec![37, 19], Activation::Tanh, true),
        arch(3, vec![64, 64], Activation::Relu, true),
        arch(3, vec![5], Activation::Tanh, true),
        euler(arch(3, vec![37, 19], Activation::Tanh, true)),
        trunk(arch(3, vec![37, 19], Activation::Tanh, true)),
        trunk(euler(arch(3, vec![24], Activation::Relu, true))),
    ];
    for shape in shapes {
        let model = random_model(shape, 7);
        let x = [0.3, -0.2, 0.1, 1.0, -0.5, 0.2];
        let u = [0.8, -0.3];
        let dt = 0.1;
        for isa in Isa::available() {
            let mut ws = PhiWorkspace::with_isa(&model, isa);
            let mut phi = vec![0.0; 6 * 3];
            model.phi(&x, &u, dt, &mut ws, &mut phi).unwrap();
            for (j, mlp) in model.bases.iter().enumerate() {
                let reference = model.increment_reference(mlp, &x, &u, dt);
                for i in 0..6 {
                    assert!(
                        rel_close(phi[i * 3 + j], reference[i], 1e-5),
                        "{isa:?} basis {j} dim {i}: {} vs {}",
                        phi[i * 3 + j],
                        reference[i]
                    );
                }
            }
            let mut avg = vec![0.0; 6];
            model.average_increment(&x, &u, dt, &mut ws, &mut avg).unwrap();
            let reference = model.increment_reference(model.average.as_ref().unwrap(), &x, &u, dt);
            assert!(avg.iter().zip(&reference).all(|(a, b)| rel_close(*a, *b, 1e-5)));
        }
    }
}

#[test]
fn batch_matches_single_sample_with_every_kernel() {
    let rk4 = arch(4, vec![32, 32], Activation::Tanh, true);
    for shape in [rk4.clone(), euler(rk4.clone()), trunk(rk4.clone()), trunk(euler(rk4))] {
        batch_matches_single_sample(random_model(shape, 11));
    }
}

fn batch_matches_single_sample(model: Model) {
    let rows = 37;
    let mut s = 5u64;
    let xs: Vec<f32> = (0..rows * 6).map(|_| lcg(&mut s)).collect();
    let us: Vec<f32> = (0..rows * 2).map(|_| lcg(&mut s)).collect();
    let dts: Vec<f32> = (0..rows).map(|r| 0.05 + 0.001 * r as f32).collect();
    let alpha = [0.5, -1.0, 0.25, 2.0];
    for kernel in [BatchKernel::Fastest, BatchKernel::Lanes, BatchKernel::Tiles, BatchKernel::Gemm] {
        let mut bws = BatchWorkspace::with_kernel(&model, 64, kernel);
        let mut out = vec![0.0; rows * 6];
        model.predict_batch(&alpha, &xs, &us, &dts, &mut bws, &mut out).unwrap();
        let mut phib = vec![0.0; rows * 6 * 4];
        model.phi_batch(&xs, &us, &dts, &mut bws, &mut phib).unwrap();
        let mut ws = PhiWorkspace::new(&model);
        let (mut phi, mut single) = (vec![0.0; 24], vec![0.0; 6]);
        for r in 0..rows {
            model.predict_increment(&alpha, &xs[r * 6..r * 6 + 6], &us[r * 2..r * 2 + 2], dts[r], &mut ws, &mut phi, &mut single).unwrap();
            for i in 0..6 {
                assert!(rel_close(out[r * 6 + i], single[i], 1e-5), "{kernel:?} row {r} dim {i}");
            }
            // Relative to the row's largest entry: an entry is the last layer's dot
            // product, which can cancel to far below its terms, each kernel
            // summing in its own order.
            let block = &phib[r * 24..(r + 1) * 24];
            let scale = block.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
            for (a, b) in phi.iter().zip(block) {
                assert!((a - b).abs() <= 1e-5 * scale, "{kernel:?} row {r}: {a} vs {b} (scale {scale})");
            }
        }
    }
}

/// Every edge of the lanes kernel's tiles on every path the machine runs
/// (1 to 4 row vectors: 16, 32, 48 and 64 rows on AVX-512, 8 to 32 in
/// eight lanes, one more and one fewer), no
/// hidden layer, ReLU, widths that are not whole blocks of 8, bases whose
/// alpha is 0: the same increments as the layer-at-a-time kernel.
#[test]
fn the_lanes_kernel_agrees_with_the_tiles_on_every_tile_edge() {
    let shapes = [
        arch(3, vec![16, 16], Activation::Tanh, true),
        arch(2, vec![], Activation::Tanh, true),
        arch(5, vec![13, 29, 7], Activation::Relu, false),
        arch(8, vec![128, 128], Activation::Tanh, true),
        euler(arch(4, vec![32, 32], Activation::Tanh, true)),
        trunk(arch(3, vec![16, 16], Activation::Tanh, true)),
        // The collapsed head: one trunk evaluation for every basis.
        trunk(euler(arch(8, vec![128, 128], Activation::Tanh, true))),
        trunk(euler(arch(5, vec![13, 29, 7], Activation::Relu, false))),
    ];
    for (s, shape) in shapes.into_iter().enumerate() {
        let model = random_model(shape, 20 + s as u64);
        let k = model.arch.num_basis;
        let alpha: Vec<f32> = (0..k).map(|j| if j == 1 { 0.0 } else { 0.3 * j as f32 - 0.5 }).collect();
        for (rows, isa) in [1, 7, 8, 9, 15, 16, 17, 23, 24, 25, 31, 32, 33, 47, 48, 49, 63, 64, 65, 100, 130]
            .into_iter()
            .flat_map(|rows| Isa::available().map(move |isa| (rows, isa)))
        {
            let mut seed = rows as u64;
            let xs: Vec<f32> = (0..rows * 6).map(|_| 2.0 * lcg(&mut seed)).collect();
            let us: Vec<f32> = (0..rows * 2).map(|_| 2.0 * lcg(&mut seed)).collect();
            let dts: Vec<f32> = (0..rows).map(|r| 0.1 + 0.002 * r as f32).collect();
            let mut want = vec![0.0; rows * 6];
            let mut tiles = BatchWorkspace::with_kernel(&model, rows, BatchKernel::Tiles);
            model.predict_batch(&alpha, &xs, &us, &dts, &mut tiles, &mut want).unwrap();
            let mut got = vec![f32::NAN; rows * 6];
            let mut lanes = BatchWorkspace::with_kernel(&model, rows, BatchKernel::Lanes).with_isa(isa);
            assert_eq!(lanes.isa(), isa);
            model.predict_batch(&alpha, &xs, &us, &dts, &mut lanes, &mut got).unwrap();
            // Relative to the batch's largest value: alpha-weighted bases cancel, so a small
            // output is the difference of larger terms, each rounded in its own order.
            let scale = want.iter().fold(1e-3f32, |a, w| a.max(w.abs()));
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!((g - w).abs() <= 2e-5 * scale, "{isa}, shape {s}, {rows} rows, [{i}]: {g} vs {w} (scale {scale})");
            }
        }
    }
}

/// Several coefficient draws in one batch (row r under draw r % d, as
/// MPPI over the coefficients' uncertainty rolls out): each row predicts
/// as the same row does with its draw alone, on every kernel and path,
/// the collapsed shared-trunk head included, with a basis whose alpha is 0
/// in one draw only and one that is 0 in all.
#[test]
fn each_row_takes_its_own_draw_of_alpha_on_every_kernel() {
    let shapes = [
        arch(3, vec![16, 16], Activation::Tanh, true),
        arch(5, vec![13, 29, 7], Activation::Relu, false),
        trunk(euler(arch(4, vec![32, 32], Activation::Tanh, true))),
    ];
    let kernels = Isa::available()
        .map(|isa| (BatchKernel::Lanes, isa))
        .chain([(BatchKernel::Tiles, Isa::detect()), (BatchKernel::Gemm, Isa::detect())])
        .collect::<Vec<_>>();
    for (s, shape) in shapes.into_iter().enumerate() {
        let model = random_model(shape, 40 + s as u64);
        let k = model.arch.num_basis;
        for draws in [2usize, 3, 5] {
            let alpha: Vec<f32> = (0..draws * k)
                .map(|i| {
                    let (d, j) = (i / k, i % k);
                    if j == 1 || (j == 0 && d == 1) {
                        0.0
                    } else {
                        0.4 * j as f32 - 0.3 * d as f32 - 0.2
                    }
                })
                .collect();
            for rows in [1, 7, 17, 33, 65, 130] {
                let mut seed = (rows * 7 + draws) as u64;
                let xs: Vec<f32> = (0..rows * 6).map(|_| 2.0 * lcg(&mut seed)).collect();
                let us: Vec<f32> = (0..rows * 2).map(|_| 2.0 * lcg(&mut seed)).collect();
                let dts = vec![0.1; rows];
                for &(kernel, isa) in &kernels {
                    let mut ws = BatchWorkspace::with_kernel(&model, rows, kernel).with_isa(isa);
                    let mut got = vec![f32::NAN; rows * 6];
                    model.predict_batch(&alpha, &xs, &us, &dts, &mut ws, &mut got).unwrap();
                    let mut alone = vec![0.0; rows * 6];
                    for d in 0..draws {
                        model.predict_batch(&alpha[d * k..(d + 1) * k], &xs, &us, &dts, &mut ws, &mut alone).unwrap();
                        let scale = alone.iter().fold(1e-3f32, |a, w| a.max(w.abs()));
                        for r in (d..rows).step_by(draws) {
                            for c in 0..6 {
                                let (g, w) = (got[r * 6 + c], alone[r * 6 + c]);
                                assert!(
                                    (g - w).abs() <= 1e-6 * scale,
                                    "{kernel:?} {isa}, shape {s}, {draws} draws, row {r} col {c}: {g} vs {w}"
                                );
                            }
                        }
                    }
                }
            }
        }
        let mut ws = BatchWorkspace::new(&model, 4);
        let mut out = vec![0.0; 24];
        for bad in [k + 1, 2 * k - 1, 0] {
            let err = model.predict_batch(&vec![0.5; bad], &[0.0; 24], &[0.0; 8], &[0.1; 4], &mut ws, &mut out).unwrap_err();
            assert!(err.to_string().contains("draws"), "{bad} coefficients: {err}");
        }
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let model = random_model(arch(2, vec![8], Activation::Relu, false), 3);
    let mut ws = PhiWorkspace::new(&model);
    let mut phi = vec![0.0; 12];
    let x = [0.0; 6];
    assert!(model.phi(&x[..5], &[0.0, 0.0], 0.1, &mut ws, &mut phi).is_err());
    assert!(model.phi(&x, &[0.0], 0.1, &mut ws, &mut phi).is_err());
    assert!(model.phi(&x, &[f32::NAN, 0.0], 0.1, &mut ws, &mut phi).is_err());
    assert!(model.phi(&x, &[0.0, 0.0], 0.0, &mut ws, &mut phi).is_err());
    assert!(model.phi(&x, &[0.0, 0.0], 0.1, &mut ws, &mut phi[..11]).is_err());
    let other = random_model(arch(2, vec![8], Activation::Relu, false), 3);
    let mut small = BatchWorkspace::new(&other, 2);
    let mut out = vec![0.0; 18];
    assert!(model.predict_batch(&[1.0, 1.0], &[0.0; 18], &[0.0; 6], &[0.1; 3], &mut small, &mut out).is_err());
}

/// The discrete-step basis is one evaluation: its increment is dt times
/// dx/dt at the start, and a quarter of RK4's cost shows in no kernel
/// evaluating more (each path agrees with this definition above).
#[test]
fn the_euler_increment_is_dt_times_the_derivative() {
    let model = random_model(euler(arch(2, vec![16, 16], Activation::Tanh, false)), 9);
    let (x, u, dt) = ([0.3, -0.2, 0.1, 1.0, -0.5, 0.2], [0.8, -0.3], 0.07);
    for mlp in &model.bases {
        let g = model.derivative_reference(mlp, &x, &u);
        let inc = model.increment_reference(mlp, &x, &u, dt);
        assert!(g.iter().zip(&inc).all(|(g, i)| (dt * g - i).abs() <= 1e-7 * g.abs().max(1.0)));
    }
    // And it is not the RK4 increment of the same weights.
    let rk4 = Model { arch: Architecture { integrator: Integrator::Rk4, ..model.arch.clone() }, ..model.clone() };
    let (a, b) = (model.increment_reference(&model.bases[0], &x, &u, 0.5), rk4.increment_reference(&rk4.bases[0], &x, &u, 0.5));
    assert!(a.iter().zip(&b).any(|(a, b)| (a - b).abs() > 1e-4), "{a:?} vs {b:?}");
}

/// A shared trunk's weights are one set: a change to it moves every
/// basis, and the model has the trunk's parameters once, not per basis.
#[test]
fn a_shared_trunk_is_shared() {
    let model = random_model(trunk(arch(3, vec![12, 10], Activation::Tanh, true)), 17);
    let a = &model.arch;
    assert_eq!(a.num_params(), (8 * 12 + 12) + (12 * 10 + 10) + 4 * (10 * 6 + 6));
    assert_eq!(model.params().len(), a.num_params());
    assert_eq!(model.with_params(&model.params()).unwrap(), model);
    assert!(model.bases.iter().all(|m| m.layers.len() == 1));
    let (x, u) = ([0.3, -0.2, 0.1, 1.0, -0.5, 0.2], [0.8, -0.3]);
    let mut moved = model.clone();
    moved.trunk.as_mut().unwrap().layers[1].bias[3] += 0.5;
    for (before, after) in model.bases.iter().zip(&moved.bases) {
        let (d0, d1) = (model.derivative_reference(before, &x, &u), moved.derivative_reference(after, &x, &u));
        assert!(d0.iter().zip(&d1).any(|(p, q)| (p - q).abs() > 1e-4), "{d0:?} {d1:?}");
    }
    // Refused where it cannot mean anything.
    assert!(Model::zeros(trunk(arch(2, vec![], Activation::Tanh, true))).is_err());
    let node = Architecture {
        kind: ModelKind::NeuralOde,
        num_basis: 1,
        average_function: false,
        ..trunk(arch(1, vec![8], Activation::Tanh, false))
    };
    assert!(Model::zeros(node).is_err());
    let mut missing = model.clone();
    missing.trunk = None;
    assert!(missing.validate().is_err());
}

/// RK4 is left out of the manifest, so checkpoints from before the field
/// keep their model id; Euler is written, read back, and changes the id.
#[test]
fn the_integrator_is_in_the_manifest_only_when_it_is_not_rk4() {
    let model = random_model(arch(2, vec![8], Activation::Tanh, true), 4);
    let (_, json) = Checkpoint::new(model.clone(), manifest(&model)).unwrap().encode().unwrap();
    assert!(!json.contains("integrator"), "{json}");
    let discrete = Model { arch: euler(model.arch.clone()), ..model.clone() };
    let ckpt = Checkpoint::new(discrete.clone(), manifest(&discrete)).unwrap();
    let (weights, json) = ckpt.encode().unwrap();
    assert!(json.contains("\"integrator\": \"euler\""), "{json}");
    let back = Checkpoint::decode(&weights, &json).unwrap();
    assert_eq!(back.model.arch.integrator, Integrator::Euler);
    assert_ne!(back.id(), Checkpoint::new(model.clone(), manifest(&model)).unwrap().id());
    // A shared trunk is written only when there is one, and round-trips.
    assert!(!json.contains("shared_trunk"));
    let shared = random_model(trunk(euler(arch(2, vec![8, 8], Activation::Tanh, true))), 6);
    let (w, j) = Checkpoint::new(shared.clone(), manifest(&shared)).unwrap().encode().unwrap();
    assert!(j.contains("\"shared_trunk\": true"), "{j}");
    assert_eq!(Checkpoint::decode(&w, &j).unwrap().model, shared);
    // Its weights are refused by a manifest without the trunk (wrong tensor count).
    let err = Checkpoint::decode(&w, &j.replace("\"shared_trunk\": true", "\"shared_trunk\": false")).unwrap_err().to_string();
    assert!(err.contains("tensors"), "{err}");
    let unknown = json.replace("\"euler\"", "\"midpoint\"");
    let err = Checkpoint::decode(&weights, &unknown).unwrap_err().to_string();
    assert!(err.contains("midpoint"), "{err}");
}

fn manifest(model: &Model) -> Manifest {
    Manifest {
        schema_version: 0,
        model_id: String::new(),
        architecture: model.arch.clone(),
        normalization: model.norm.clone(),
        dt: 0.1,
        residual_variance: vec![1e-4; model.arch.state_dim],
        // Floats that need every digit to round-trip: the id must survive.
        training: serde_json::json!({"steps": 3, "loss": [0.1 + 0.2, 1.0 / 3.0, 0.015552513301372528, 2.0f64.sqrt() * 1e-7]}),
        data: serde_json::json!({"generator": "test"}),
    }
}

#[test]
fn checkpoint_round_trips_bit_for_bit() {
    let model = random_model(arch(3, vec![16, 16], Activation::Tanh, true), 21);
    let ckpt = Checkpoint::new(model.clone(), manifest(&model)).unwrap();
    let dir = std::env::temp_dir().join(format!("grip-fe-ckpt-{}", std::process::id()));
    ckpt.save(&dir).unwrap();
    let back = Checkpoint::load(&dir).unwrap();
    assert_eq!(back.id(), ckpt.id());
    assert_eq!(back.model, model);
    let (x, u) = ([0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [0.7, 0.8]);
    let (mut p1, mut p2) = (vec![0.0; 18], vec![0.0; 18]);
    model.phi(&x, &u, 0.1, &mut PhiWorkspace::new(&model), &mut p1).unwrap();
    back.model.phi(&x, &u, 0.1, &mut PhiWorkspace::new(&back.model), &mut p2).unwrap();
    assert_eq!(p1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), p2.iter().map(|v| v.to_bits()).collect::<Vec<_>>());

    // A different model has a different id; a tampered file is refused.
    let mut other = model.clone();
    other.bases[0].layers[0].bias[0] += 1e-3;
    assert_ne!(Checkpoint::new(other.clone(), manifest(&other)).unwrap().id(), ckpt.id());
    let (weights, json) = ckpt.encode().unwrap();
    let tampered = json.replace("\"steps\": 3", "\"steps\": 4");
    let err = Checkpoint::decode(&weights, &tampered).unwrap_err().to_string();
    assert!(err.contains("model id mismatch"), "{err}");
    let mut bad_weights = weights.clone();
    let last = bad_weights.len() - 1;
    bad_weights[last] ^= 1;
    assert!(Checkpoint::decode(&bad_weights, &json).is_err());
    assert!(Checkpoint::decode(&weights[..10], &json).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The lanes kernel works through raw pointers: a model whose layers do not
/// match its architecture (the fields are public) is refused, not read
/// past its buffers.
#[test]
fn the_lanes_kernel_refuses_a_malformed_model() {
    for isa in Isa::available() {
        the_lanes_kernel_refuses_a_malformed_model_on(isa);
    }
}

fn the_lanes_kernel_refuses_a_malformed_model_on(isa: Isa) {
    let good = random_model(arch(2, vec![16, 16], Activation::Tanh, true), 5);
    let (xs, us, dts) = (vec![0.1; 20 * 6], vec![0.2; 20 * 2], vec![0.1; 20]);
    let mut out = vec![0.0; 20 * 6];
    assert!(grip_fe::lanes::predict_on(isa, &good, &[0.5, 0.5], &xs, &us, &dts, grip_fe::TanhForm::Training, &mut out).is_some());
    let mut wide = good.clone();
    wide.bases[1].layers[0] = grip_fe::Layer::zeros(8, 40);
    wide.bases[1].layers[1] = grip_fe::Layer::zeros(40, 16);
    let mut short_bias = good.clone();
    short_bias.bases[0].layers[2].bias.pop();
    let mut short_norm = good.clone();
    short_norm.norm.input_std.pop();
    // With a shared trunk: a trunk layer wider than the architecture, and
    // heads of two shapes (the collapsed head sums them element by element).
    let shared = random_model(trunk(euler(arch(2, vec![16, 16], Activation::Tanh, true))), 5);
    assert!(grip_fe::lanes::predict_on(isa, &shared, &[0.5, 0.5], &xs, &us, &dts, grip_fe::TanhForm::Training, &mut out).is_some());
    let mut wide_trunk = shared.clone();
    wide_trunk.trunk.as_mut().unwrap().layers[1] = grip_fe::Layer::zeros(16, 40);
    let mut odd_head = shared.clone();
    odd_head.bases[1].layers[0] = grip_fe::Layer::zeros(12, 6);
    for bad in [wide, short_bias, short_norm, wide_trunk, odd_head] {
        assert!(grip_fe::lanes::predict_on(isa, &bad, &[0.5, 0.5], &xs, &us, &dts, grip_fe::TanhForm::Training, &mut out).is_none());
    }
    assert!(grip_fe::lanes::predict_on(isa, &good, &[0.5], &xs, &us, &dts, grip_fe::TanhForm::Training, &mut out).is_none());
}

/// The inference-only fast tanh moves a paper-size prediction by about its
/// own error (6.2e-5 a unit at most), not more, and it is what the lanes kernel runs
/// when asked.
#[test]
fn the_fast_tanh_moves_predictions_by_little() {
    let model = random_model(arch(8, vec![128, 128], Activation::Tanh, true), 31);
    let rows = 100;
    let mut seed = 3u64;
    let xs: Vec<f32> = (0..rows * 6).map(|_| 2.0 * lcg(&mut seed)).collect();
    let us: Vec<f32> = (0..rows * 2).map(|_| 2.0 * lcg(&mut seed)).collect();
    let dts = vec![0.1; rows];
    let alpha: Vec<f32> = (0..8).map(|j| 0.25 * j as f32 - 1.0).collect();
    let predict = |tanh, isa| {
        let mut ws = BatchWorkspace::with_kernel(&model, rows, BatchKernel::Lanes).with_tanh(tanh).with_isa(isa);
        let mut out = vec![0.0; rows * 6];
        model.predict_batch(&alpha, &xs, &us, &dts, &mut ws, &mut out).unwrap();
        out
    };
    for isa in Isa::available() {
        let (training, fast) = (predict(TanhForm::Training, isa), predict(TanhForm::Fast, isa));
        let scale = training.iter().fold(0f32, |m, v| m.max(v.abs()));
        let worst = training.iter().zip(&fast).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(worst > 0.0, "{isa}: the fast form was not evaluated");
        assert!(worst <= 1e-4 * scale, "{isa}: moved by {worst} (scale {scale})");
    }
}
