//! The model: k neural-ODE basis functions g_j(x, u) -> dx/dt, each its own MLP,
//! plus an optional average ("residual") function g_0.
//!
//! One step with the control held constant over dt:
//!
//! ```text
//! x_{t+1} = x_t + RK4_0(x_t, u_t, dt) + sum_j alpha_j RK4_j(x_t, u_t, dt)
//! ```
//!
//! (Ward et al., "Zero to Autonomy in Real-Time", eq. 4; Ingebrand et al.,
//! function encoders). A static neural ODE is the special case k = 1, alpha = 1
//! with no average function, so the baselines share this type.
//!
//! The discrete-step variant ([`Integrator::Euler`]) replaces each RK4 with
//! one evaluation, `dt g_j(x_t, u_t)`: the basis predicts the increment
//! (per second, so a jittered dt is honoured), at a quarter of the cost.
//!
//! One file: the model's types (`Architecture`, `Normalization`, `Layer`,
//! `Mlp`, `Model`) are checked against one another by `validate`, and the
//! scalar reference forward pass and step that every fast kernel is tested
//! against belong with them; most of the lines are field and method docs.

use crate::activation::Activation;
use crate::error::ModelError;
use serde::{Deserialize, Serialize};

/// What a set of weights means; recorded in the manifest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// k basis functions whose coefficients are estimated per terrain.
    FunctionEncoder,
    /// One MLP, coefficient fixed at 1: the static baseline.
    NeuralOde,
    /// One MLP meta-trained by MAML; adapted online by gradient steps.
    Maml,
}

/// How a step integrates each MLP's dx/dt over dt.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Classic fourth-order Runge-Kutta: four evaluations a step (the paper's).
    #[default]
    Rk4,
    /// One evaluation a step, `dt g(x, u)`: the discrete-step basis.
    Euler,
}

/// An explicit method whose stage s is evaluated at `x + frac[s] dt k_{s-1}`
/// and whose increment is `dt * sum_s weight[s] k_s / divisor`: the one
/// definition the lanes kernel iterates (the scalar, batched and training
/// paths spell RK4 out with an Euler branch; all are tested against
/// [`Model::increment_reference`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tableau {
    /// Per stage, the fraction of dt the previous stage's derivative moves the
    /// state by (0 for the first).
    pub frac: &'static [f32],
    /// Per stage, the weight of its derivative in the increment.
    pub weight: &'static [f32],
    /// What the weighted sum of the stages is divided by (6 for RK4).
    pub divisor: f32,
}

impl Integrator {
    /// This method as a [`Tableau`].
    pub fn tableau(self) -> Tableau {
        match self {
            Integrator::Rk4 => Tableau { frac: &[0.0, 0.5, 0.5, 1.0], weight: &[1.0, 2.0, 2.0, 1.0], divisor: 6.0 },
            Integrator::Euler => Tableau { frac: &[0.0], weight: &[1.0], divisor: 1.0 },
        }
    }

    /// MLP evaluations per step.
    pub fn stages(self) -> usize {
        self.tableau().frac.len()
    }

    /// RK4 is left out of manifests, so checkpoints written before the
    /// field existed keep their bytes and their model id.
    pub fn is_rk4(&self) -> bool {
        *self == Integrator::Rk4
    }
}

/// The shape of a model: what it is, its dimensions, hidden widths, activation
/// and integrator; recorded in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    /// What the weights mean: a function encoder or a baseline.
    pub kind: ModelKind,
    /// n, the state dimension: the length of x and of every MLP's output dx/dt.
    pub state_dim: usize,
    /// m, the control dimension: the length of u.
    pub control_dim: usize,
    /// k, the number of basis functions (1 for the baselines).
    pub num_basis: usize,
    /// Hidden layer widths, input side first; each layer is followed by the activation.
    pub hidden: Vec<usize>,
    /// The activation after every hidden layer.
    pub activation: Activation,
    /// Whether the model has the average function g_0, added with coefficient 1.
    pub average_function: bool,
    /// How a step integrates each MLP's dx/dt; left out of manifests when RK4.
    #[serde(default, skip_serializing_if = "Integrator::is_rk4")]
    pub integrator: Integrator,
    /// The shared-trunk basis: the hidden layers are one trunk that every
    /// basis (and the average function) shares, each its own linear output
    /// head, so `g_j(x, u) = W_j h(x, u) + b_j`. Left out of manifests when
    /// false, as the integrator is when RK4.
    #[serde(default, skip_serializing_if = "is_false")]
    pub shared_trunk: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl Architecture {
    /// A function encoder of `num_basis` bases over `state_dim` states and
    /// `control_dim` controls: each basis its own MLP with these hidden
    /// widths, tanh, the RK4 step, and the average function, as the seed
    /// paper's. Other choices by struct update, e.g. `Architecture {
    /// integrator: Integrator::Euler, ..Architecture::function_encoder(6, 2, 3, &[16, 16]) }`.
    pub fn function_encoder(state_dim: usize, control_dim: usize, num_basis: usize, hidden: &[usize]) -> Self {
        Architecture {
            kind: ModelKind::FunctionEncoder,
            state_dim,
            control_dim,
            num_basis,
            hidden: hidden.to_vec(),
            activation: Activation::Tanh,
            average_function: true,
            integrator: Integrator::Rk4,
            shared_trunk: false,
        }
    }

    /// One network of these hidden widths (a baseline: NODE or MAML), tanh, RK4.
    pub fn single_network(kind: ModelKind, state_dim: usize, control_dim: usize, hidden: &[usize]) -> Self {
        Architecture { kind, num_basis: 1, average_function: false, ..Self::function_encoder(state_dim, control_dim, 1, hidden) }
    }

    /// Width of every network's input, `state_dim + control_dim` (x, then u).
    pub fn input_dim(&self) -> usize {
        self.state_dim + self.control_dim
    }

    /// (inputs, outputs) of every layer of one basis's network, trunk
    /// included: input, hidden, output.
    pub fn network_dims(&self) -> Vec<(usize, usize)> {
        let mut dims = Vec::with_capacity(self.hidden.len() + 1);
        let mut prev = self.input_dim();
        for &h in &self.hidden {
            dims.push((prev, h));
            prev = h;
        }
        dims.push((prev, self.state_dim));
        dims
    }

    /// The layers each MLP holds itself: the whole network, or with a
    /// shared trunk only the output head.
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        let mut dims = self.network_dims();
        if self.shared_trunk {
            dims.drain(..self.hidden.len());
        }
        dims
    }

    /// The shared trunk's layers (all hidden, each followed by the
    /// activation); empty without one.
    pub fn trunk_dims(&self) -> Vec<(usize, usize)> {
        let mut dims = self.network_dims();
        dims.truncate(if self.shared_trunk { self.hidden.len() } else { 0 });
        dims
    }

    /// Weights and biases in one MLP's own layers ([`Architecture::layer_dims`]).
    pub fn params_per_mlp(&self) -> usize {
        self.layer_dims().iter().map(|(i, o)| i * o + o).sum()
    }

    /// Weights and biases in the shared trunk (0 without one).
    pub fn trunk_params(&self) -> usize {
        self.trunk_dims().iter().map(|(i, o)| i * o + o).sum()
    }

    /// MLPs in the model: the bases plus the average function if present.
    pub fn num_mlps(&self) -> usize {
        self.num_basis + usize::from(self.average_function)
    }

    /// Every weight and bias of the model, trunk included: the length of [`Model::params`].
    pub fn num_params(&self) -> usize {
        self.trunk_params() + self.num_mlps() * self.params_per_mlp()
    }

    /// The widest vector a layer reads or writes (input, hidden or state): scratch per row.
    pub fn max_width(&self) -> usize {
        self.hidden.iter().copied().chain([self.input_dim(), self.state_dim]).max().unwrap_or(1)
    }

    /// Checks the architecture: at least one state and one basis, no zero
    /// width, one MLP for a baseline, hidden layers under a shared trunk.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |what: &str| Err(ModelError::InvalidArchitecture(what.to_string()));
        if self.state_dim == 0 {
            return bad("state_dim must be at least 1");
        }
        if self.num_basis == 0 {
            return bad("num_basis must be at least 1");
        }
        if self.hidden.contains(&0) {
            return bad("hidden layer widths must be at least 1");
        }
        if self.kind != ModelKind::FunctionEncoder && (self.num_basis != 1 || self.average_function || self.shared_trunk) {
            return bad("a neural ODE / MAML model has exactly one MLP (num_basis = 1, no average function, no shared trunk)");
        }
        if self.shared_trunk && self.hidden.is_empty() {
            return bad("a shared trunk needs at least one hidden layer");
        }
        Ok(())
    }
}

/// Affine maps that live inside the model: the MLP sees
/// `(concat(x, u) - input_mean) / input_std` and its output is multiplied by
/// `output_scale` to give dx/dt in physical units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// Subtracted from `concat(x, u)`; length `state_dim + control_dim`.
    pub input_mean: Vec<f32>,
    /// Divides the centred input; same length, every value positive.
    pub input_std: Vec<f32>,
    /// Multiplies each network output to give dx/dt in physical units; length
    /// `state_dim`, every value positive.
    pub output_scale: Vec<f32>,
}

impl Normalization {
    /// The normalisation that changes nothing: zero mean, unit std, unit scale.
    pub fn identity(arch: &Architecture) -> Self {
        Normalization {
            input_mean: vec![0.0; arch.input_dim()],
            input_std: vec![1.0; arch.input_dim()],
            output_scale: vec![1.0; arch.state_dim],
        }
    }

    /// Checks the lengths against `arch`, that every value is finite and that
    /// stds and scales are positive.
    pub fn validate(&self, arch: &Architecture) -> Result<(), ModelError> {
        let check = |name: &'static str, v: &[f32], len: usize, positive: bool| {
            if v.len() != len {
                return Err(ModelError::Shape { what: name, expected: len, got: v.len() });
            }
            if v.iter().any(|x| !x.is_finite() || (positive && *x <= 0.0)) {
                return Err(ModelError::InvalidNormalization(name));
            }
            Ok(())
        };
        check("input_mean", &self.input_mean, arch.input_dim(), false)?;
        check("input_std", &self.input_std, arch.input_dim(), true)?;
        check("output_scale", &self.output_scale, arch.state_dim, true)
    }
}

/// Dense layer `y = W^T x + b`, `weight` row-major `inputs x outputs`
/// (`weight[i * outputs + o]`): each input's fan-out is contiguous, so the
/// single-sample kernel is a register-blocked axpy and the batched GEMM
/// reads it without a transpose. Checkpoints store the conventional
/// `outputs x inputs` (PyTorch `nn.Linear`) and transpose on the way.
#[derive(Clone, Debug, PartialEq)]
pub struct Layer {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// `inputs x outputs` row-major: `weight[i * outputs + o]`.
    pub weight: Vec<f32>,
    /// One bias per output.
    pub bias: Vec<f32>,
}

impl Layer {
    /// A layer of this size, every weight and bias zero.
    pub fn zeros(inputs: usize, outputs: usize) -> Self {
        Layer { inputs, outputs, weight: vec![0.0; inputs * outputs], bias: vec![0.0; outputs] }
    }
}

/// One network's own layers, input side first; with a shared trunk, only its output head.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// The layers in evaluation order.
    pub layers: Vec<Layer>,
}

impl Mlp {
    /// An MLP's own layers (see [`Architecture::layer_dims`]), zero.
    pub fn zeros(arch: &Architecture) -> Self {
        Self::of_dims(arch.layer_dims())
    }

    fn of_dims(dims: Vec<(usize, usize)>) -> Self {
        Mlp { layers: dims.into_iter().map(|(i, o)| Layer::zeros(i, o)).collect() }
    }
}

/// Plain scalar forward pass through `layers` in normalised units, the
/// activation after every layer but the last; the reference the fast
/// kernels are tested against.
pub fn forward_reference<'a>(layers: impl Iterator<Item = &'a Layer>, activation: Activation, input: &[f32]) -> Vec<f32> {
    let layers: Vec<&Layer> = layers.collect();
    let mut h = input.to_vec();
    let last = layers.len().saturating_sub(1);
    for (l, layer) in layers.into_iter().enumerate() {
        let mut out = layer.bias.clone();
        for (o, out_o) in out.iter_mut().enumerate() {
            *out_o += (0..layer.inputs).map(|i| layer.weight[i * layer.outputs + o] * h[i]).sum::<f32>();
            if l != last {
                *out_o = activation.apply(*out_o);
            }
        }
        h = out;
    }
    h
}

/// A complete dynamics model. `bases[j]` is g_j; `average` is g_0 when the
/// architecture has one; `trunk` the hidden layers they share when the
/// architecture has a shared trunk (each MLP then holds only its head).
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// The architecture every tensor is checked against.
    pub arch: Architecture,
    /// Input and output normalisation, shared by every network.
    pub norm: Normalization,
    /// The shared hidden layers, when `arch.shared_trunk`.
    pub trunk: Option<Mlp>,
    /// The basis networks g_1..g_k, in coefficient order.
    pub bases: Vec<Mlp>,
    /// The average function g_0, when `arch.average_function`.
    pub average: Option<Mlp>,
}

impl Model {
    /// All-zero weights with identity normalisation (training fills them in).
    pub fn zeros(arch: Architecture) -> Result<Self, ModelError> {
        arch.validate()?;
        let norm = Normalization::identity(&arch);
        let bases = (0..arch.num_basis).map(|_| Mlp::zeros(&arch)).collect();
        let average = arch.average_function.then(|| Mlp::zeros(&arch));
        let trunk = arch.shared_trunk.then(|| Mlp::of_dims(arch.trunk_dims()));
        Ok(Model { arch, norm, trunk, bases, average })
    }

    /// Weights and biases drawn uniformly from +-1/sqrt(fan-in) (PyTorch's
    /// `nn.Linear` default), reproducible from `seed`, identity
    /// normalisation: an untrained model of the right size for benchmarks
    /// and kernel tests, where only the shape matters.
    pub fn seeded_uniform(arch: Architecture, seed: u64) -> Result<Self, ModelError> {
        let mut model = Model::zeros(arch)?;
        // splitmix64: good enough to spread weights, and no rand dependency.
        let mut state = seed;
        let mut next = move || {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        };
        for mlp in model.weights_mut() {
            for layer in &mut mlp.layers {
                let bound = 1.0 / (layer.inputs as f32).sqrt();
                for w in layer.weight.iter_mut().chain(layer.bias.iter_mut()) {
                    *w = (2.0 * next() - 1.0) * bound;
                }
            }
        }
        Ok(model)
    }

    /// Checks that every tensor has the shape the architecture says and
    /// every number is finite: run on anything loaded from outside.
    pub fn validate(&self) -> Result<(), ModelError> {
        self.arch.validate()?;
        self.norm.validate(&self.arch)?;
        if self.bases.len() != self.arch.num_basis {
            return Err(ModelError::Shape { what: "bases", expected: self.arch.num_basis, got: self.bases.len() });
        }
        if self.average.is_some() != self.arch.average_function {
            return Err(ModelError::InvalidArchitecture("average function presence differs from the architecture".into()));
        }
        if self.trunk.is_some() != self.arch.shared_trunk {
            return Err(ModelError::InvalidArchitecture("shared trunk presence differs from the architecture".into()));
        }
        let (dims, trunk_dims) = (self.arch.layer_dims(), self.arch.trunk_dims());
        for (mlp, dims) in self.trunk.iter().map(|t| (t, &trunk_dims)).chain(self.mlps().map(|m| (m, &dims))) {
            if mlp.layers.len() != dims.len() {
                return Err(ModelError::Shape { what: "layers", expected: dims.len(), got: mlp.layers.len() });
            }
            for (layer, &(i, o)) in mlp.layers.iter().zip(dims) {
                if layer.inputs != i || layer.outputs != o || layer.weight.len() != i * o || layer.bias.len() != o {
                    return Err(ModelError::Shape { what: "layer weight", expected: i * o, got: layer.weight.len() });
                }
                if layer.weight.iter().chain(&layer.bias).any(|w| !w.is_finite()) {
                    return Err(ModelError::NonFinite("weights"));
                }
            }
        }
        Ok(())
    }

    /// Every weight as one vector: MLPs in [`Model::weights`] order, each
    /// layer's weight (this type's `inputs x outputs` layout), then its bias.
    /// The wire form of online-adapted weights (`AdaptedWeights`).
    pub fn params(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.arch.num_params());
        for layer in self.weights().flat_map(|m| &m.layers) {
            out.extend_from_slice(&layer.weight);
            out.extend_from_slice(&layer.bias);
        }
        out
    }

    /// This model (architecture, normalisation) with its weights replaced by
    /// `params` in [`Model::params`] order. Refused, with `self` untouched,
    /// when the count is wrong or a value is not finite.
    pub fn with_params(&self, params: &[f32]) -> Result<Model, ModelError> {
        if params.len() != self.arch.num_params() {
            return Err(ModelError::Shape { what: "params", expected: self.arch.num_params(), got: params.len() });
        }
        if params.iter().any(|p| !p.is_finite()) {
            return Err(ModelError::NonFinite("params"));
        }
        let mut model = self.clone();
        let mut rest = params;
        for layer in model.weights_mut().flat_map(|m| &mut m.layers) {
            let (w, tail) = rest.split_at(layer.weight.len());
            layer.weight.copy_from_slice(w);
            let (b, tail) = tail.split_at(layer.bias.len());
            layer.bias.copy_from_slice(b);
            rest = tail;
        }
        Ok(model)
    }

    /// Bases first, then the average function.
    pub fn mlps(&self) -> impl Iterator<Item = &Mlp> {
        self.bases.iter().chain(self.average.iter())
    }

    /// [`Model::mlps`], mutable.
    pub fn mlps_mut(&mut self) -> impl Iterator<Item = &mut Mlp> {
        self.bases.iter_mut().chain(self.average.iter_mut())
    }

    /// Every MLP that holds weights: the shared trunk if there is one,
    /// then [`Model::mlps`].
    pub fn weights(&self) -> impl Iterator<Item = &Mlp> {
        self.trunk.iter().chain(self.mlps())
    }

    /// [`Model::weights`], mutable: the trunk, the bases, the average function.
    pub fn weights_mut(&mut self) -> impl Iterator<Item = &mut Mlp> {
        self.trunk.iter_mut().chain(self.bases.iter_mut()).chain(self.average.iter_mut())
    }

    /// The layers one MLP's evaluation runs through: the shared trunk's,
    /// if any, then its own ([`Architecture::network_dims`], the activation
    /// after all but the last).
    pub fn network<'a>(&'a self, mlp: &'a Mlp) -> impl Iterator<Item = &'a Layer> + Clone {
        self.trunk.iter().flat_map(|t| &t.layers).chain(&mlp.layers)
    }

    /// k, the number of basis functions.
    pub fn num_basis(&self) -> usize {
        self.arch.num_basis
    }

    /// n, the state dimension.
    pub fn state_dim(&self) -> usize {
        self.arch.state_dim
    }

    /// m, the control dimension.
    pub fn control_dim(&self) -> usize {
        self.arch.control_dim
    }

    /// dx/dt of one MLP at (x, u), physical units, scalar reference code.
    pub fn derivative_reference(&self, mlp: &Mlp, x: &[f32], u: &[f32]) -> Vec<f32> {
        let z: Vec<f32> =
            x.iter().chain(u).zip(self.norm.input_mean.iter().zip(&self.norm.input_std)).map(|(v, (m, s))| (v - m) / s).collect();
        let out = forward_reference(self.network(mlp), self.arch.activation, &z);
        out.iter().zip(&self.norm.output_scale).map(|(o, s)| o * s).collect()
    }

    /// Increment of one MLP over dt with the control held, by the
    /// architecture's integrator (reference).
    pub fn increment_reference(&self, mlp: &Mlp, x: &[f32], u: &[f32], dt: f32) -> Vec<f32> {
        let shifted = |k: &[f32], h: f32| -> Vec<f32> { x.iter().zip(k).map(|(a, b)| a + h * b).collect() };
        match self.arch.integrator {
            Integrator::Rk4 => {
                let k1 = self.derivative_reference(mlp, x, u);
                let k2 = self.derivative_reference(mlp, &shifted(&k1, 0.5 * dt), u);
                let k3 = self.derivative_reference(mlp, &shifted(&k2, 0.5 * dt), u);
                let k4 = self.derivative_reference(mlp, &shifted(&k3, dt), u);
                (0..x.len()).map(|i| dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])).collect()
            }
            Integrator::Euler => self.derivative_reference(mlp, x, u).iter().map(|k| dt * k).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn seeded_uniform_is_reproducible_bounded_and_valid() {
        let arch = Architecture::function_encoder(6, 2, 3, &[16, 16]);
        let a = Model::seeded_uniform(arch.clone(), 7).unwrap();
        assert_eq!(a, Model::seeded_uniform(arch.clone(), 7).unwrap());
        assert_ne!(a, Model::seeded_uniform(arch, 8).unwrap());
        a.validate().unwrap();
        for layer in a.mlps().flat_map(|m| &m.layers) {
            let bound = 1.0 / (layer.inputs as f32).sqrt();
            let w = &layer.weight;
            assert!(w.iter().chain(&layer.bias).all(|v| v.abs() <= bound), "outside +-{bound}");
            // Spread over the range, not stuck near zero.
            let mean_abs = w.iter().map(|v| v.abs()).sum::<f32>() / w.len() as f32;
            assert!((mean_abs / bound - 0.5).abs() < 0.15, "{mean_abs} vs {bound}");
        }
    }

    #[test]
    fn params_round_trip_and_bad_params_are_refused() {
        let arch = Architecture::single_network(ModelKind::Maml, 6, 2, &[5, 4]);
        let a = Model::seeded_uniform(arch.clone(), 1).unwrap();
        let b = Model::seeded_uniform(arch, 2).unwrap();
        let p = b.params();
        assert_eq!(p.len(), a.arch.num_params());
        // The last bias of the last layer is the vector's last element.
        assert_eq!(p.last(), b.bases[0].layers[2].bias.last());
        assert_eq!(a.with_params(&p).unwrap(), b);
        assert!(matches!(a.with_params(&p[1..]), Err(ModelError::Shape { .. })));
        let mut nan = p.clone();
        nan[3] = f32::NAN;
        assert!(matches!(a.with_params(&nan), Err(ModelError::NonFinite(_))));
    }
}
