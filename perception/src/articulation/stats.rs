//! Small statistics helpers: the F distribution's survival function (for the drift test) and
//! the block-means drift test itself.

use nalgebra::Vector3;

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error about 1e-15).
fn ln_gamma(x: f64) -> f64 {
    const COEFFICIENTS: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection keeps the series in its accurate range.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut sum = COEFFICIENTS[0];
    for (i, c) in COEFFICIENTS.iter().enumerate().skip(1) {
        sum += c / (x + i as f64);
    }
    let t = x + 7.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

/// Continued fraction of the incomplete beta function (modified Lentz).
fn beta_continued_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..300 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < TINY { TINY } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < TINY { TINY } else { c };
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < TINY { TINY } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < TINY { TINY } else { c };
        d = 1.0 / d;
        let delta = d * c;
        h *= delta;
        if (delta - 1.0).abs() < 1e-13 {
            break;
        }
    }
    h
}

/// Regularised incomplete beta function I_x(a, b).
fn regularized_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front = (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_continued_fraction(a, b, x) / a
    } else {
        1.0 - front * beta_continued_fraction(b, a, 1.0 - x) / b
    }
}

/// P(F > f) for an F distribution with `d1` and `d2` degrees of freedom.
pub(crate) fn f_survival(f: f64, d1: f64, d2: f64) -> f64 {
    if !f.is_finite() {
        return if f > 0.0 { 0.0 } else { 1.0 };
    }
    if f <= 0.0 {
        return 1.0;
    }
    regularized_beta(0.5 * d2, 0.5 * d1, d2 / (d2 + d1 * f)).clamp(0.0, 1.0)
}

/// One-way ANOVA over contiguous time blocks: do the block means of the residual vectors differ
/// more than the scatter inside the blocks allows? Returns the p-value (1 when there are too few
/// residuals to test). It uses the observed scatter, not the assumed sigma, so a slow drift is
/// caught even when the noise model is pessimistic.
pub(crate) fn block_drift_p_value(residuals: &[Vector3<f64>], blocks: usize) -> f64 {
    let n = residuals.len();
    if blocks < 2 || n < 2 * blocks {
        return 1.0;
    }
    let grand = residuals.iter().sum::<Vector3<f64>>() / n as f64;
    let mut between = 0.0;
    let mut within = 0.0;
    for b in 0..blocks {
        let block = &residuals[b * n / blocks..(b + 1) * n / blocks];
        let mean = block.iter().sum::<Vector3<f64>>() / block.len() as f64;
        between += block.len() as f64 * (mean - grand).norm_squared();
        within += block.iter().map(|r| (r - mean).norm_squared()).sum::<f64>();
    }
    let d1 = 3.0 * (blocks as f64 - 1.0);
    let d2 = 3.0 * (n - blocks) as f64;
    if within <= f64::MIN_POSITIVE {
        return if between <= f64::MIN_POSITIVE { 1.0 } else { 0.0 };
    }
    f_survival((between / d1) / (within / d2), d1, d2)
}

/// F-test of a linear trend over time in the residual vectors (the most sensitive test for
/// a slow monotone motion). Returns the p-value (1 when there are too few residuals).
pub(crate) fn trend_p_value(times_s: &[f64], residuals: &[Vector3<f64>]) -> f64 {
    let n = residuals.len();
    if n < 4 || times_s.len() != n {
        return 1.0;
    }
    let t_mean = times_s.iter().sum::<f64>() / n as f64;
    let r_mean = residuals.iter().sum::<Vector3<f64>>() / n as f64;
    let spread: f64 = times_s.iter().map(|t| (t - t_mean).powi(2)).sum();
    if spread <= f64::MIN_POSITIVE {
        return 1.0;
    }
    let slope = times_s.iter().zip(residuals).map(|(t, r)| (r - r_mean) * (t - t_mean)).sum::<Vector3<f64>>() / spread;
    let explained = slope.norm_squared() * spread;
    let left: f64 =
        times_s.iter().zip(residuals).map(|(t, r)| (r - r_mean - slope * (t - t_mean)).norm_squared()).sum();
    let (d1, d2) = (3.0, 3.0 * (n as f64 - 2.0));
    if left <= f64::MIN_POSITIVE {
        return if explained <= f64::MIN_POSITIVE { 1.0 } else { 0.0 };
    }
    f_survival((explained / d1) / (left / d2), d1, d2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f_survival_matches_tables() {
        // F(3, 30) upper 5% point 2.922; F(6, 60) upper 1% point 3.119; F(1, 1) median 1.
        assert!((f_survival(2.922, 3.0, 30.0) - 0.05).abs() < 1e-3);
        assert!((f_survival(3.119, 6.0, 60.0) - 0.01).abs() < 1e-3);
        assert!((f_survival(1.0, 1.0, 1.0) - 0.5).abs() < 1e-9);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
    }
}
