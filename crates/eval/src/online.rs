//! The seed paper's four one-step predictors, fed one sample at a time:
//! FE-RLS from zero, the batch-FE oracle, the static neural ODE and online
//! MAML. Each predicts x_{t+1} before it sees it; the adaptive ones then
//! learn from it. Shared by `eval vdp` and the evaluations on robot logs.

use crate::models::ModelSet;
use anyhow::{Context, Result};
use grip_fe::{Checkpoint, Model, NormalEquations, PhiWorkspace};
use grip_rls::{Rls, RlsConfig};
use grip_train::maml::MamlAdapter;
use grip_train::TrainConfig;
use std::time::Instant;

/// The four predictors, in the order of every table, CSV column and
/// per-method array of the evaluations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The function encoder's coefficients by RLS, from zero.
    FeRls,
    /// The function encoder with the best fixed coefficients for the data.
    Oracle,
    /// The static neural ODE.
    Node,
    /// First-order MAML, adapted online.
    Maml,
}

impl Method {
    /// Every method, in order.
    pub const ALL: [Method; 4] = [Method::FeRls, Method::Oracle, Method::Node, Method::Maml];

    /// Its key in JSON and CSV headers (`fe_rls`, ...).
    pub const fn key(self) -> &'static str {
        METHODS[self as usize]
    }
}

/// The methods' keys, in [`Method::ALL`]'s order (what summaries list).
pub const METHODS: [&str; 4] = ["fe_rls", "oracle", "node", "maml"];

/// One value per method, indexed by [`Method`]; serialised as the array
/// of the four, in [`Method::ALL`]'s order.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
#[serde(transparent)]
pub struct PerMethod<T>(pub [T; 4]);

impl<T> PerMethod<T> {
    /// `f` of each method.
    pub fn from_fn(mut f: impl FnMut(Method) -> T) -> Self {
        PerMethod(Method::ALL.map(&mut f))
    }

    /// Each method with its value, in order.
    pub fn iter(&self) -> impl Iterator<Item = (Method, &T)> {
        Method::ALL.into_iter().zip(&self.0)
    }

    /// The values alone, in order (a table's columns).
    pub fn values(&self) -> std::slice::Iter<'_, T> {
        self.0.iter()
    }

    /// `f` of each value.
    pub fn map<U>(self, f: impl FnMut(T) -> U) -> PerMethod<U> {
        PerMethod(self.0.map(f))
    }
}

impl<T> IntoIterator for PerMethod<T> {
    type Item = T;
    type IntoIter = std::array::IntoIter<T, 4>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.into_iter()
    }
}

impl<T> std::ops::Index<Method> for PerMethod<T> {
    type Output = T;
    fn index(&self, m: Method) -> &T {
        &self.0[m as usize]
    }
}

impl<T> std::ops::IndexMut<Method> for PerMethod<T> {
    fn index_mut(&mut self, m: Method) -> &mut T {
        &mut self.0[m as usize]
    }
}

/// Settings of the adaptive methods (FE-RLS and online MAML).
#[derive(Clone, Debug, serde::Serialize)]
pub struct OnlineConfig {
    /// RLS forgetting factor gamma in (0, 1]; 1 forgets nothing (the CLI's
    /// default is the paper's 0.95).
    pub forgetting: f64,
    /// RLS innovation gate probability; None turns the gate off.
    pub gate_probability: Option<f64>,
    /// Multiplies the manifest's residual variance to give the RLS noise R.
    pub noise_scale: f64,
    /// Recent samples MAML adapts on before each prediction.
    pub maml_buffer: usize,
}

/// The ridge the FE was trained with (its least-squares lambda).
fn lambda(fe: &Checkpoint) -> f64 {
    serde_json::from_value::<TrainConfig>(fe.manifest.training["config"].clone()).map(|c| c.lambda).unwrap_or(1e-3)
}

/// Batch least-squares coefficients of `fe` on `(x, u, dt, x_{t+1} - x_t)`
/// samples: the best fixed alpha for these data (the oracle).
pub fn oracle_alpha<'a>(fe: &Checkpoint, samples: impl Iterator<Item = (&'a [f32], &'a [f32], f32, &'a [f32])>) -> Result<Vec<f32>> {
    let m = &fe.model;
    let (n, k) = (m.state_dim(), m.num_basis());
    let mut ws = PhiWorkspace::new(m);
    let (mut phi, mut avg, mut y) = (vec![0f32; n * k], vec![0f32; n], vec![0f32; n]);
    let mut ne = NormalEquations::new(k, n);
    for (x, u, dt, increment) in samples {
        m.average_increment(x, u, dt, &mut ws, &mut avg)?;
        m.phi(x, u, dt, &mut ws, &mut phi)?;
        for i in 0..n {
            y[i] = increment[i] - avg[i];
        }
        ne.add(&phi, &y)?;
    }
    Ok(ne.solve(lambda(fe))?.iter().map(|a| *a as f32).collect())
}

/// The four predictors' state over one stream.
#[derive(Debug)]
pub struct Online<'m> {
    set: &'m ModelSet,
    rls: Rls,
    maml: MamlAdapter,
    ws: PhiWorkspace,
    node_ws: PhiWorkspace,
    phi: Vec<f32>,
    one: Vec<f32>,
    pred: Vec<f32>,
    avg: Vec<f32>,
    phi64: Vec<f64>,
    y64: Vec<f64>,
    alpha: Vec<f32>,
    /// Wall time spent per method (us).
    pub micros: PerMethod<f64>,
    /// The last step's error of the FE with alpha = 0 (its average function
    /// alone): the reference for what the coefficients add.
    pub average_only_error: f64,
}

fn squared_error(x: &[f32], pred: &[f32], next: &[f32]) -> f64 {
    let n = x.len();
    (0..n).map(|i| f64::from(x[i] + pred[i] - next[i]).powi(2)).sum::<f64>() / n as f64
}

impl<'m> Online<'m> {
    /// Fresh predictors over `set`: RLS at alpha = 0, its noise R from the FE
    /// manifest's residual variance, MAML with an empty buffer.
    pub fn new(set: &'m ModelSet, config: &OnlineConfig) -> Result<Self> {
        let fe = &set.fe.model;
        let (n, k) = (fe.state_dim(), fe.num_basis());
        let mut rls_config = RlsConfig::new(n);
        rls_config.forgetting = config.forgetting;
        rls_config.measurement_noise = set.fe.manifest.residual_variance.iter().map(|v| (v * config.noise_scale).max(1e-12)).collect();
        rls_config.gate_probability = config.gate_probability;
        Ok(Online {
            set,
            rls: Rls::new(k, n, rls_config).context("RLS configuration")?,
            maml: set.maml_adapter(config.maml_buffer)?,
            ws: PhiWorkspace::new(fe),
            node_ws: PhiWorkspace::new(&set.node.model),
            phi: vec![0f32; n * k],
            one: vec![0f32; n],
            pred: vec![0f32; n],
            avg: vec![0f32; n],
            phi64: vec![0f64; n * k],
            y64: vec![0f64; n],
            alpha: vec![0f32; k],
            micros: PerMethod::default(),
            average_only_error: f64::NAN,
        })
    }

    /// FE-RLS's filter: coefficients, covariance and update statistics.
    pub fn rls(&self) -> &Rls {
        &self.rls
    }

    /// FE-RLS's current coefficients.
    pub fn alpha(&self) -> Vec<f32> {
        self.rls.coefficients().iter().map(|c| *c as f32).collect()
    }

    /// MAML adapted to its recent buffer.
    pub fn maml_model(&self) -> Result<Model> {
        Ok(self.maml.adapted()?)
    }

    /// Squared one-step errors (mean over state dimensions) of every
    /// method on `(x, u, dt) -> next`, then the adaptive methods learn it.
    pub fn step(&mut self, x: &[f32], u: &[f32], dt: f32, next: &[f32], oracle: &[f32]) -> Result<PerMethod<f64>> {
        let fe = &self.set.fe.model;
        let n = x.len();
        let mut errors = PerMethod::<f64>::default();

        let clock = Instant::now();
        for (a, c) in self.alpha.iter_mut().zip(self.rls.coefficients()) {
            *a = *c as f32;
        }
        // Phi and the average once: they give the prediction, the alpha = 0
        // reference and the RLS measurement alike.
        fe.average_increment(x, u, dt, &mut self.ws, &mut self.avg)?;
        fe.phi(x, u, dt, &mut self.ws, &mut self.phi)?;
        let k = self.alpha.len();
        for i in 0..n {
            self.pred[i] = self.avg[i] + self.phi[i * k..(i + 1) * k].iter().zip(&self.alpha).map(|(p, a)| p * a).sum::<f32>();
        }
        errors[Method::FeRls] = squared_error(x, &self.pred, next);
        self.average_only_error = squared_error(x, &self.avg, next);
        for (d, p) in self.phi64.iter_mut().zip(&self.phi) {
            *d = f64::from(*p);
        }
        for i in 0..n {
            self.y64[i] = f64::from(next[i] - x[i] - self.avg[i]);
        }
        match self.rls.update(&self.phi64, &self.y64) {
            // Counted in the stats; the state is untouched, the stream goes on.
            Ok(_) | Err(grip_rls::RlsError::NumericFailure(_)) => {}
            Err(e) => return Err(e).context("RLS update"),
        }
        self.micros[Method::FeRls] += clock.elapsed().as_secs_f64() * 1e6;

        let clock = Instant::now();
        fe.predict_increment(oracle, x, u, dt, &mut self.ws, &mut self.phi, &mut self.pred)?;
        errors[Method::Oracle] = squared_error(x, &self.pred, next);
        self.micros[Method::Oracle] += clock.elapsed().as_secs_f64() * 1e6;

        let clock = Instant::now();
        let node = &self.set.node.model;
        node.predict_increment(&[1.0], x, u, dt, &mut self.node_ws, &mut self.one, &mut self.pred)?;
        errors[Method::Node] = squared_error(x, &self.pred, next);
        self.micros[Method::Node] += clock.elapsed().as_secs_f64() * 1e6;

        let clock = Instant::now();
        let adapted = self.maml.adapted()?;
        let mut aws = PhiWorkspace::new(&adapted);
        adapted.predict_increment(&[1.0], x, u, dt, &mut aws, &mut self.one, &mut self.pred)?;
        errors[Method::Maml] = squared_error(x, &self.pred, next);
        let y: Vec<f32> = (0..n).map(|i| next[i] - x[i]).collect();
        self.maml.observe(x, u, dt, &y);
        self.micros[Method::Maml] += clock.elapsed().as_secs_f64() * 1e6;
        Ok(errors)
    }
}
