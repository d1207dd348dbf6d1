//! Quantiles of the standard normal and chi-square distributions, for the
//! innovation gate. Computed once per estimator, so accuracy matters more
//! than speed.

/// Inverse of the standard normal CDF (Acklam's rational approximation,
/// relative error below 1.2e-9 over (0, 1)). Returns +-inf at 0 and 1 and
/// NaN outside [0, 1].
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] =
        [-5.447_609_879_822_406e1, 1.615_858_368_580_409e2, -1.556_989_798_598_866e2, 6.680_131_188_771_972e1, -1.328_068_155_288_572e1];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [7.784_695_709_041_462e-3, 3.224_671_290_700_398e-1, 2.445_134_137_142_996, 3.754_408_661_907_416];
    const P_LOW: f64 = 0.02425;

    if p.is_nan() || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    // Tails share one rational function in q = sqrt(-2 ln(tail)).
    let tail = |t: f64| {
        let q = (-2.0 * t.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5]) / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail(p)
    } else if p > 1.0 - P_LOW {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Quantile of the chi-square distribution with `dof` degrees of freedom:
/// the x with P(X <= x) = p. Wilson–Hilferty gives the starting point (about
/// 1% off at dof = 1 and worse in the far tail); Newton steps on the exact
/// CDF (regularised incomplete gamma) then make it accurate to ~1e-12.
/// Returns NaN for p outside (0, 1) or dof = 0.
pub fn chi_square_quantile(p: f64, dof: usize) -> f64 {
    if dof == 0 || p.is_nan() || p <= 0.0 || p >= 1.0 {
        return f64::NAN;
    }
    let a = dof as f64 / 2.0;
    let ln_gamma_a = ln_gamma_half_integer(dof);
    let nu = dof as f64;
    let z = normal_quantile(p);
    let h = 2.0 / (9.0 * nu);
    let base = 1.0 - h + z * h.sqrt();
    // WH goes negative for small p and few dof; any positive start works.
    let mut x = if base > 0.0 { nu * base * base * base } else { 0.5 * nu };
    for _ in 0..100 {
        // Residual on the smaller tail keeps precision for p near 1.
        let (lower, upper) = regularized_gamma(a, 0.5 * x, ln_gamma_a);
        let residual = if p > 0.5 { (1.0 - p) - upper } else { lower - p };
        let density = (-(0.5 * x) + (a - 1.0) * (0.5 * x).ln() - ln_gamma_a).exp() * 0.5;
        if density <= 0.0 || !density.is_finite() {
            break;
        }
        let step = residual / density;
        let next = if x - step > 0.0 { x - step } else { 0.5 * x };
        let done = (next - x).abs() <= 1e-14 * x;
        x = next;
        if done {
            break;
        }
    }
    x
}

/// ln Gamma(dof / 2), exact up to rounding: Gamma(m) = (m - 1)! and
/// Gamma(m + 1/2) = sqrt(pi) * prod_{i < m} (i + 1/2).
fn ln_gamma_half_integer(dof: usize) -> f64 {
    let m = dof / 2;
    if dof % 2 == 1 {
        0.5 * std::f64::consts::PI.ln() + (0..m).map(|i| (i as f64 + 0.5).ln()).sum::<f64>()
    } else {
        (1..m).map(|i| (i as f64).ln()).sum()
    }
}

/// (P(a, x), Q(a, x)), the regularised lower and upper incomplete gamma
/// functions: series below x = a + 1, Lentz continued fraction above
/// (Numerical Recipes, gser / gcf).
fn regularized_gamma(a: f64, x: f64, ln_gamma_a: f64) -> (f64, f64) {
    const EPS: f64 = 1e-16;
    const TINY: f64 = 1e-300;
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    let prefactor = (-x + a * x.ln() - ln_gamma_a).exp();
    if x < a + 1.0 {
        let mut ap = a;
        let mut term = 1.0 / a;
        let mut sum = term;
        for _ in 0..10_000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * EPS {
                break;
            }
        }
        let lower = (sum * prefactor).min(1.0);
        (lower, 1.0 - lower)
    } else {
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / TINY;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < TINY {
                d = TINY;
            }
            c = b + an / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < EPS {
                break;
            }
        }
        let upper = (prefactor * h).min(1.0);
        (1.0 - upper, upper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn normal_quantile_matches_reference_values() {
        assert_eq!(normal_quantile(0.5), 0.0);
        assert!(rel(normal_quantile(0.975), 1.959_963_984_540_054) < 1e-8);
        assert!(rel(normal_quantile(0.999), 3.090_232_306_167_814) < 1e-8);
        assert!(rel(normal_quantile(0.001), -3.090_232_306_167_814) < 1e-8);
        assert!(rel(normal_quantile(0.841_344_746_068_543), 1.0) < 1e-8);
        assert!(rel(normal_quantile(1e-10), -6.361_340_902_404_056) < 1e-8);
        assert!(normal_quantile(1.5).is_nan());
        assert_eq!(normal_quantile(1.0), f64::INFINITY);
    }

    #[test]
    fn chi_square_quantile_matches_tables() {
        // (p, dof, tabulated quantile)
        let table = [
            (0.999, 2, 13.816),
            (0.999, 6, 22.458),
            (0.99, 1, 6.635),
            (0.999, 1, 10.828),
            (0.95, 1, 3.841),
            (0.95, 6, 12.592),
            (0.99, 3, 11.345),
            (0.999, 3, 16.266),
            (0.999, 10, 29.588),
            (0.99, 12, 26.217),
            (0.5, 4, 3.357),
            (0.05, 6, 1.635),
        ];
        for (p, dof, expected) in table {
            let x = chi_square_quantile(p, dof);
            assert!(rel(x, expected) < 1e-3, "chi2({p}, {dof}) = {x}, table {expected}");
        }
    }

    #[test]
    fn chi_square_quantile_matches_closed_forms() {
        // dof = 2: x = -2 ln(1 - p); dof = 1: x = z_{(1+p)/2}^2.
        for p in [0.5, 0.9, 0.99, 0.999, 0.9999] {
            let two = chi_square_quantile(p, 2);
            assert!(rel(two, -2.0 * (1.0 - p).ln()) < 1e-10, "dof 2, p {p}");
            let one = chi_square_quantile(p, 1);
            let z = normal_quantile(0.5 * (1.0 + p));
            assert!(rel(one, z * z) < 1e-7, "dof 1, p {p}: {one} vs {}", z * z);
        }
    }

    #[test]
    fn chi_square_quantile_rejects_bad_arguments() {
        assert!(chi_square_quantile(0.0, 3).is_nan());
        assert!(chi_square_quantile(1.0, 3).is_nan());
        assert!(chi_square_quantile(0.5, 0).is_nan());
        assert!(chi_square_quantile(f64::NAN, 3).is_nan());
    }
}
