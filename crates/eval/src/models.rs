//! Trains, saves and loads the three models of an evaluation (FE, static
//! NODE, MAML) as checkpoints, so `--models DIR` can reuse them.

use anyhow::{Context, Result};
use grip_fe::{Architecture, Checkpoint, Manifest, Model, ModelKind};
use grip_train::FunctionData;
use grip_train::{maml::MamlAdapter, node::matched_architecture, Progress, TrainConfig, Trained};
use std::path::Path;
use std::time::Instant;

/// The three trained models of one seed.
#[derive(Debug, Clone)]
pub struct ModelSet {
    /// The function encoder (FE-RLS and the batch oracle).
    pub fe: Checkpoint,
    /// The static neural ODE, parameter-matched to the FE.
    pub node: Checkpoint,
    /// The meta-trained MAML model, adapted online by the evaluations.
    pub maml: Checkpoint,
}

pub(crate) fn checkpoint(trained: &Trained, seconds: f64, config: &TrainConfig, dt: f64, data: serde_json::Value) -> Result<Checkpoint> {
    let residual_variance =
        if trained.residual_variance.is_empty() { vec![0.0; trained.model.state_dim()] } else { trained.residual_variance.clone() };
    let manifest = Manifest {
        schema_version: 0,
        model_id: String::new(),
        architecture: trained.model.arch.clone(),
        normalization: trained.model.norm.clone(),
        dt,
        residual_variance,
        training: serde_json::json!({
            "config": config,
            "y_scale": trained.y_scale,
            "best_validation_relative_mse": trained.best_validation,
            "wall_seconds": seconds,
            "history": trained.history,
        }),
        data,
    };
    Ok(Checkpoint::new(trained.model.clone(), manifest)?)
}

/// Trains FE, then NODE and MAML with parameter counts matched to it.
pub fn train_all(
    fe_arch: &Architecture,
    config: &TrainConfig,
    train: &[FunctionData],
    validation: &[FunctionData],
    dt: f64,
    data: serde_json::Value,
    progress: &mut dyn FnMut(&Progress),
) -> Result<ModelSet> {
    let clock = Instant::now();
    let fe =
        grip_train::fe::train_function_encoder(fe_arch, config, train, validation, progress).context("training the function encoder")?;
    let fe = checkpoint(&fe, clock.elapsed().as_secs_f64(), config, dt, data.clone())?;
    let clock = Instant::now();
    let node_arch = matched_architecture(fe_arch, ModelKind::NeuralOde);
    let node = grip_train::node::train_neural_ode(&node_arch, config, train, validation, progress).context("training the neural ODE")?;
    let node = checkpoint(&node, clock.elapsed().as_secs_f64(), config, dt, data.clone())?;
    let clock = Instant::now();
    let maml_arch = matched_architecture(fe_arch, ModelKind::Maml);
    let maml = grip_train::maml::train_maml(&maml_arch, config, train, validation, progress).context("training MAML")?;
    let maml = checkpoint(&maml, clock.elapsed().as_secs_f64(), config, dt, data)?;
    Ok(ModelSet { fe, node, maml })
}

impl ModelSet {
    /// Saves the three checkpoints as `dir/fe`, `dir/node` and `dir/maml`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        for (name, c) in [("fe", &self.fe), ("node", &self.node), ("maml", &self.maml)] {
            c.save(&dir.join(name)).with_context(|| format!("saving the {name} model under {}", dir.display()))?;
        }
        Ok(())
    }

    /// Loads what [`save`](Self::save) wrote, checking each checkpoint's model kind.
    pub fn load(dir: &Path) -> Result<Self> {
        let load = |name: &str, kind: ModelKind| -> Result<Checkpoint> {
            let path = dir.join(name);
            let c = Checkpoint::load(&path).with_context(|| format!("loading the {name} model from {}", path.display()))?;
            anyhow::ensure!(c.model.arch.kind == kind, "{} holds a {:?} model, expected {kind:?}", path.display(), c.model.arch.kind);
            Ok(c)
        };
        Ok(ModelSet {
            fe: load("fe", ModelKind::FunctionEncoder)?,
            node: load("node", ModelKind::NeuralOde)?,
            maml: load("maml", ModelKind::Maml)?,
        })
    }

    /// The online MAML adapter from the MAML checkpoint's recorded settings.
    pub fn maml_adapter(&self, buffer: usize) -> Result<MamlAdapter> {
        Ok(MamlAdapter::from_checkpoint(&self.maml, buffer)?)
    }
}

/// A model's prediction of x_{t+1} - x_t with fixed coefficients.
pub fn static_increment(
    model: &Model,
    alpha: &[f32],
    x: &[f32],
    dt: f32,
    ws: &mut grip_fe::PhiWorkspace,
    phi: &mut [f32],
    out: &mut [f32],
) -> Result<()> {
    model.predict_increment(alpha, x, &[], dt, ws, phi, out)?;
    Ok(())
}
