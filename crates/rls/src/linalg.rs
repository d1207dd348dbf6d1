//! Small in-place kernels on row-major f64 slices. Hand-written so that the
//! update path never allocates (nalgebra's dynamic decompositions do), and
//! shaped so the inner loops vectorise: contiguous rows, independent lanes.

/// a . b, with four independent partial sums so that the additions do not
/// form one long dependency chain.
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0; 4];
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = a4.remainder().iter().zip(b4.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in a4.zip(b4) {
        for t in 0..4 {
            acc[t] += x[t] * y[t];
        }
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// y += a * x
#[inline(always)]
pub(crate) fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// out = init_scale * init + sum_m (+-) coef[m * coef_stride] * x_m over
/// `count` rows x_m of x (each of out's length): minus when `SUB`; `init =
/// None` is zero. Blocks of 8, 4, 2 and 1 outputs are accumulated in locals,
/// so the partial sums stay in registers instead of going through memory
/// once per row; each sum runs in the order of m, like a sequence of axpys.
#[inline(always)]
pub(crate) fn lincomb<const SUB: bool>(
    out: &mut [f64],
    init: Option<(&[f64], f64)>,
    coef: &[f64],
    coef_stride: usize,
    x: &[f64],
    count: usize,
) {
    let width = out.len();
    let terms = Terms { rows: x.chunks_exact(width).take(count), coefs: coef.iter().step_by(coef_stride.max(1)) };
    let mut i0 = 0;
    while i0 + 8 <= width {
        block::<8, SUB>(out, i0, init, terms.clone());
        i0 += 8;
    }
    if i0 + 4 <= width {
        block::<4, SUB>(out, i0, init, terms.clone());
        i0 += 4;
    }
    if i0 + 2 <= width {
        block::<2, SUB>(out, i0, init, terms.clone());
        i0 += 2;
    }
    if i0 < width {
        block::<1, SUB>(out, i0, init, terms);
    }
}

/// The (row, coefficient) pairs of one [`lincomb`].
#[derive(Clone)]
struct Terms<'a> {
    rows: std::iter::Take<std::slice::ChunksExact<'a, f64>>,
    coefs: std::iter::StepBy<std::slice::Iter<'a, f64>>,
}

#[inline(always)]
fn block<const W: usize, const SUB: bool>(out: &mut [f64], i0: usize, init: Option<(&[f64], f64)>, terms: Terms<'_>) {
    let mut acc = [0.0; W];
    if let Some((v, scale)) = init {
        for (a, v) in acc.iter_mut().zip(&v[i0..i0 + W]) {
            *a = scale * v;
        }
    }
    for (x_m, c) in terms.rows.zip(terms.coefs) {
        for (a, v) in acc.iter_mut().zip(&x_m[i0..i0 + W]) {
            if SUB {
                *a -= c * v;
            } else {
                *a += c * v;
            }
        }
    }
    out[i0..i0 + W].copy_from_slice(&acc);
}

/// In place, the lower Cholesky factor of the symmetric n x n matrix `a`:
/// only the lower triangle is read and overwritten (the upper one is left
/// alone), and the reciprocals of its diagonal go to `inv_diag`, so that the
/// solves multiply instead of dividing on their critical path. Returns false
/// when a pivot is not positive and finite, i.e. `a` is not SPD; `a` is then
/// partly overwritten.
#[inline(always)]
pub(crate) fn cholesky_in_place(a: &mut [f64], inv_diag: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let row_j = j * n;
        let d = a[row_j + j] - dot(&a[row_j..row_j + j], &a[row_j..row_j + j]);
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let l = d.sqrt();
        let inv = 1.0 / l;
        a[row_j + j] = l;
        inv_diag[j] = inv;
        let (upper, lower) = a.split_at_mut(row_j + n);
        let l_j = &upper[row_j..row_j + j];
        for row_i in lower.chunks_exact_mut(n) {
            row_i[j] = (row_i[j] - dot(&row_i[..j], l_j)) * inv;
        }
    }
    true
}

/// In place, x <- L^-1 x for the lower factor `l` (n x n, reciprocal
/// diagonal `inv_diag`) and a vector x.
#[inline(always)]
pub(crate) fn forward_solve(l: &[f64], inv_diag: &[f64], x: &mut [f64], n: usize) {
    for i in 0..n {
        x[i] = (x[i] - dot(&l[i * n..i * n + i], &x[..i])) * inv_diag[i];
    }
}

/// In place, X <- (L L^T)^-1 X for X of n rows of length `width` (row-major);
/// the rows are updated together so the inner loops run along contiguous rows.
#[inline(always)]
pub(crate) fn cholesky_solve_rows(l: &[f64], inv_diag: &[f64], x: &mut [f64], n: usize, width: usize) {
    for i in 0..n {
        let (done, rest) = x.split_at_mut(i * width);
        let row = &mut rest[..width];
        for (m, src) in done.chunks_exact(width).enumerate() {
            axpy(row, -l[i * n + m], src);
        }
        let inv = inv_diag[i];
        row.iter_mut().for_each(|v| *v *= inv);
    }
    for i in (0..n).rev() {
        let (head, later) = x.split_at_mut((i + 1) * width);
        let row = &mut head[i * width..];
        for (off, src) in later.chunks_exact(width).enumerate() {
            let m = i + 1 + off;
            axpy(row, -l[m * n + i], src);
        }
        let inv = inv_diag[i];
        row.iter_mut().for_each(|v| *v *= inv);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_and_solve_invert_a_small_spd_matrix() {
        let a = [4.0, 2.0, 0.4, 2.0, 5.0, 1.0, 0.4, 1.0, 3.0];
        let mut l = a;
        let mut inv = [0.0; 3];
        assert!(cholesky_in_place(&mut l, &mut inv, 3));
        for i in 0..3 {
            assert_eq!(inv[i], 1.0 / l[i * 3 + i]);
        }
        // L L^T reproduces A.
        for i in 0..3 {
            for j in 0..=i {
                let v: f64 = (0..=j).map(|m| l[i * 3 + m] * l[j * 3 + m]).sum();
                assert!((v - a[i * 3 + j]).abs() < 1e-12);
            }
        }
        // Two right-hand sides at once: A X = B.
        let b = [1.0, 2.0, -1.0, 0.5, 3.0, 0.0];
        let mut x = b;
        cholesky_solve_rows(&l, &inv, &mut x, 3, 2);
        for i in 0..3 {
            for c in 0..2 {
                let v: f64 = (0..3).map(|m| a[i * 3 + m] * x[m * 2 + c]).sum();
                assert!((v - b[i * 2 + c]).abs() < 1e-12);
            }
        }
        // Forward solve: L w = e.
        let e = [1.0, -2.0, 0.5];
        let mut w = e;
        forward_solve(&l, &inv, &mut w, 3);
        for i in 0..3 {
            let v: f64 = (0..=i).map(|m| l[i * 3 + m] * w[m]).sum();
            assert!((v - e[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn cholesky_rejects_indefinite_and_nan() {
        for bad in [[1.0, 2.0, 2.0, 1.0], [1.0, 0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, f64::INFINITY]] {
            let mut a = bad;
            assert!(!cholesky_in_place(&mut a, &mut [0.0; 2], 2), "{bad:?}");
        }
    }
}
