//! Summary statistics and Welch's t-test, the comparison the paper reports between conditions.
//!
//! The Student-t distribution function is computed from the regularised incomplete beta
//! function (continued fraction, modified Lentz), so the crate needs no statistics library.

/// Arithmetic mean; `None` for an empty sample.
pub fn mean(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() {
        None
    } else {
        Some(xs.iter().sum::<f64>() / xs.len() as f64)
    }
}

/// Unbiased sample variance (divides by n − 1); `None` when n < 2.
pub fn variance(xs: &[f64]) -> Option<f64> {
    if xs.len() < 2 {
        return None;
    }
    let m = mean(xs)?;
    Some(xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (xs.len() - 1) as f64)
}

/// Sample standard deviation (n − 1); `None` when n < 2.
pub fn std_dev(xs: &[f64]) -> Option<f64> {
    variance(xs).map(f64::sqrt)
}

/// Standard error of the mean, sd / √n; `None` when n < 2.
pub fn sem(xs: &[f64]) -> Option<f64> {
    std_dev(xs).map(|s| s / (xs.len() as f64).sqrt())
}

/// The result of Welch's unequal-variance t-test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Welch {
    /// t = (mean a − mean b) / √(s²a/na + s²b/nb).
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
}

/// Welch's t-test of a against b, or why it cannot be computed.
pub fn welch(a: &[f64], b: &[f64]) -> Result<Welch, String> {
    if a.len() < 2 || b.len() < 2 {
        return Err(format!(
            "needs at least 2 runs in each group (n = {} and {})",
            a.len(),
            b.len()
        ));
    }
    let (ma, mb) = (mean(a).unwrap_or(0.0), mean(b).unwrap_or(0.0));
    let va = variance(a).unwrap_or(0.0) / a.len() as f64;
    let vb = variance(b).unwrap_or(0.0) / b.len() as f64;
    let se2 = va + vb;
    if se2 <= 0.0 || !se2.is_finite() {
        return Err("both groups have zero variance".to_string());
    }
    let t = (ma - mb) / se2.sqrt();
    let df = se2 * se2 / (va * va / (a.len() - 1) as f64 + vb * vb / (b.len() - 1) as f64);
    Ok(Welch {
        t,
        df,
        p: two_sided_p(t, df),
    })
}

/// Two-sided p-value P(|T| ≥ |t|) for Student's t with `df` degrees of freedom.
pub fn two_sided_p(t: f64, df: f64) -> f64 {
    if t.is_infinite() {
        return 0.0;
    }
    // P(|T| ≥ |t|) = I_{df/(df+t²)}(df/2, 1/2).
    inc_beta(df / (df + t * t), df / 2.0, 0.5).clamp(0.0, 1.0)
}

/// Student-t cumulative distribution function P(T ≤ t).
pub fn t_cdf(t: f64, df: f64) -> f64 {
    let tail = 0.5 * two_sided_p(t, df);
    if t >= 0.0 { 1.0 - tail } else { tail }
}

/// ln Γ(x) for x > 0 (Lanczos approximation, g = 7, 9 terms; relative error ≈ 1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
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
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised incomplete beta function I_x(a, b) for a, b > 0 and x in [0, 1].
pub fn inc_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    // The continued fraction converges fast only below the mean; use the symmetry
    // I_x(a, b) = 1 − I_{1−x}(b, a) above it.
    if x < (a + 1.0) / (a + b + 2.0) {
        ln_front.exp() * beta_cf(x, a, b) / a
    } else {
        1.0 - ln_front.exp() * beta_cf(1.0 - x, b, a) / b
    }
}

/// The continued fraction of the incomplete beta function, by the modified Lentz method.
fn beta_cf(x: f64, a: f64, b: f64) -> f64 {
    const TINY: f64 = 1e-300;
    const EPS: f64 = 1e-15;
    let mut c = 1.0;
    let mut d = 1.0 - (a + b) * x / (a + 1.0);
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..=500 {
        let m = m as f64;
        // Even step: d_{2m} = m (b − m) x / ((a + 2m − 1)(a + 2m)).
        let num = m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m));
        d = 1.0 + num * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + num / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        h *= d * c;
        // Odd step: d_{2m+1} = −(a + m)(a + b + m) x / ((a + 2m)(a + 2m + 1)).
        let num = -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0));
        d = 1.0 + num * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + num / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let step = d * c;
        h *= step;
        if (step - 1.0).abs() < EPS {
            break;
        }
    }
    h
}

/// Median of the values; `None` when empty.
pub fn median(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b} (tol {tol})");
    }

    #[test]
    fn mean_sd_sem() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0];
        close(mean(&a).unwrap(), 3.0, 1e-12);
        close(variance(&a).unwrap(), 2.5, 1e-12);
        close(sem(&a).unwrap(), (2.5f64 / 5.0).sqrt(), 1e-12);
        assert_eq!(sem(&[1.0]), None);
        assert_eq!(mean(&[]), None);
        close(median(&[3.0, 1.0, 2.0]).unwrap(), 2.0, 0.0);
        close(median(&[4.0, 1.0, 2.0, 3.0]).unwrap(), 2.5, 0.0);
    }

    #[test]
    fn welch_by_hand() {
        // s²a/na = 2.5/5 = 0.5, s²b/nb = 10/5 = 2: t = −3/√2.5, df = 2.5² / (0.5²/4 + 2²/4).
        let w = welch(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 4.0, 6.0, 8.0, 10.0]).unwrap();
        close(w.t, -1.897_366_596, 1e-8);
        close(w.df, 6.25 / 1.0625, 1e-10);
        close(w.df, 5.882_352_9, 1e-6);
        // Independent value: numerical integration of the t density (Simpson, 2·10⁵ panels).
        close(w.p, 0.107_531, 1e-5);
        assert!(welch(&[1.0], &[1.0, 2.0]).is_err());
        assert!(welch(&[1.0, 1.0], &[2.0, 2.0]).is_err());
    }

    #[test]
    fn t_table_values() {
        close(two_sided_p(2.228, 10.0), 0.05, 2e-4);
        close(two_sided_p(3.169, 10.0), 0.01, 1e-4);
        close(two_sided_p(1.96, 1e7), 0.05, 1e-4);
        close(two_sided_p(0.0, 5.0), 1.0, 1e-12);
        // df = 1 is the Cauchy distribution: P(T ≤ t) = 1/2 + atan(t)/π.
        close(
            t_cdf(1.5, 1.0),
            0.5 + 1.5f64.atan() / std::f64::consts::PI,
            1e-12,
        );
        close(
            t_cdf(-1.5, 1.0),
            0.5 - 1.5f64.atan() / std::f64::consts::PI,
            1e-12,
        );
    }

    #[test]
    fn incomplete_beta_closed_forms() {
        for &x in &[0.0, 0.1, 0.37, 0.5, 0.9, 1.0] {
            close(inc_beta(x, 1.0, 1.0), x, 1e-13);
            close(inc_beta(x, 3.0, 1.0), x * x * x, 1e-13);
            close(inc_beta(x, 2.5, 1.0), x.powf(2.5), 1e-13);
            // I_x(1, b) = 1 − (1 − x)^b.
            close(inc_beta(x, 1.0, 4.0), 1.0 - (1.0 - x).powi(4), 1e-13);
        }
        // I_x(1/2, 1/2) = (2/π) asin(√x).
        close(
            inc_beta(0.3, 0.5, 0.5),
            2.0 / std::f64::consts::PI * 0.3f64.sqrt().asin(),
            1e-12,
        );
        close(ln_gamma(5.0), 24f64.ln(), 1e-12);
        close(ln_gamma(0.5), std::f64::consts::PI.sqrt().ln(), 1e-12);
    }
}
