//! Function-encoder training (Ingebrand et al.; Ward et al. section III):
//! per batch, each function's coefficients come from least squares on its
//! example points, and the loss is the prediction error on its query points,
//! so gradients flow through the solve into every basis.

use crate::config::{Progress, TrainConfig};
use crate::optim::ClippedAdam;
use crate::samples::{check_inputs, mean_square_target, normalization, Batch, FunctionData};
use crate::solve::spd_solve;
use crate::stacked::{to_model, Rows, Stacked, Trunk};
use crate::{TrainError, Trained};
use candle_core::{Device, Result as CResult, Tensor};
use grip_fe::{Architecture, Model, ModelKind, NormalEquations, Normalization, PhiWorkspace};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Loss terms of one batch.
#[derive(Debug)]
pub struct FeLoss {
    /// The scalar to backpropagate: query MSE, basis-norm regulariser and
    /// (with one) the average function's MSE, all relative to the mean squared target.
    pub total: Tensor,
    /// Query MSE relative to the mean squared target.
    pub relative_mse: f64,
}

/// Everything the FE loss needs besides the data.
#[derive(Debug)]
pub struct FeNet {
    /// The k basis MLPs.
    pub bases: Stacked,
    /// The average function (one MLP), if the architecture has one; the
    /// bases then fit what it leaves.
    pub average: Option<Stacked>,
    /// Mean squared target: every loss is divided by it.
    pub y_scale: f64,
    /// Ridge on the Gram matrix: coefficients solve `(G + lambda I) alpha = F`.
    pub lambda: f64,
    /// Weight of the basis-norm regulariser ([`TrainConfig::basis_norm_weight`]).
    pub basis_norm_weight: f64,
}

impl FeNet {
    /// Loss over `functions` functions laid out function-major in `batch`,
    /// each `ne` example rows followed by `nq` query rows.
    pub fn loss(&self, batch: &Batch, functions: usize, ne: usize, nq: usize, n: usize, m: usize) -> CResult<FeLoss> {
        let k = self.bases.count;
        let rows = Rows::new(&self.bases, &batch.x, &batch.u, &batch.dt, n, m)?;
        let y = Tensor::from_slice(&batch.y, (rows.count, n), &Device::Cpu)?;
        let scale = 1.0 / self.y_scale;
        let (target, avg_loss) = match &self.average {
            Some(avg) => {
                let a = avg.increment(&rows)?.squeeze(0)?;
                let l = a.sub(&y)?.sqr()?.mean_all()?.affine(scale, 0.0)?;
                (y.sub(&a)?, Some(l))
            }
            None => (y, None),
        };
        let per = ne + nq;
        let phi = self.bases.increment(&rows)?.permute((1, 2, 0))?.contiguous()?.reshape((functions, per, n, k))?;
        let phi_e = phi.narrow(1, 0, ne)?.reshape((functions, ne * n, k))?;
        let phi_q = phi.narrow(1, ne, nq)?.reshape((functions, nq * n, k))?;
        let t = target.reshape((functions, per, n))?;
        let t_e = t.narrow(1, 0, ne)?.reshape((functions, ne * n, 1))?;
        let t_q = t.narrow(1, ne, nq)?.reshape((functions, nq * n, 1))?;
        let phi_e_t = phi_e.transpose(1, 2)?.contiguous()?;
        let gram = phi_e_t.matmul(&phi_e)?.affine(1.0 / ne as f64, 0.0)?;
        let f = phi_e_t.matmul(&t_e)?.affine(1.0 / ne as f64, 0.0)?;
        let eye = Tensor::eye(k, candle_core::DType::F32, &Device::Cpu)?.unsqueeze(0)?;
        let alpha = spd_solve(&gram.broadcast_add(&eye.affine(self.lambda, 0.0)?)?, &f)?;
        let mse = phi_q.matmul(&alpha)?.sub(&t_q)?.sqr()?.mean_all()?.affine(scale, 0.0)?;
        // Basis norms relative to the data's: keeps alpha O(1) and the
        // bases from collapsing or exploding (a scale the LS cannot fix).
        let diag = gram.broadcast_mul(&eye)?.sum(2)?.affine(scale / n as f64, -1.0)?;
        let norm_reg = diag.sqr()?.mean_all()?.affine(self.basis_norm_weight, 0.0)?;
        let relative_mse = f64::from(mse.to_scalar::<f32>()?);
        let mut total = mse.add(&norm_reg)?;
        if let Some(l) = avg_loss {
            total = total.add(&l)?;
        }
        Ok(FeLoss { total, relative_mse })
    }
}

/// Draws `functions` functions and their example/query rows into `batch`.
pub fn sample_fe_batch(data: &[FunctionData], functions: usize, ne: usize, nq: usize, rng: &mut impl Rng, batch: &mut Batch) {
    batch.clear();
    for _ in 0..functions {
        let f = &data[rng.random_range(0..data.len())];
        batch.sample_rows(f, ne + nq, rng);
    }
}

/// Freshly initialised bases and average function; with a shared trunk
/// (returned too, for its variables) both hold it in front of their heads.
pub fn fe_networks(arch: &Architecture, norm: &Normalization, rng: &mut impl Rng) -> CResult<(Stacked, Option<Stacked>, Option<Trunk>)> {
    let mut bases = Stacked::random(arch, norm, arch.num_basis, rng)?;
    let mut average = if arch.average_function { Some(Stacked::random(arch, norm, 1, rng)?) } else { None };
    let trunk = if arch.shared_trunk { Some(Trunk::random(arch, rng)?) } else { None };
    if let Some(t) = &trunk {
        bases = bases.with_trunk(t.clone());
        average = average.map(|a| a.with_trunk(t.clone()));
    }
    Ok((bases, average, trunk))
}

/// Trains a function encoder; keeps the weights with the best validation
/// loss (or the last ones without validation data).
pub fn train_function_encoder(
    arch: &Architecture,
    config: &TrainConfig,
    train: &[FunctionData],
    validation: &[FunctionData],
    progress: &mut dyn FnMut(&Progress),
) -> Result<Trained, TrainError> {
    check_inputs(arch, ModelKind::FunctionEncoder, config, train, validation)?;
    let norm = normalization(arch, train)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let (bases, average, trunk) = fe_networks(arch, &norm, &mut rng)?;
    let net =
        FeNet { bases, average, y_scale: mean_square_target(train), lambda: config.lambda, basis_norm_weight: config.basis_norm_weight };
    let mut vars = net.bases.vars();
    if let Some(a) = &net.average {
        vars.extend(a.vars());
    }
    if let Some(t) = &trunk {
        vars.extend(t.vars());
    }
    let mut opt = ClippedAdam::new(vars, config.learning_rate, config.grad_clip)?;
    let (b, ne, nq) = (config.functions_per_batch, config.example_points, config.query_points);
    let (n, m) = (arch.state_dim, arch.control_dim);
    let mut batch = Batch::default();
    let val_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5eed);
    let mut best: Option<(f64, Model)> = None;
    let mut history = Vec::new();
    for step in 1..=config.steps {
        sample_fe_batch(train, b, ne, nq, &mut rng, &mut batch);
        let loss = net.loss(&batch, b, ne, nq, n, m)?;
        let mut grads = loss.total.backward()?;
        opt.step(&mut grads)?;
        let validate = step % config.validate_every == 0 || step == config.steps;
        let mut val = None;
        if validate {
            let source = if validation.is_empty() { train } else { validation };
            // Fixed seed: every validation sees the same points.
            let mut r = val_rng.clone();
            sample_fe_batch(source, source.len().max(b), ne, nq, &mut r, &mut batch);
            let v = net.loss(&batch, source.len().max(b), ne, nq, n, m)?.relative_mse;
            val = Some(v);
            history.push((step, loss.relative_mse, v));
            if best.as_ref().is_none_or(|(bv, _)| v < *bv) {
                best = Some((v, to_model(arch, &norm, &net.bases, net.average.as_ref())?));
            }
        }
        progress(&Progress { model: "fe", step, total: config.steps, loss: loss.relative_mse, validation: val });
    }
    let (best_val, model) = best.ok_or_else(|| TrainError::Config("no validation happened".into()))?;
    let source = if validation.is_empty() { train } else { validation };
    let residual_variance = fe_residual_variance(&model, source, ne, config.lambda, config.seed)?;
    Ok(Trained { model, best_validation: best_val, history, residual_variance, y_scale: net.y_scale })
}

/// Per-dimension variance of y - average - Phi alpha, alpha fitted by least
/// squares on `ne` points of each function and scored on the rest: the
/// calibrated measurement noise for RLS.
pub fn fe_residual_variance(model: &Model, functions: &[FunctionData], ne: usize, lambda: f64, seed: u64) -> Result<Vec<f64>, TrainError> {
    let (n, k) = (model.state_dim(), model.num_basis());
    let mut ws = PhiWorkspace::new(model);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xfe);
    let (mut phi, mut avg, mut target) = (vec![0f32; n * k], vec![0f32; n], vec![0f32; n]);
    let (mut sum_sq, mut count) = (vec![0f64; n], 0usize);
    for f in functions {
        let mut ne_eq = NormalEquations::new(k, n);
        let fit: Vec<usize> = (0..ne.min(f.len())).map(|_| rng.random_range(0..f.len())).collect();
        for &r in &fit {
            let (x, u, dt, y) = f.row(r);
            model.phi(x, u, dt, &mut ws, &mut phi)?;
            model.average_increment(x, u, dt, &mut ws, &mut avg)?;
            target.iter_mut().enumerate().for_each(|(i, t)| *t = y[i] - avg[i]);
            ne_eq.add(&phi, &target)?;
        }
        let alpha = ne_eq.solve(lambda)?;
        for r in (0..f.len()).step_by((f.len() / 500).max(1)) {
            let (x, u, dt, y) = f.row(r);
            model.phi(x, u, dt, &mut ws, &mut phi)?;
            model.average_increment(x, u, dt, &mut ws, &mut avg)?;
            for i in 0..n {
                let pred = f64::from(avg[i]) + (0..k).map(|j| f64::from(phi[i * k + j]) * alpha[j]).sum::<f64>();
                sum_sq[i] += (f64::from(y[i]) - pred).powi(2);
            }
            count += 1;
        }
    }
    Ok(sum_sq.iter().map(|s| (s / count.max(1) as f64).max(1e-12)).collect())
}
