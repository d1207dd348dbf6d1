//! The training-side twin of `grip_fe::Model`: M MLPs of one architecture
//! stacked into `[M, in, out]` weight tensors (grip-fe layout), so all bases (or all MAML
//! tasks) run as one batched matmul per layer.

use crate::tanh_op;
use candle_core::{DType, Device, Result, Tensor, Var};
use grip_fe::{Activation, Architecture, Integrator, Mlp, Model, Normalization};
use rand::Rng;

/// The hidden layers a shared-trunk model's MLPs share (one copy, the
/// activation after every layer). Its variables are handles: every
/// `Stacked` holding a clone trains the same weights.
#[derive(Clone, Debug)]
pub struct Trunk {
    /// Weights of each trunk layer, `[1, in, out]`.
    pub weights: Vec<Var>,
    /// Biases of each trunk layer, `[1, 1, out]`.
    pub biases: Vec<Var>,
    activation: Activation,
}

impl Trunk {
    /// PyTorch-style uniform init, as [`Stacked::random`].
    pub fn random(arch: &Architecture, rng: &mut impl Rng) -> Result<Self> {
        let (mut weights, mut biases) = (Vec::new(), Vec::new());
        for (i, o) in arch.trunk_dims() {
            let bound = 1.0 / (i as f32).sqrt();
            let w: Vec<f32> = (0..o * i).map(|_| rng.random_range(-bound..bound)).collect();
            let b: Vec<f32> = (0..o).map(|_| rng.random_range(-bound..bound)).collect();
            weights.push(Var::from_tensor(&Tensor::from_vec(w, (1, i, o), &Device::Cpu)?)?);
            biases.push(Var::from_tensor(&Tensor::from_vec(b, (1, 1, o), &Device::Cpu)?)?);
        }
        Ok(Trunk { weights, biases, activation: arch.activation })
    }

    /// Its variables (weights, then biases), for the optimiser.
    pub fn vars(&self) -> Vec<Var> {
        self.weights.iter().chain(&self.biases).cloned().collect()
    }

    /// Hidden features `[M, R, width]` of inputs `[M, R, d]`: every block
    /// of rows through the same layers, as one `[1, M R, d]` batch.
    fn features(&self, h: &Tensor) -> Result<Tensor> {
        let (m, r, d) = h.dims3()?;
        let mut h = h.reshape((1, m * r, d))?;
        for (w, b) in self.weights.iter().zip(&self.biases) {
            h = tanh_op::bias_act(&h.matmul(w.as_tensor())?, b.as_tensor(), self.activation)?;
        }
        let width = h.dim(2)?;
        h.reshape((m, r, width))
    }

    fn write_into(&self, mlp: &mut Mlp) -> Result<()> {
        for ((w, b), layer) in self.weights.iter().zip(&self.biases).zip(&mut mlp.layers) {
            layer.weight.copy_from_slice(&w.as_tensor().flatten_all()?.to_vec1::<f32>()?);
            layer.bias.copy_from_slice(&b.as_tensor().flatten_all()?.to_vec1::<f32>()?);
        }
        Ok(())
    }
}

/// M MLPs of one architecture as candle variables, layer by layer, with the
/// architecture's normalisation, output scale and integrator.
#[derive(Debug)]
pub struct Stacked {
    /// M: how many MLPs are stacked (k bases, one, or a copy per MAML task).
    pub count: usize,
    /// Weights of each of the MLPs' own layers (with a trunk, the head's), `[M, in, out]`.
    pub weights: Vec<Var>,
    /// Biases of each layer, `[M, 1, out]`.
    pub biases: Vec<Var>,
    /// The shared trunk in front of these layers (then only output heads).
    pub trunk: Option<Trunk>,
    activation: Activation,
    integrator: Integrator,
    in_mean: Tensor,
    in_std: Tensor,
    out_scale: Tensor,
    state_dim: usize,
}

/// Inputs shared by every MLP in a forward pass.
#[derive(Debug)]
pub struct Rows {
    /// Start states, not normalised: `[R, n]` (`[M, R, n]` from [`Rows::blocks`]).
    pub x: Tensor, // [R, n]
    /// Normalised controls `[1 | M, R, m]` (shared by all MLPs, or one block each).
    pub u: Tensor,
    /// `[1 | M, R, 1]`
    pub dt: Tensor,
    /// R: rows per MLP.
    pub count: usize,
}

impl Rows {
    /// Rows shared by every MLP of `stacked` from flat `x` (R x n), `u` (R x m)
    /// and `dt` (R, s); the controls are normalised with `stacked`'s statistics.
    pub fn new(stacked: &Stacked, x: &[f32], u: &[f32], dt: &[f32], n: usize, m: usize) -> Result<Self> {
        let r = dt.len();
        let dev = Device::Cpu;
        let x = Tensor::from_slice(x, (r, n), &dev)?;
        let u = if m > 0 {
            let u = Tensor::from_slice(u, (r, m), &dev)?;
            let mean = stacked.in_mean.narrow(0, n, m)?;
            let std = stacked.in_std.narrow(0, n, m)?;
            u.broadcast_sub(&mean)?.broadcast_div(&std)?.unsqueeze(0)?
        } else {
            Tensor::zeros((1, r, 0), DType::F32, &dev)?
        };
        let dt = Tensor::from_slice(dt, (1, r, 1), &dev)?;
        Ok(Rows { x, u, dt, count: r })
    }

    /// Rows split into `blocks` equal blocks, block b for MLP b (MAML tasks):
    /// returns the per-MLP start states `[blocks, R / blocks, n]` with them.
    pub fn blocks(stacked: &Stacked, x: &[f32], u: &[f32], dt: &[f32], n: usize, m: usize, blocks: usize) -> Result<(Tensor, Self)> {
        let per = dt.len() / blocks;
        let flat = Rows::new(stacked, x, u, dt, n, m)?;
        let x0 = flat.x.reshape((blocks, per, n))?;
        let u = flat.u.reshape((blocks, per, m))?;
        let dt = flat.dt.reshape((blocks, per, 1))?;
        Ok((x0.clone(), Rows { x: x0, u, dt, count: per }))
    }
}

impl Stacked {
    /// PyTorch-style uniform init, U(-1/sqrt(in), 1/sqrt(in)).
    pub fn random(arch: &Architecture, norm: &Normalization, count: usize, rng: &mut impl Rng) -> Result<Self> {
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for (i, o) in arch.layer_dims() {
            let bound = 1.0 / (i as f32).sqrt();
            let w: Vec<f32> = (0..count * o * i).map(|_| rng.random_range(-bound..bound)).collect();
            let b: Vec<f32> = (0..count * o).map(|_| rng.random_range(-bound..bound)).collect();
            weights.push(Var::from_tensor(&Tensor::from_vec(w, (count, i, o), &Device::Cpu)?)?);
            biases.push(Var::from_tensor(&Tensor::from_vec(b, (count, 1, o), &Device::Cpu)?)?);
        }
        Self::assemble(arch, norm, count, weights, biases)
    }

    fn assemble(arch: &Architecture, norm: &Normalization, count: usize, weights: Vec<Var>, biases: Vec<Var>) -> Result<Self> {
        let dev = Device::Cpu;
        Ok(Stacked {
            count,
            weights,
            biases,
            trunk: None,
            activation: arch.activation,
            integrator: arch.integrator,
            in_mean: Tensor::from_slice(&norm.input_mean, arch.input_dim(), &dev)?,
            in_std: Tensor::from_slice(&norm.input_std, arch.input_dim(), &dev)?,
            out_scale: Tensor::from_slice(&norm.output_scale, (1, 1, arch.state_dim), &dev)?,
            state_dim: arch.state_dim,
        })
    }

    /// The MLPs of a model (bases, then the average function) as variables.
    pub fn from_mlps(arch: &Architecture, norm: &Normalization, mlps: &[&Mlp]) -> Result<Self> {
        let count = mlps.len();
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for (l, (i, o)) in arch.layer_dims().into_iter().enumerate() {
            let w: Vec<f32> = mlps.iter().flat_map(|m| m.layers[l].weight.iter().copied()).collect();
            let b: Vec<f32> = mlps.iter().flat_map(|m| m.layers[l].bias.iter().copied()).collect();
            weights.push(Var::from_tensor(&Tensor::from_vec(w, (count, i, o), &Device::Cpu)?)?);
            biases.push(Var::from_tensor(&Tensor::from_vec(b, (count, 1, o), &Device::Cpu)?)?);
        }
        Self::assemble(arch, norm, count, weights, biases)
    }

    /// Copies of MLP `slot`, repeated `count` times (MAML task copies).
    pub fn repeat_slot(&self, arch: &Architecture, norm: &Normalization, slot: usize, count: usize) -> Result<Self> {
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for (w, b) in self.weights.iter().zip(&self.biases) {
            let wt = w.as_tensor().narrow(0, slot, 1)?;
            let bt = b.as_tensor().narrow(0, slot, 1)?;
            let (_, i, o) = wt.dims3()?;
            weights.push(Var::from_tensor(&wt.broadcast_as((count, i, o))?.contiguous()?.detach())?);
            biases.push(Var::from_tensor(&bt.broadcast_as((count, 1, o))?.contiguous()?.detach())?);
        }
        Self::assemble(arch, norm, count, weights, biases)
    }

    /// Puts `trunk` in front of these layers (a shared-trunk model's heads).
    pub fn with_trunk(mut self, trunk: Trunk) -> Self {
        self.trunk = Some(trunk);
        self
    }

    /// This stack's own variables (a shared trunk's are the trunk's).
    pub fn vars(&self) -> Vec<Var> {
        self.weights.iter().chain(&self.biases).cloned().collect()
    }

    /// Writes the variables back into `mlps` (same order as `from_mlps`).
    pub fn write_into(&self, mlps: &mut [&mut Mlp]) -> Result<()> {
        for (l, (w, b)) in self.weights.iter().zip(&self.biases).enumerate() {
            let w = w.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            let b = b.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            for (s, mlp) in mlps.iter_mut().enumerate() {
                let layer = &mut mlp.layers[l];
                let (wl, bl) = (layer.weight.len(), layer.bias.len());
                layer.weight.copy_from_slice(&w[s * wl..(s + 1) * wl]);
                layer.bias.copy_from_slice(&b[s * bl..(s + 1) * bl]);
            }
        }
        Ok(())
    }

    /// dx/dt of every MLP at its own states `x: [M, R, n]`.
    pub fn derivative(&self, x: &Tensor, rows: &Rows) -> Result<Tensor> {
        let n = self.state_dim;
        let xn = x.broadcast_sub(&self.in_mean.narrow(0, 0, n)?)?.broadcast_div(&self.in_std.narrow(0, 0, n)?)?;
        let mut h = if rows.u.dim(2)? > 0 {
            let u = rows.u.broadcast_as((self.count, rows.count, rows.u.dim(2)?))?;
            Tensor::cat(&[&xn, &u], 2)?
        } else {
            xn
        };
        if let Some(trunk) = &self.trunk {
            h = trunk.features(&h)?;
        }
        let last = self.weights.len() - 1;
        for (l, (w, b)) in self.weights.iter().zip(&self.biases).enumerate() {
            let pre = h.matmul(w.as_tensor())?;
            h = if l == last { pre.broadcast_add(b.as_tensor())? } else { tanh_op::bias_act(&pre, b.as_tensor(), self.activation)? };
        }
        h.broadcast_mul(&self.out_scale)
    }

    /// Increments `[M, R, n]` of every MLP from the shared start `rows.x`,
    /// by the architecture's integrator.
    pub fn increment(&self, rows: &Rows) -> Result<Tensor> {
        let x0 = rows.x.unsqueeze(0)?.broadcast_as((self.count, rows.count, self.state_dim))?;
        self.increment_from(&x0, rows)
    }

    /// Increments from per-MLP starts `x0: [M, R, n]`.
    pub fn increment_from(&self, x0: &Tensor, rows: &Rows) -> Result<Tensor> {
        let k1 = self.derivative(x0, rows)?;
        if self.integrator == Integrator::Euler {
            return k1.broadcast_mul(&rows.dt);
        }
        let half = rows.dt.affine(0.5, 0.0)?;
        let k2 = self.derivative(&x0.add(&k1.broadcast_mul(&half)?)?, rows)?;
        let k3 = self.derivative(&x0.add(&k2.broadcast_mul(&half)?)?, rows)?;
        let k4 = self.derivative(&x0.add(&k3.broadcast_mul(&rows.dt)?)?, rows)?;
        let sum = k1.add(&k4)?.add(&k2.add(&k3)?.affine(2.0, 0.0)?)?;
        sum.broadcast_mul(&rows.dt.affine(1.0 / 6.0, 0.0)?)
    }
}

/// Builds a fe `Model` from stacked training variables.
pub fn to_model(arch: &Architecture, norm: &Normalization, bases: &Stacked, average: Option<&Stacked>) -> Result<Model> {
    let mut model = Model::zeros(arch.clone()).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
    model.norm = norm.clone();
    {
        let mut refs: Vec<&mut Mlp> = model.bases.iter_mut().collect();
        bases.write_into(&mut refs)?;
    }
    if let (Some(avg), Some(slot)) = (average, model.average.as_mut()) {
        avg.write_into(&mut [slot])?;
    }
    if let (Some(trunk), Some(slot)) = (&bases.trunk, model.trunk.as_mut()) {
        trunk.write_into(slot)?;
    }
    Ok(model)
}
