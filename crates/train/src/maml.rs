//! MAML on the neural ODE (Finn et al. 2017), first-order: candle detaches
//! gradients during backprop by default, so the meta-gradient here is the
//! query-loss gradient at the adapted weights (FOMAML).
//! Inner loop: `inner_steps` SGD steps at `inner_learning_rate` on a task's
//! example points; all tasks of a batch adapt at once as stacked copies.

use crate::config::{Progress, TrainConfig};
use crate::node::single_model;
use crate::optim::ClippedAdam;
use crate::samples::{check_inputs, mean_square_target, normalization, Batch, FunctionData};
use crate::stacked::{Rows, Stacked};
use crate::{TrainError, Trained};
use candle_core::{Device, Result as CResult, Tensor};
use grip_fe::{Architecture, Model, ModelKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Sum over tasks of each task's relative MSE; `batch` holds `tasks` equal
/// task-major blocks and copy b of `net` sees only block b.
pub fn task_loss(net: &Stacked, batch: &Batch, tasks: usize, n: usize, m: usize, y_scale: f64) -> CResult<Tensor> {
    let (x0, rows) = Rows::blocks(net, &batch.x, &batch.u, &batch.dt, n, m, tasks)?;
    let y = Tensor::from_slice(&batch.y, (tasks, rows.count, n), &Device::Cpu)?;
    let inc = net.increment_from(&x0, &rows)?;
    inc.sub(&y)?.sqr()?.mean_keepdim((1, 2))?.sum_all()?.affine(1.0 / y_scale, 0.0)
}

/// `steps` plain SGD steps on every copy of `net`, in place.
pub fn adapt(net: &Stacked, batch: &Batch, tasks: usize, n: usize, m: usize, y_scale: f64, steps: usize, lr: f64) -> CResult<()> {
    for _ in 0..steps {
        let grads = task_loss(net, batch, tasks, n, m, y_scale)?.backward()?;
        for v in net.vars() {
            if let Some(g) = grads.get(v.as_tensor()) {
                v.set(&v.as_tensor().sub(&g.affine(lr, 0.0)?)?)?;
            }
        }
    }
    Ok(())
}

struct Tasks<'a> {
    arch: &'a Architecture,
    norm: &'a grip_fe::Normalization,
    config: &'a TrainConfig,
    y_scale: f64,
    support: Batch,
    query: Batch,
}

impl Tasks<'_> {
    /// Adapts copies of `meta` to freshly drawn tasks; returns the mean
    /// query loss and, per meta variable, the first-order meta-gradient.
    fn step(&mut self, meta: &Stacked, source: &[FunctionData], rng: &mut ChaCha8Rng) -> CResult<(f64, Vec<Tensor>)> {
        let c = self.config;
        let tasks = c.functions_per_batch;
        let (n, m) = (self.arch.state_dim, self.arch.control_dim);
        self.support.clear();
        self.query.clear();
        for _ in 0..tasks {
            let f = &source[rng.random_range(0..source.len())];
            self.support.sample_rows(f, c.example_points, rng);
            self.query.sample_rows(f, c.query_points, rng);
        }
        let copies = meta.repeat_slot(self.arch, self.norm, 0, tasks)?;
        adapt(&copies, &self.support, tasks, n, m, self.y_scale, c.inner_steps, c.inner_learning_rate)?;
        let q = task_loss(&copies, &self.query, tasks, n, m, self.y_scale)?;
        let grads = q.backward()?;
        let mut meta_grads = Vec::new();
        for v in copies.vars() {
            let g = grads.get(v.as_tensor()).ok_or_else(|| candle_core::Error::Msg("missing MAML gradient".into()))?;
            meta_grads.push(g.mean_keepdim(0)?.detach());
        }
        Ok((f64::from(q.to_scalar::<f32>()?) / tasks as f64, meta_grads))
    }
}

/// Trains the MAML baseline: one MLP (`arch` of kind `Maml`, e.g. from
/// [`matched_architecture`](crate::node::matched_architecture)) meta-trained by
/// first-order MAML on batches of tasks; keeps the weights with the best
/// validation loss after adaptation (on `train` when `validation` is empty).
pub fn train_maml(
    arch: &Architecture,
    config: &TrainConfig,
    train: &[FunctionData],
    validation: &[FunctionData],
    progress: &mut dyn FnMut(&Progress),
) -> Result<Trained, TrainError> {
    check_inputs(arch, ModelKind::Maml, config, train, validation)?;
    let norm = normalization(arch, train)?;
    let y_scale = mean_square_target(train);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed.wrapping_add(2));
    let meta = Stacked::random(arch, &norm, 1, &mut rng)?;
    let mut opt = ClippedAdam::new(meta.vars(), config.learning_rate, config.grad_clip)?;
    let mut tasks = Tasks { arch, norm: &norm, config, y_scale, support: Batch::default(), query: Batch::default() };
    let val_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x3a3);
    let mut best: Option<(f64, Model)> = None;
    let mut history = Vec::new();
    for step in 1..=config.steps {
        let (loss, meta_grads) = tasks.step(&meta, train, &mut rng)?;
        // A surrogate whose gradient w.r.t. the meta weights is exactly the
        // first-order meta-gradient, so the stock Adam applies it.
        let mut surrogate = Tensor::new(0f32, &Device::Cpu)?;
        for (v, g) in meta.vars().iter().zip(&meta_grads) {
            surrogate = surrogate.add(&v.as_tensor().mul(g)?.sum_all()?)?;
        }
        opt.step(&mut surrogate.backward()?)?;
        let mut val = None;
        if step % config.validate_every == 0 || step == config.steps {
            let source = if validation.is_empty() { train } else { validation };
            let (v, _) = tasks.step(&meta, source, &mut val_rng.clone())?;
            val = Some(v);
            history.push((step, loss, v));
            if best.as_ref().is_none_or(|(bv, _)| v < *bv) {
                best = Some((v, single_model(arch, &norm, &meta)?));
            }
        }
        progress(&Progress { model: "maml", step, total: config.steps, loss, validation: val });
    }
    let (best_validation, model) = best.ok_or_else(|| TrainError::Config("no validation happened".into()))?;
    Ok(Trained { model, best_validation, history, residual_variance: vec![], y_scale })
}

/// Online MAML: before each prediction, `inner_steps` SGD steps from the
/// meta weights on a buffer of the most recent transitions.
#[derive(Debug)]
pub struct MamlAdapter {
    arch: Architecture,
    meta: Model,
    y_scale: f64,
    inner_steps: usize,
    inner_learning_rate: f64,
    buffer: Batch,
    capacity: usize,
}

impl MamlAdapter {
    /// An adapter from the meta-trained `meta` (with its training's `y_scale`):
    /// `inner_steps` SGD steps at `inner_learning_rate` on a buffer of the
    /// `capacity` most recent transitions (at least 1).
    pub fn new(meta: Model, y_scale: f64, inner_steps: usize, inner_learning_rate: f64, capacity: usize) -> Result<Self, TrainError> {
        meta.validate()?;
        if capacity == 0 {
            return Err(TrainError::Config("MAML buffer capacity must be at least 1".into()));
        }
        Ok(MamlAdapter { arch: meta.arch.clone(), meta, y_scale, inner_steps, inner_learning_rate, buffer: Batch::default(), capacity })
    }

    /// The adapter a MAML checkpoint's manifest describes: its training's
    /// y scale, inner steps and inner learning rate, with a buffer of the
    /// `capacity` most recent transitions.
    pub fn from_checkpoint(checkpoint: &grip_fe::Checkpoint, capacity: usize) -> Result<Self, TrainError> {
        let t = &checkpoint.manifest.training;
        let y_scale = t["y_scale"].as_f64().ok_or_else(|| TrainError::Config("MAML manifest lacks training.y_scale".into()))?;
        let config: TrainConfig =
            serde_json::from_value(t["config"].clone()).map_err(|e| TrainError::Config(format!("MAML manifest training.config: {e}")))?;
        Self::new(checkpoint.model.clone(), y_scale, config.inner_steps, config.inner_learning_rate, capacity)
    }

    /// SGD steps from the meta weights in each [`adapted`](Self::adapted).
    pub fn inner_steps(&self) -> usize {
        self.inner_steps
    }

    /// Transitions in the buffer now.
    pub fn samples(&self) -> usize {
        self.buffer.rows()
    }

    /// Remembers a transition (oldest dropped beyond capacity).
    pub fn observe(&mut self, x: &[f32], u: &[f32], dt: f32, y: &[f32]) {
        let (n, m) = (self.arch.state_dim, self.arch.control_dim);
        if self.buffer.rows() == self.capacity {
            self.buffer.x.drain(..n);
            self.buffer.u.drain(..m);
            self.buffer.dt.remove(0);
            self.buffer.y.drain(..n);
        }
        self.buffer.x.extend_from_slice(x);
        self.buffer.u.extend_from_slice(u);
        self.buffer.dt.push(dt);
        self.buffer.y.extend_from_slice(y);
    }

    /// Forgets the buffered transitions: [`adapted`](Self::adapted) gives the meta model again.
    pub fn reset(&mut self) {
        self.buffer.clear();
    }

    /// The adapted model for the current buffer (the meta model when empty).
    pub fn adapted(&self) -> Result<Model, TrainError> {
        if self.buffer.rows() == 0 {
            return Ok(self.meta.clone());
        }
        let (n, m) = (self.arch.state_dim, self.arch.control_dim);
        let mlps = [&self.meta.bases[0]];
        let net = Stacked::from_mlps(&self.arch, &self.meta.norm, &mlps)?;
        adapt(&net, &self.buffer, 1, n, m, self.y_scale, self.inner_steps, self.inner_learning_rate)?;
        Ok(single_model(&self.arch, &self.meta.norm, &net)?)
    }
}
