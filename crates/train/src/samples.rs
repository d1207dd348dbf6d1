//! Training data: one [`FunctionData`] per function (a terrain, or one mu of
//! Van der Pol), each a set of transitions (x, u, dt, y = x_{t+1} - x_t).

use crate::{TrainConfig, TrainError};
use grip_fe::{Architecture, ModelKind, Normalization};
use rand::Rng;

/// Transitions of one function, stored flat (row r of `x` is
/// `x[r * n..(r + 1) * n]`).
#[derive(Clone, Debug, PartialEq)]
pub struct FunctionData {
    /// The function's name (a terrain, or one mu of Van der Pol); errors cite it.
    pub name: String,
    /// State dimension n: values per row of `x` and `y`.
    pub state_dim: usize,
    /// Control dimension m: values per row of `u`.
    pub control_dim: usize,
    /// Start states, `len() * n` values.
    pub x: Vec<f32>,
    /// Controls held over each transition, `len() * m` values.
    pub u: Vec<f32>,
    /// Duration of each transition (s), one per row.
    pub dt: Vec<f32>,
    /// Targets `x_{t+1} - x_t`, `len() * n` values.
    pub y: Vec<f32>,
}

impl FunctionData {
    /// An empty function of these dimensions.
    pub fn new(name: impl Into<String>, state_dim: usize, control_dim: usize) -> Self {
        FunctionData { name: name.into(), state_dim, control_dim, x: vec![], u: vec![], dt: vec![], y: vec![] }
    }

    /// Number of transitions (rows).
    pub fn len(&self) -> usize {
        self.dt.len()
    }

    /// Whether it has no transitions.
    pub fn is_empty(&self) -> bool {
        self.dt.is_empty()
    }

    /// Appends a transition: `x` and `y` of n values, `u` of m (lengths are
    /// not checked here; [`validate`](Self::validate) does).
    pub fn push(&mut self, x: &[f32], u: &[f32], dt: f32, y: &[f32]) {
        self.x.extend_from_slice(x);
        self.u.extend_from_slice(u);
        self.dt.push(dt);
        self.y.extend_from_slice(y);
    }

    /// Row `r` as `(x, u, dt, y)`; panics when `r >= len()`.
    pub fn row(&self, r: usize) -> (&[f32], &[f32], f32, &[f32]) {
        let (n, m) = (self.state_dim, self.control_dim);
        (&self.x[r * n..(r + 1) * n], &self.u[r * m..(r + 1) * m], self.dt[r], &self.y[r * n..(r + 1) * n])
    }

    /// Checks shapes and finiteness; run on anything built from outside.
    pub fn validate(&self) -> Result<(), TrainError> {
        let (n, m, r) = (self.state_dim, self.control_dim, self.len());
        let bad = |msg: String| Err(TrainError::Data(format!("function {:?}: {msg}", self.name)));
        if self.x.len() != r * n || self.y.len() != r * n || self.u.len() != r * m {
            return bad(format!("arrays disagree in length for {r} samples"));
        }
        if self.x.iter().chain(&self.u).chain(&self.y).any(|v| !v.is_finite()) {
            return bad("contains NaN or infinity".into());
        }
        if self.dt.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
            return bad("dt must be finite and positive".into());
        }
        Ok(())
    }
}

/// A batch of rows drawn from several functions, laid out function-major.
#[derive(Debug, Default, Clone)]
pub struct Batch {
    /// Start states, n values per row.
    pub x: Vec<f32>,
    /// Controls, m values per row.
    pub u: Vec<f32>,
    /// Durations (s), one per row.
    pub dt: Vec<f32>,
    /// Targets `x_{t+1} - x_t`, n values per row.
    pub y: Vec<f32>,
}

impl Batch {
    /// Empties the batch, keeping its allocations.
    pub fn clear(&mut self) {
        self.x.clear();
        self.u.clear();
        self.dt.clear();
        self.y.clear();
    }

    /// Appends row `r` of `f`.
    pub fn push_row(&mut self, f: &FunctionData, r: usize) {
        let (x, u, dt, y) = f.row(r);
        self.x.extend_from_slice(x);
        self.u.extend_from_slice(u);
        self.dt.push(dt);
        self.y.extend_from_slice(y);
    }

    /// Appends `count` rows of `f` drawn uniformly with replacement.
    pub fn sample_rows(&mut self, f: &FunctionData, count: usize, rng: &mut impl Rng) {
        for _ in 0..count {
            self.push_row(f, rng.random_range(0..f.len()));
        }
    }

    /// Rows in the batch.
    pub fn rows(&self) -> usize {
        self.dt.len()
    }
}

/// Mean/std of the inputs (x, u) and per-dimension std of dx/dt ~ y / dt
/// over all functions, so every MLP sees and emits O(1) numbers.
pub fn normalization(arch: &Architecture, functions: &[FunctionData]) -> Result<Normalization, TrainError> {
    let (n, m) = (arch.state_dim, arch.control_dim);
    let d = n + m;
    let (mut sum, mut sq, mut out_sq) = (vec![0f64; d], vec![0f64; d], vec![0f64; n]);
    let mut count = 0usize;
    for f in functions {
        for r in 0..f.len() {
            let (x, u, dt, y) = f.row(r);
            for (i, v) in x.iter().chain(u).enumerate() {
                sum[i] += f64::from(*v);
                sq[i] += f64::from(*v) * f64::from(*v);
            }
            for i in 0..n {
                let rate = f64::from(y[i] / dt);
                out_sq[i] += rate * rate;
            }
            count += 1;
        }
    }
    if count < 2 {
        return Err(TrainError::Data("need at least two samples to normalise".into()));
    }
    let c = count as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / c).collect();
    // An input that is constant in the data (the zeroed pose of a body-frame
    // state) is left unscaled: dividing by its ~0 spread would blow up the
    // non-zero values RK4's intermediate stages feed it.
    let std: Vec<f32> =
        sq.iter().zip(&mean).map(|(s, mu)| (s / c - mu * mu).max(0.0).sqrt()).map(|sd| if sd < 1e-6 { 1.0 } else { sd as f32 }).collect();
    Ok(Normalization {
        input_mean: mean.iter().map(|v| *v as f32).collect(),
        input_std: std,
        output_scale: out_sq.iter().map(|s| ((s / c).sqrt().max(1e-6)) as f32).collect(),
    })
}

/// Mean squared target norm, the yardstick that makes losses dimensionless.
pub fn mean_square_target(functions: &[FunctionData]) -> f64 {
    let (mut s, mut c) = (0f64, 0usize);
    for f in functions {
        s += f.y.iter().map(|v| f64::from(*v) * f64::from(*v)).sum::<f64>();
        c += f.y.len();
    }
    if c == 0 {
        1.0
    } else {
        (s / c as f64).max(1e-12)
    }
}

/// What every trainer checks before it starts: the configuration, the
/// architecture and its kind, and data that fit it (non-empty, finite).
pub(crate) fn check_inputs(
    arch: &Architecture,
    kind: ModelKind,
    config: &TrainConfig,
    train: &[FunctionData],
    validation: &[FunctionData],
) -> Result<(), TrainError> {
    config.validate()?;
    arch.validate()?;
    if arch.kind != kind {
        return Err(TrainError::Config(format!("architecture kind is {:?}, this trainer needs {kind:?}", arch.kind)));
    }
    if train.is_empty() {
        return Err(TrainError::Data("no training functions".into()));
    }
    for f in train.iter().chain(validation) {
        f.validate()?;
        if f.state_dim != arch.state_dim || f.control_dim != arch.control_dim {
            return Err(TrainError::Data(format!(
                "function {:?} has state/control dims {}/{}, the architecture {}/{}",
                f.name, f.state_dim, f.control_dim, arch.state_dim, arch.control_dim
            )));
        }
        if f.is_empty() {
            return Err(TrainError::Data(format!("function {:?} has no samples", f.name)));
        }
    }
    Ok(())
}
