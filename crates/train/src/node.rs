//! Static neural-ODE baseline: one MLP trained on all functions at once with
//! the one-step RK4 loss, its width chosen so its parameter count matches
//! the function encoder's.

use crate::config::{Progress, TrainConfig};
use crate::optim::ClippedAdam;
use crate::samples::{check_inputs, mean_square_target, normalization, Batch, FunctionData};
use crate::stacked::{Rows, Stacked};
use crate::{TrainError, Trained};
use candle_core::{Device, Result as CResult, Tensor};
use grip_fe::{Architecture, Mlp, Model, ModelKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A one-MLP architecture of `kind` whose hidden widths (same depth as the
/// FE's) make its parameter count closest to the whole FE's.
pub fn matched_architecture(fe: &Architecture, kind: ModelKind) -> Architecture {
    let target = fe.num_params();
    let candidate = |w: usize| Architecture {
        kind,
        num_basis: 1,
        average_function: false,
        shared_trunk: false,
        hidden: vec![w; fe.hidden.len()],
        ..fe.clone()
    };
    let width = (1..=4096).min_by_key(|&w| candidate(w).num_params().abs_diff(target)).unwrap_or(1);
    candidate(width)
}

/// Relative one-step MSE of a single-MLP model on `batch`.
pub fn node_loss(net: &Stacked, batch: &Batch, n: usize, m: usize, y_scale: f64) -> CResult<Tensor> {
    let rows = Rows::new(net, &batch.x, &batch.u, &batch.dt, n, m)?;
    let y = Tensor::from_slice(&batch.y, (1, rows.count, n), &Device::Cpu)?;
    net.increment(&rows)?.sub(&y)?.sqr()?.mean_all()?.affine(1.0 / y_scale, 0.0)
}

/// Draws `rows` rows across all functions.
pub fn sample_pooled(data: &[FunctionData], rows: usize, rng: &mut impl Rng, batch: &mut Batch) {
    batch.clear();
    for _ in 0..rows {
        let f = &data[rng.random_range(0..data.len())];
        batch.push_row(f, rng.random_range(0..f.len()));
    }
}

pub(crate) fn single_model(arch: &Architecture, norm: &grip_fe::Normalization, net: &Stacked) -> CResult<Model> {
    let mut model = Model::zeros(arch.clone()).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
    model.norm = norm.clone();
    let mut refs: Vec<&mut Mlp> = model.bases.iter_mut().collect();
    net.write_into(&mut refs)?;
    Ok(model)
}

/// Trains the static neural-ODE baseline: one MLP (`arch` of kind
/// `NeuralOde`, e.g. from [`matched_architecture`]) on rows pooled over all
/// functions, as many per step as the FE sees; keeps the weights with the
/// best validation loss (on `train` when `validation` is empty).
pub fn train_neural_ode(
    arch: &Architecture,
    config: &TrainConfig,
    train: &[FunctionData],
    validation: &[FunctionData],
    progress: &mut dyn FnMut(&Progress),
) -> Result<Trained, TrainError> {
    check_inputs(arch, ModelKind::NeuralOde, config, train, validation)?;
    let (n, m) = (arch.state_dim, arch.control_dim);
    let norm = normalization(arch, train)?;
    let y_scale = mean_square_target(train);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed.wrapping_add(1));
    let net = Stacked::random(arch, &norm, 1, &mut rng)?;
    let mut opt = ClippedAdam::new(net.vars(), config.learning_rate, config.grad_clip)?;
    // Same number of rows per step as the FE sees.
    let rows = config.functions_per_batch * (config.example_points + config.query_points);
    let mut batch = Batch::default();
    let val_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x0de);
    let mut best: Option<(f64, Model)> = None;
    let mut history = Vec::new();
    for step in 1..=config.steps {
        sample_pooled(train, rows, &mut rng, &mut batch);
        let loss = node_loss(&net, &batch, n, m, y_scale)?;
        let mut grads = loss.backward()?;
        opt.step(&mut grads)?;
        let l = f64::from(loss.to_scalar::<f32>()?);
        let mut val = None;
        if step % config.validate_every == 0 || step == config.steps {
            let source = if validation.is_empty() { train } else { validation };
            sample_pooled(source, rows, &mut val_rng.clone(), &mut batch);
            let v = f64::from(node_loss(&net, &batch, n, m, y_scale)?.to_scalar::<f32>()?);
            val = Some(v);
            history.push((step, l, v));
            if best.as_ref().is_none_or(|(bv, _)| v < *bv) {
                best = Some((v, single_model(arch, &norm, &net)?));
            }
        }
        progress(&Progress { model: "node", step, total: config.steps, loss: l, validation: val });
    }
    let (best_validation, model) = best.ok_or_else(|| TrainError::Config("no validation happened".into()))?;
    Ok(Trained { model, best_validation, history, residual_variance: vec![], y_scale })
}
