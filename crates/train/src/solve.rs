//! Batched solve of symmetric positive definite systems by Gauss-Jordan
//! elimination in plain tensor ops, so autodiff flows through the
//! least-squares coefficients into the basis weights. No pivoting is needed
//! for SPD matrices (G + lambda I with lambda > 0); k is small (<= 32), so k
//! rounds of four broadcast ops are cheap.

use candle_core::{Device, Result, Tensor};

/// Solves `a x = b` for `a: [B, k, k]` SPD and `b: [B, k, c]`.
pub fn spd_solve(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let k = a.dim(1)?;
    let mut aug = Tensor::cat(&[a, b], 2)?;
    for i in 0..k {
        let pivot = aug.narrow(1, i, 1)?.narrow(2, i, 1)?; // [B,1,1]
        let row = aug.narrow(1, i, 1)?.broadcast_div(&pivot)?; // [B,1,k+c]
        let col = aug.narrow(2, i, 1)?; // [B,k,1]
                                        // Row i becomes row/pivot, the others lose col_j * row: subtracting
                                        // (col - e_i) x row does both at once.
        let e_i = unit(k, i, aug.device())?;
        aug = aug.sub(&col.broadcast_sub(&e_i)?.broadcast_mul(&row)?)?;
    }
    aug.narrow(2, k, aug.dim(2)? - k)
}

fn unit(k: usize, i: usize, device: &Device) -> Result<Tensor> {
    let mut v = vec![0f32; k];
    v[i] = 1.0;
    Tensor::from_vec(v, (1, k, 1), device)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn solves_spd_batches() {
        let dev = Device::Cpu;
        let a =
            Tensor::from_vec(vec![4f32, 1., 0.5, 1., 3., 0.2, 0.5, 0.2, 2., 2., 0., 0., 0., 1., 0., 0., 0., 5.], (2, 3, 3), &dev).unwrap();
        let x = Tensor::from_vec(vec![1f32, -2., 0.5, 3., 1., -1.], (2, 3, 1), &dev).unwrap();
        let b = a.matmul(&x).unwrap();
        let got = spd_solve(&a, &b).unwrap();
        let diff = got.sub(&x).unwrap().abs().unwrap().max_keepdim(1).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(diff.iter().all(|d| *d < 1e-5), "{diff:?}");
    }
}
