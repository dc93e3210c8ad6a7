//! Reproducibility statistics of the paper (section III-B): the standard
//! deviation of a series of calibrations (eq. 9), its χ² confidence interval
//! (eq. 10), and the F-test of equal variances between two series (Fig. 9).

use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor};

/// Errors of the statistics.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum StatsError {
    /// Fewer than two values: σ with N − 1 is undefined.
    #[error("a series needs at least 2 values for a standard deviation, it has {0}")]
    TooFew(usize),
    /// A value is NaN or infinite.
    #[error("a series contains a value that is not a finite number")]
    NotFinite,
    /// The confidence level is not in (0, 1).
    #[error("the confidence level must lie strictly between 0 and 1 (got {0})")]
    Confidence(f64),
    /// A series has zero spread, so a variance ratio is undefined.
    #[error("a series has zero spread: the F-test needs non-zero variances")]
    ZeroVariance,
}

fn check(x: &[f64]) -> Result<(), StatsError> {
    if x.len() < 2 {
        return Err(StatsError::TooFew(x.len()));
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(StatsError::NotFinite);
    }
    Ok(())
}

/// Mean of a series.
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// σ = √(Σ (x − x̄)² / (N − 1)) (eq. 9).
pub fn std_dev(x: &[f64]) -> Result<f64, StatsError> {
    check(x)?;
    let m = mean(x);
    Ok((x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64).sqrt())
}

/// Confidence interval of σ from N values (eq. 10):
/// σ·√((N − 1)/χ²_{1−a/2}(N − 1)) .. σ·√((N − 1)/χ²_{a/2}(N − 1)), a = 1 − level.
pub fn sigma_interval(sigma: f64, n: usize, level: f64) -> Result<(f64, f64), StatsError> {
    if n < 2 {
        return Err(StatsError::TooFew(n));
    }
    if !(level > 0.0 && level < 1.0) {
        return Err(StatsError::Confidence(level));
    }
    let dof = (n - 1) as f64;
    let chi = ChiSquared::new(dof).expect("dof > 0");
    let a = 1.0 - level;
    let hi_q = chi.inverse_cdf(1.0 - 0.5 * a);
    let lo_q = chi.inverse_cdf(0.5 * a);
    Ok((sigma * (dof / hi_q).sqrt(), sigma * (dof / lo_q).sqrt()))
}

/// Which alternative the F-test weighs against H0: σ_a² = σ_b².
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alternative {
    /// σ_a² ≠ σ_b² (the default).
    TwoSided,
    /// σ_a² > σ_b².
    Greater,
    /// σ_a² < σ_b².
    Less,
}

/// Result of an F-test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FTest {
    /// F = s_a² / s_b².
    pub f: f64,
    /// Degrees of freedom of a and b.
    pub dof: (f64, f64),
    /// p-value.
    pub p: f64,
}

/// F-test of equal variances between two series (normal populations).
pub fn f_test(a: &[f64], b: &[f64], alt: Alternative) -> Result<FTest, StatsError> {
    let (sa, sb) = (std_dev(a)?, std_dev(b)?);
    if sa == 0.0 || sb == 0.0 {
        return Err(StatsError::ZeroVariance);
    }
    let f = (sa * sa) / (sb * sb);
    let (d1, d2) = ((a.len() - 1) as f64, (b.len() - 1) as f64);
    let dist = FisherSnedecor::new(d1, d2).expect("dof > 0");
    let (cdf, sf) = (dist.cdf(f), dist.sf(f));
    let p = match alt {
        Alternative::TwoSided => (2.0 * cdf.min(sf)).min(1.0),
        Alternative::Greater => sf,
        Alternative::Less => cdf,
    };
    Ok(FTest {
        f,
        dof: (d1, d2),
        p,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi_square_quantiles_match_the_tables() {
        // χ²_0.975(9) = 19.0228, χ²_0.025(9) = 2.7004: CI factors √(9/19.0228), √(9/2.7004).
        let (lo, hi) = sigma_interval(1.0, 10, 0.95).unwrap();
        assert!((lo - (9.0f64 / 19.0228).sqrt()).abs() < 1e-4, "{lo}");
        assert!((hi - (9.0f64 / 2.7004).sqrt()).abs() < 1e-4, "{hi}");
        // 90 %, N = 5: χ²_0.95(4) = 9.4877, χ²_0.05(4) = 0.7107.
        let (lo, hi) = sigma_interval(2.0, 5, 0.90).unwrap();
        assert!((lo - 2.0 * (4.0f64 / 9.4877).sqrt()).abs() < 1e-4);
        assert!((hi - 2.0 * (4.0f64 / 0.7107).sqrt()).abs() < 1e-3);
    }

    #[test]
    fn standard_deviation_uses_n_minus_one() {
        // x = 1..5: mean 3, Σ(x − 3)² = 10, σ = √(10/4).
        assert!((std_dev(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap() - 2.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(std_dev(&[1.0]), Err(StatsError::TooFew(1)));
        assert_eq!(std_dev(&[1.0, f64::NAN]), Err(StatsError::NotFinite));
    }

    #[test]
    fn f_test_p_values_match_the_table_quantiles() {
        // Two series with s_a² / s_b² = 4.026 = F_0.975(9, 9): two-sided p = 0.05;
        // with 3.179 = F_0.95(9, 9): one-sided p = 0.05.
        let base: Vec<f64> = (0..10).map(|k| k as f64).collect();
        for (ratio, alt, p) in [
            (4.026, Alternative::TwoSided, 0.05),
            (3.179, Alternative::Greater, 0.05),
        ] {
            let a: Vec<f64> = base.iter().map(|x| x * f64::sqrt(ratio)).collect();
            let t = f_test(&a, &base, alt).unwrap();
            assert!((t.f - ratio).abs() < 1e-9);
            assert!((t.p - p).abs() < 5e-4, "{alt:?}: p = {}", t.p);
        }
        let t = f_test(&base, &base, Alternative::TwoSided).unwrap();
        assert!((t.p - 1.0).abs() < 1e-12);
        let less = f_test(
            &base,
            &base.iter().map(|x| 2.0 * x).collect::<Vec<_>>(),
            Alternative::Less,
        )
        .unwrap();
        assert!(less.p < 0.05 && less.f < 1.0);
    }
}

/// σ and its confidence interval for one series and tube.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SeriesStats {
    /// Series name (e.g. a sensor, or "manual").
    pub series: String,
    /// Tube number.
    pub tube: usize,
    /// Number of calibrations N.
    pub n: usize,
    /// Mean home (deg).
    pub mean_deg: f64,
    /// σ (eq. 9, deg).
    pub sigma_deg: f64,
    /// Confidence interval of σ (eq. 10, deg).
    pub ci_low_deg: f64,
    /// Upper end.
    pub ci_high_deg: f64,
}

/// Pairwise F-test p-values between the series of one tube.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PValues {
    /// Tube number.
    pub tube: usize,
    /// Series, in the order of the matrix.
    pub series: Vec<String>,
    /// `p[a][b]`: F-test of series a against b (1 on the diagonal).
    pub p: Vec<Vec<f64>>,
}

/// A series that is summarised only partly, and why: one calibration (no
/// σ), or no spread at all (σ = 0, no F-test).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SeriesNote {
    /// Series name.
    pub series: String,
    /// Tube number.
    pub tube: usize,
    /// Number of calibrations N.
    pub n: usize,
    /// Mean home (deg).
    pub mean_deg: f64,
    /// What could not be computed, in words.
    pub reason: String,
}

/// σ per series and tube, per tube the p-value matrix, and the series that
/// could be summarised only partly.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// σ and its interval of every series with N ≥ 2 (zero spread included).
    pub series: Vec<SeriesStats>,
    /// Per tube, the F-test p-values between its series with a spread.
    pub p_values: Vec<PValues>,
    /// Series with N = 1 (no σ) or zero spread (no F-test).
    pub notes: Vec<SeriesNote>,
}

/// A series that cannot be summarised, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("series '{series}', tube {tube}: {error}")]
pub struct SeriesError {
    /// Series name.
    pub series: String,
    /// Tube number.
    pub tube: usize,
    /// What is wrong with it.
    pub error: StatsError,
}

/// Summarises (series, tube, α_c) rows: σ with its CI per series and tube,
/// and per tube the matrix of F-test p-values. Series and tubes keep the
/// order in which they first appear. A series with one calibration has no
/// σ and one without spread no F-test: both are listed in
/// [`Summary::notes`] and the rest is summarised. A value that is not
/// finite, or a confidence level outside (0, 1), is an error.
pub fn summarize(
    rows: &[(String, usize, f64)],
    level: f64,
    alt: Alternative,
) -> Result<Summary, SeriesError> {
    let fail = |series: &str, tube: usize, error: StatsError| SeriesError {
        series: series.to_string(),
        tube,
        error,
    };
    let mut series: Vec<String> = Vec::new();
    let mut tubes: Vec<usize> = Vec::new();
    for (s, t, _) in rows {
        if !series.contains(s) {
            series.push(s.clone());
        }
        if !tubes.contains(t) {
            tubes.push(*t);
        }
    }
    let values = |s: &str, t: usize| -> Vec<f64> {
        rows.iter()
            .filter(|r| r.0 == s && r.1 == t)
            .map(|r| r.2)
            .collect()
    };
    if !(level > 0.0 && level < 1.0) {
        let (s, t) = rows.first().map_or(("", 0), |r| (r.0.as_str(), r.1));
        return Err(fail(s, t, StatsError::Confidence(level)));
    }
    let mut out = Summary {
        series: Vec::new(),
        p_values: Vec::new(),
        notes: Vec::new(),
    };
    for &t in &tubes {
        let mut testable = Vec::new();
        for s in &series {
            let v = values(s, t);
            if v.is_empty() {
                continue;
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(fail(s, t, StatsError::NotFinite));
            }
            let note = |reason: String| SeriesNote {
                series: s.clone(),
                tube: t,
                n: v.len(),
                mean_deg: mean(&v),
                reason,
            };
            if v.len() < 2 {
                out.notes.push(note(
                    "one calibration: σ needs at least 2 (eq. 9 divides by N − 1)".into(),
                ));
                continue;
            }
            let sigma = std_dev(&v).map_err(|e| fail(s, t, e))?;
            let (lo, hi) = sigma_interval(sigma, v.len(), level).map_err(|e| fail(s, t, e))?;
            out.series.push(SeriesStats {
                series: s.clone(),
                tube: t,
                n: v.len(),
                mean_deg: mean(&v),
                sigma_deg: sigma,
                ci_low_deg: lo,
                ci_high_deg: hi,
            });
            if sigma == 0.0 {
                out.notes.push(note(format!(
                    "all {} values are equal: σ = 0, and the F-test needs a spread",
                    v.len()
                )));
            } else {
                testable.push(s.clone());
            }
        }
        let mut p = vec![vec![1.0; testable.len()]; testable.len()];
        for a in 0..testable.len() {
            for b in 0..testable.len() {
                if a != b {
                    p[a][b] = f_test(&values(&testable[a], t), &values(&testable[b], t), alt)
                        .map_err(|e| fail(&testable[a], t, e))?
                        .p;
                }
            }
        }
        out.p_values.push(PValues {
            tube: t,
            series: testable,
            p,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod summary_tests {
    use super::*;

    #[test]
    fn a_single_calibration_or_zero_spread_is_noted_and_the_rest_summarised() {
        let rows: Vec<(String, usize, f64)> = [
            ("a", 1, 0.0),
            ("a", 1, 1.0),
            ("a", 1, 2.0),
            ("b", 1, 0.5),
            ("c", 1, 0.3),
            ("c", 1, 0.3),
            ("d", 1, 1.0),
            ("d", 1, 3.0),
        ]
        .iter()
        .map(|(s, t, v)| (s.to_string(), *t, *v))
        .collect();
        let s = summarize(&rows, 0.95, Alternative::TwoSided).unwrap();
        // σ for a, c (zero) and d; b has none.
        let names: Vec<&str> = s.series.iter().map(|x| x.series.as_str()).collect();
        assert_eq!(names, ["a", "c", "d"]);
        assert_eq!(s.series[1].sigma_deg, 0.0);
        // Notes for b (N = 1) and c (no spread), with their means.
        assert_eq!(s.notes.len(), 2);
        assert_eq!((s.notes[0].series.as_str(), s.notes[0].n), ("b", 1));
        assert_eq!(s.notes[0].mean_deg, 0.5);
        assert!(s.notes[1].reason.contains("equal"));
        // The F-test runs between a and d only: σ_a² = 1, σ_d² = 2.
        assert_eq!(s.p_values[0].series, ["a", "d"]);
        assert!(s.p_values[0].p[0][1] > 0.0 && s.p_values[0].p[0][1] < 1.0);
    }

    #[test]
    fn a_value_that_is_not_finite_is_still_an_error() {
        let rows = vec![("a".to_string(), 1, 1.0), ("a".to_string(), 1, f64::NAN)];
        let e = summarize(&rows, 0.95, Alternative::TwoSided).unwrap_err();
        assert_eq!(e.error, StatsError::NotFinite);
    }
}
