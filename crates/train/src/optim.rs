//! Adam with global gradient-norm clipping.

use candle_core::backprop::GradStore;
use candle_core::{Result, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};

/// Adam (candle's AdamW without weight decay) that first scales the
/// gradients down to a global norm of at most `clip`.
#[derive(Debug)]
pub struct ClippedAdam {
    adam: AdamW,
    vars: Vec<Var>,
    clip: f64,
}

impl ClippedAdam {
    /// Adam over `vars` at `learning_rate`, clipping the gradient norm to `clip`.
    pub fn new(vars: Vec<Var>, learning_rate: f64, clip: f64) -> Result<Self> {
        // weight_decay 0 makes AdamW plain Adam.
        let params = ParamsAdamW { lr: learning_rate, weight_decay: 0.0, ..Default::default() };
        Ok(ClippedAdam { adam: AdamW::new(vars.clone(), params)?, vars, clip })
    }

    /// Scales the gradients to norm <= clip, steps, and returns the norm.
    pub fn step(&mut self, grads: &mut GradStore) -> Result<f64> {
        let mut sq = 0f64;
        for v in &self.vars {
            if let Some(g) = grads.get(v.as_tensor()) {
                sq += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
            }
        }
        let norm = sq.sqrt();
        if !norm.is_finite() {
            return Err(candle_core::Error::Msg(format!("gradient norm is {norm}; training diverged")));
        }
        if norm > self.clip {
            let scale = self.clip / norm;
            for v in &self.vars {
                if let Some(g) = grads.remove(v.as_tensor()) {
                    grads.insert(v.as_tensor(), g.affine(scale, 0.0)?);
                }
            }
        }
        self.adam.step(grads)?;
        Ok(norm)
    }
}
