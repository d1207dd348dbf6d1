//! Fused candle ops for the hidden layers: `act(pre + bias)` in one pass
//! forward, `grad * act'(y)` in one pass backward. Unfused, candle spends
//! more time in these element-wise passes (a broadcast add, the activation,
//! and three ops for its derivative) than in the matmuls. The activation is
//! the shared rational tanh, so training and inference compute the same
//! function.

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use grip_fe::activation::bias_act_in_place;
use grip_fe::Activation;

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = s else {
        return Err(candle_core::Error::Msg(format!("{what}: only f32 is supported")));
    };
    let (start, end) = l.contiguous_offsets().ok_or_else(|| candle_core::Error::Msg(format!("{what}: input must be contiguous")))?;
    Ok(&data[start..end])
}

/// `act(pre + bias)` for `pre: [M, R, O]`, `bias: [M, 1, O]`.
struct BiasAct(Activation);

impl CustomOp2 for BiasAct {
    fn name(&self) -> &'static str {
        "grip-bias-act"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let pre = f32_slice(s1, l1, "bias-act pre-activation")?;
        let bias = f32_slice(s2, l2, "bias-act bias")?;
        let (m, r, o) = l1.shape().dims3()?;
        if l2.shape().dims3()? != (m, 1, o) {
            return Err(candle_core::Error::Msg(format!("bias-act: bias shape {:?} for input {:?}", l2.shape(), l1.shape())));
        }
        let mut out = pre.to_vec();
        for (mi, out_m) in out.chunks_exact_mut(r * o).enumerate() {
            bias_act_in_place(out_m, &bias[mi * o..(mi + 1) * o], self.0);
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(&self, _pre: &Tensor, _bias: &Tensor, res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let d_pre = grad.contiguous()?.apply_op2_no_bwd(&res.contiguous()?, &ActGrad(self.0))?;
        // candle's generic reduction over a middle axis is strided and was
        // the slowest op of a step; rows are contiguous here.
        let d_bias = d_pre.apply_op1_no_bwd(&SumRows)?;
        Ok((Some(d_pre), Some(d_bias)))
    }
}

/// `grad * act'(y)` from the activation's output `y`.
struct ActGrad(Activation);

impl CustomOp2 for ActGrad {
    fn name(&self) -> &'static str {
        "grip-act-grad"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(s1, l1, "activation gradient")?;
        let y = f32_slice(s2, l2, "activation output")?;
        if g.len() != y.len() {
            return Err(candle_core::Error::Msg("activation gradient: shape mismatch".into()));
        }
        let out = g.iter().zip(y).map(|(g, y)| g * self.0.derivative_from_output(*y)).collect();
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// `[M, R, O] -> [M, 1, O]`, summing over R.
struct SumRows;

impl candle_core::CustomOp1 for SumRows {
    fn name(&self) -> &'static str {
        "grip-sum-rows"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let v = f32_slice(s, l, "row sum")?;
        let (m, r, o) = l.shape().dims3()?;
        let mut out = vec![0f32; m * o];
        for (mi, acc) in out.chunks_exact_mut(o).enumerate() {
            for row in v[mi * r * o..(mi + 1) * r * o].chunks_exact(o) {
                acc.iter_mut().zip(row).for_each(|(a, x)| *a += x);
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((m, 1, o))))
    }
}

/// Hidden layer epilogue: `act(pre + bias)`.
pub fn bias_act(pre: &Tensor, bias: &Tensor, act: Activation) -> Result<Tensor> {
    pre.contiguous()?.apply_op2(&bias.contiguous()?, BiasAct(act))
}
