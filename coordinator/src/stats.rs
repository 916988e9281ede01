//! Statistics of runs and reports: mean and standard deviation, percentiles, the
//! Mann-Whitney U test (two-sided, normal approximation with tie and continuity
//! correction), and the two-sample Kolmogorov-Smirnov test (asymptotic
//! Kolmogorov distribution).

use serde::Serialize;

/// Mean and sample standard deviation (n − 1; 0 for one value, NaN for none).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// erfc(x), Numerical Recipes' Chebyshev fit: fractional error below 1.2e-7.
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// P(Z > z) for a standard normal Z.
pub fn normal_sf(z: f64) -> f64 {
    0.5 * erfc(z / std::f64::consts::SQRT_2)
}

/// The result of a Mann-Whitney U test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MannWhitney {
    /// U of the first sample: pairs (a, b) with a > b, ties counting one half.
    pub u: f64,
    /// The normal deviate used (with continuity correction).
    pub z: f64,
    /// Two-sided p-value.
    pub p: f64,
}

/// Mann-Whitney U test of `a` against `b`, two-sided, normal approximation with
/// the tie correction of the variance and a continuity correction of 0.5.
/// `None` when a sample is empty.
pub fn mann_whitney_u(a: &[f64], b: &[f64]) -> Option<MannWhitney> {
    let (n1, n2) = (a.len(), b.len());
    if n1 == 0 || n2 == 0 {
        return None;
    }
    let mut all: Vec<(f64, bool)> = a
        .iter()
        .map(|&v| (v, true))
        .chain(b.iter().map(|&v| (v, false)))
        .collect();
    all.sort_by(|x, y| x.0.total_cmp(&y.0));
    let n = all.len();
    let mut rank_sum_a = 0.0;
    let mut tie_term = 0.0;
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && all[j].0 == all[i].0 {
            j += 1;
        }
        let t = (j - i) as f64;
        let rank = (i + j + 1) as f64 / 2.0; // mean of ranks i+1 ..= j
        rank_sum_a += rank * all[i..j].iter().filter(|x| x.1).count() as f64;
        tie_term += t * t * t - t;
        i = j;
    }
    let (n1f, n2f, nf) = (n1 as f64, n2 as f64, n as f64);
    let u1 = rank_sum_a - n1f * (n1f + 1.0) / 2.0;
    let mu = n1f * n2f / 2.0;
    let var = n1f * n2f / 12.0 * ((nf + 1.0) - tie_term / (nf * (nf - 1.0)));
    if var <= 0.0 {
        // Every value tied: no evidence of a difference.
        return Some(MannWhitney {
            u: u1,
            z: 0.0,
            p: 1.0,
        });
    }
    let u = u1.max(n1f * n2f - u1);
    let z = ((u - mu - 0.5) / var.sqrt()).max(0.0);
    let p = (2.0 * normal_sf(z)).min(1.0);
    Some(MannWhitney { u: u1, z, p })
}

/// Q(λ) = P(K > λ) of the Kolmogorov distribution.
pub fn kolmogorov_sf(lambda: f64) -> f64 {
    if lambda <= 0.0 {
        return 1.0;
    }
    if lambda < 1.18 {
        // The theta-function form converges fast for small λ.
        let pi2 = std::f64::consts::PI.powi(2);
        let s: f64 = (1..=20)
            .map(|k| {
                let m = (2 * k - 1) as f64;
                (-m * m * pi2 / (8.0 * lambda * lambda)).exp()
            })
            .sum();
        1.0 - (2.0 * std::f64::consts::PI).sqrt() / lambda * s
    } else {
        let s: f64 = (1..=100)
            .map(|k| {
                let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
                sign * (-2.0 * (k * k) as f64 * lambda * lambda).exp()
            })
            .sum();
        (2.0 * s).clamp(0.0, 1.0)
    }
}

/// The result of a two-sample Kolmogorov-Smirnov test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct KolmogorovSmirnov {
    /// D = sup |F_a − F_b|.
    pub d: f64,
    /// Asymptotic two-sided p-value, Q(√(n m / (n + m)) · D).
    pub p: f64,
}

/// Two-sample Kolmogorov-Smirnov test; `None` when a sample is empty.
pub fn ks_two_sample(a: &[f64], b: &[f64]) -> Option<KolmogorovSmirnov> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let mut x = a.to_vec();
    let mut y = b.to_vec();
    x.sort_by(f64::total_cmp);
    y.sort_by(f64::total_cmp);
    let (n, m) = (x.len() as f64, y.len() as f64);
    let (mut i, mut j, mut d) = (0usize, 0usize, 0.0f64);
    while i < x.len() && j < y.len() {
        let v = x[i].min(y[j]);
        while i < x.len() && x[i] <= v {
            i += 1;
        }
        while j < y.len() && y[j] <= v {
            j += 1;
        }
        d = d.max((i as f64 / n - j as f64 / m).abs());
    }
    let en = n * m / (n + m);
    Some(KolmogorovSmirnov {
        d,
        p: kolmogorov_sf(en.sqrt() * d),
    })
}

/// Linear-interpolated percentile `q` in [0, 1] of `values`.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (pos - lo as f64) * (v[hi] - v[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate() {
        let v = [4.0, 1.0, 3.0, 2.0, 5.0];
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert_eq!(percentile(&v, 0.1), 1.4);
        assert_eq!(percentile(&v, 1.0), 5.0);
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    // Reference values from SciPy 1.17 (an independent implementation):
    // stats.mannwhitneyu(a, b, alternative='two-sided', method='asymptotic').
    #[test]
    #[allow(clippy::approx_constant)] // 3.14 is a data point, not π
    fn mann_whitney_matches_scipy_without_ties() {
        let a = [1.83, 0.50, 1.62, 2.48, 1.68, 1.88, 1.55, 3.06, 1.30];
        let b = [0.878, 0.647, 0.598, 2.05, 1.06, 1.29, 1.06, 3.14, 1.29];
        let r = mann_whitney_u(&a, &b).unwrap();
        assert_eq!(r.u, 58.0);
        assert!(close(r.p, 0.13291945818531892, 1e-5), "{}", r.p);
    }

    #[test]
    fn mann_whitney_matches_scipy_with_ties() {
        let c = [1.0, 2.0, 2.0, 3.0, 3.0, 3.0, 4.0, 5.0, 6.0, 7.0];
        let d = [3.0, 4.0, 4.0, 5.0, 5.0, 6.0, 8.0, 9.0, 9.0, 10.0, 11.0];
        let r = mann_whitney_u(&c, &d).unwrap();
        assert_eq!(r.u, 19.0);
        assert!(close(r.p, 0.011834023516337876, 1e-5), "{}", r.p);
        // Symmetric: swapping the samples gives U2 = n1 n2 − U1 and the same p.
        let s = mann_whitney_u(&d, &c).unwrap();
        assert_eq!(s.u, 110.0 - 19.0);
        assert!(close(s.p, r.p, 1e-12));
    }

    #[test]
    fn identical_samples_are_not_different() {
        let r = mann_whitney_u(&[1.0, 1.0, 1.0], &[1.0, 1.0]).unwrap();
        assert_eq!(r.p, 1.0);
        assert!(mann_whitney_u(&[], &[1.0]).is_none());
    }

    // scipy.stats.ks_2samp(x, y).statistic and stats.kstwobign.sf(sqrt(en) * D).
    #[test]
    fn kolmogorov_smirnov_matches_scipy() {
        let x = [
            0.61, 0.29, 0.06, 0.59, -1.73, -0.74, 0.51, -0.56, 0.39, 1.64, 0.05, -0.06, 0.64,
            -0.82, 0.37, 1.77, 1.09, -1.28, 2.36, 1.31, 1.05, -0.32, -0.4, 1.06, -2.47,
        ];
        let y = [
            2.2, 1.66, 1.38, 0.2, 0.36, 0.0, 0.96, 1.56, 0.44, 1.5, -0.3, 0.66, 2.31, 3.29, -0.27,
            -0.37, 0.38, 0.7, 0.52, -0.71,
        ];
        let r = ks_two_sample(&x, &y).unwrap();
        assert!(close(r.d, 0.23, 1e-12), "{}", r.d);
        assert!(close(r.p, 0.5991955719698887, 1e-6), "{}", r.p);
    }

    #[test]
    fn the_kolmogorov_tail_is_continuous_and_monotone() {
        // Both series agree where they meet.
        assert!(close(kolmogorov_sf(1.1799999), kolmogorov_sf(1.18), 1e-6));
        let mut last = 1.0;
        for i in 1..40 {
            let q = kolmogorov_sf(i as f64 * 0.1);
            assert!(q <= last);
            last = q;
        }
        // Q(1.36) ≈ 0.05, the classic 5 % critical value.
        assert!((kolmogorov_sf(1.358) - 0.05).abs() < 1e-3);
    }

    #[test]
    fn mean_and_sample_std() {
        assert_eq!(mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).0, 5.0);
        let (_, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert!(close(s, (32.0f64 / 7.0).sqrt(), 1e-12));
        assert_eq!(mean_std(&[3.0]), (3.0, 0.0));
    }
}
