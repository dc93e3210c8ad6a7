//! Behaviour of the TRF solver on problems with known answers.

use ctcr_lsq::{Loss, Precision, Problem, TrustRegionReflective};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Standard normal deviate from a seeded RNG (`rand_distr`'s ziggurat).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

struct Rosenbrock {
    lower: [f64; 2],
    upper: [f64; 2],
}
impl Problem for Rosenbrock {
    fn num_params(&self) -> usize {
        2
    }
    fn num_residuals(&self) -> usize {
        2
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        r[0] = 10.0 * (x[1] - x[0] * x[0]);
        r[1] = 1.0 - x[0];
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        j[(0, 0)] = -20.0 * x[0];
        j[(0, 1)] = 10.0;
        j[(1, 0)] = -1.0;
        j[(1, 1)] = 0.0;
    }
    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        (
            DVector::from_column_slice(&self.lower),
            DVector::from_column_slice(&self.upper),
        )
    }
}

#[test]
fn rosenbrock_reaches_the_global_minimum_from_the_classic_start() {
    let p = Rosenbrock {
        lower: [f64::NEG_INFINITY; 2],
        upper: [f64::INFINITY; 2],
    };
    let r = TrustRegionReflective::default()
        .minimize(&p, DVector::from_vec(vec![-1.2, 1.0]))
        .unwrap();
    assert!(r.termination.converged(), "{:?}", r.termination);
    assert!(
        (r.x[0] - 1.0).abs() < 1e-7 && (r.x[1] - 1.0).abs() < 1e-7,
        "{}",
        r.x
    );
    assert!(r.cost < 1e-14);
}

#[test]
fn solution_on_an_active_bound_is_found_and_flagged() {
    // SciPy's documented example: Rosenbrock with x1 <= 1.5, x0 in [-inf, inf]
    // converges to the unconstrained minimum; with x0 <= 0.5 it sits on the
    // bound at x0 = 0.5, x1 = 0.25 (the parabola) — the constrained minimiser.
    let p = Rosenbrock {
        lower: [f64::NEG_INFINITY, f64::NEG_INFINITY],
        upper: [0.5, 10.0],
    };
    let r = TrustRegionReflective::default()
        .minimize(&p, DVector::from_vec(vec![-1.2, 1.0]))
        .unwrap();
    assert!((r.x[0] - 0.5).abs() < 1e-6, "{}", r.x);
    assert!((r.x[1] - 0.25).abs() < 1e-6, "{}", r.x);
    assert_eq!(r.active_mask, vec![1, 0]);
    // Cost at the constrained minimiser is ½ (1 − 0.5)².
    assert!((r.cost - 0.125).abs() < 1e-9);
}

/// y = a exp(−b t) + c sampled with noise.
struct ExpDecay {
    t: Vec<f64>,
    y: Vec<f64>,
}
impl Problem for ExpDecay {
    fn num_params(&self) -> usize {
        3
    }
    fn num_residuals(&self) -> usize {
        self.t.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        for i in 0..self.t.len() {
            r[i] = x[0] * (-x[1] * self.t[i]).exp() + x[2] - self.y[i];
        }
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        for i in 0..self.t.len() {
            let e = (-x[1] * self.t[i]).exp();
            j[(i, 0)] = e;
            j[(i, 1)] = -x[0] * self.t[i] * e;
            j[(i, 2)] = 1.0;
        }
    }
}

#[test]
fn exponential_decay_recovers_known_parameters_within_their_standard_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let truth = [2.5, 1.3, 0.5];
    let t: Vec<f64> = (0..2000).map(|i| i as f64 * 0.0025).collect();
    let sigma = 0.01;
    let y = t
        .iter()
        .map(|&ti| truth[0] * (-truth[1] * ti).exp() + truth[2] + sigma * normal(&mut rng))
        .collect();
    let p = ExpDecay { t, y };
    let r = TrustRegionReflective::default()
        .minimize(&p, DVector::from_vec(vec![1.0, 0.5, 0.0]))
        .unwrap();
    assert!(r.termination.converged());
    for k in 0..3 {
        let z = (r.x[k] - truth[k]) / r.std_err(k);
        assert!(
            z.abs() < 4.0,
            "param {k}: {} vs {} (z = {z})",
            r.x[k],
            truth[k]
        );
    }
    // The residual RMS estimates the noise level.
    assert!((r.residual_rms() / sigma - 1.0).abs() < 0.05);
}

/// A decay seen over a fifth of its time constant, where amplitude, rate
/// and offset trade against each other (σ = 0.01), and a start away from
/// its truth (2.5, 1.3, 0.5).
fn short_decay() -> (ExpDecay, DVector<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let truth = [2.5, 1.3, 0.5];
    let t: Vec<f64> = (0..500).map(|i| i as f64 * 0.0003).collect();
    let y = t
        .iter()
        .map(|&ti| truth[0] * (-truth[1] * ti).exp() + truth[2] + 0.01 * normal(&mut rng))
        .collect();
    (ExpDecay { t, y }, DVector::from_vec(vec![1.0, 3.0, 1.0]))
}

/// `problem` solved from `x0` with ftol = xtol = gtol = 1e-14, so that
/// only `precision` (if any) ends the fit before its last digits.
fn to_the_last_digit<P: Problem>(
    problem: &P,
    x0: &DVector<f64>,
    precision: Option<Precision>,
) -> ctcr_lsq::Report {
    TrustRegionReflective {
        ftol: 1e-14,
        xtol: 1e-14,
        gtol: 1e-14,
        precision,
        ..TrustRegionReflective::default()
    }
    .minimize(problem, x0.clone())
    .unwrap()
}

/// `precision`: a fit may stop once its minimum is nearer than that many
/// standard errors. On a decay seen over a fifth of its time constant
/// (amplitude, rate and offset trade against each other) it stops sooner
/// than by the cost tolerance alone, says why, and its parameters are
/// within that distance of the fully converged ones in the covariance
/// metric. Without it, or at a precision of zero, the solver runs as
/// before.
#[test]
fn precision_stops_a_fit_once_the_minimum_is_nearer_than_that_many_standard_errors() {
    let (p, x0) = short_decay();
    let solve = |eps: Option<f64>| to_the_last_digit(&p, &x0, eps.map(Precision::within));
    let full = solve(None);
    let none = solve(Some(0.0));
    assert_eq!((none.x.clone(), none.nfev), (full.x.clone(), full.nfev));
    let eps = 1e-2;
    let near = solve(Some(eps));
    assert_eq!(near.termination, ctcr_lsq::TerminationReason::Precision);
    assert!(near.termination.converged());
    assert!(
        near.nfev < full.nfev,
        "{} vs {} evaluations",
        near.nfev,
        full.nfev
    );
    // (x − x̂)ᵀ C⁻¹ (x − x̂) with the converged fit's covariance.
    let d = &near.x - &full.x;
    let c = full
        .covariance
        .clone()
        .cholesky()
        .expect("a full-rank covariance");
    let distance = d.dot(&c.solve(&d)).sqrt();
    assert!(
        distance < eps,
        "{distance} standard errors from the minimum"
    );
}

/// The precision test is not made at the start: a fit started at its
/// minimum (where the test, made there, would end it at once) takes a
/// step first.
#[test]
fn precision_is_not_tested_at_the_start() {
    let (p, x0) = short_decay();
    let full = to_the_last_digit(&p, &x0, None);
    let again = to_the_last_digit(&p, &full.x, Some(Precision::within(1.0)));
    assert!(again.termination.converged(), "{:?}", again.termination);
    assert!(again.nfev >= 2, "{} evaluations", again.nfev);
}

/// Straight line y = a + b t, optionally with gross outliers.
struct Line {
    t: Vec<f64>,
    y: Vec<f64>,
}
impl Problem for Line {
    fn num_params(&self) -> usize {
        2
    }
    fn num_residuals(&self) -> usize {
        self.t.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        for i in 0..self.t.len() {
            r[i] = x[0] + x[1] * self.t[i] - self.y[i];
        }
    }
    fn jacobian(&self, _x: &DVector<f64>, j: &mut DMatrix<f64>) {
        for i in 0..self.t.len() {
            j[(i, 0)] = 1.0;
            j[(i, 1)] = self.t[i];
        }
    }
}

#[test]
fn covariance_of_a_linear_model_matches_the_closed_form() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let t: Vec<f64> = (0..50).map(|i| i as f64 / 7.0).collect();
    let y: Vec<f64> = t
        .iter()
        .map(|&ti| 1.0 + 0.3 * ti + 0.2 * normal(&mut rng))
        .collect();
    let p = Line {
        t: t.clone(),
        y: y.clone(),
    };
    let r = TrustRegionReflective::default()
        .minimize(&p, DVector::from_vec(vec![0.0, 0.0]))
        .unwrap();
    // Closed form: β = (XᵀX)⁻¹Xᵀy, cov = s² (XᵀX)⁻¹, s² = RSS/(m − 2).
    let m = t.len() as f64;
    let (st, stt) = (t.iter().sum::<f64>(), t.iter().map(|v| v * v).sum::<f64>());
    let (sy, sty) = (
        y.iter().sum::<f64>(),
        t.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>(),
    );
    let det = m * stt - st * st;
    let b = (m * sty - st * sy) / det;
    let a = (sy - b * st) / m;
    let rss: f64 = t
        .iter()
        .zip(&y)
        .map(|(ti, yi)| (yi - a - b * ti).powi(2))
        .sum();
    let s2 = rss / (m - 2.0);
    let cov = [
        [s2 * stt / det, -s2 * st / det],
        [-s2 * st / det, s2 * m / det],
    ];
    assert!((r.x[0] - a).abs() < 1e-9 && (r.x[1] - b).abs() < 1e-9);
    for i in 0..2 {
        for j in 0..2 {
            let rel = (r.covariance[(i, j)] - cov[i][j]).abs() / cov[i][j].abs();
            assert!(
                rel < 1e-8,
                "cov[{i}][{j}] = {} vs {}",
                r.covariance[(i, j)],
                cov[i][j]
            );
        }
    }
}

#[test]
fn soft_l1_rejects_gross_outliers_that_ruin_a_linear_loss() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let t: Vec<f64> = (0..400).map(|i| i as f64 / 40.0).collect();
    let mut y: Vec<f64> = t
        .iter()
        .map(|&ti| 2.0 - 0.5 * ti + 0.05 * normal(&mut rng))
        .collect();
    // 5 % gross outliers, all on one side so they bias a linear fit.
    for i in (0..400).step_by(20) {
        y[i] += 5.0 + rng.gen::<f64>() * 5.0;
    }
    let p = Line { t, y };
    let x0 = DVector::from_vec(vec![0.0, 0.0]);
    let lin = TrustRegionReflective::default()
        .minimize(&p, x0.clone())
        .unwrap();
    let rob = TrustRegionReflective::with_loss(Loss::SoftL1, 0.1)
        .minimize(&p, x0)
        .unwrap();
    let err = |x: &DVector<f64>| ((x[0] - 2.0).powi(2) + (x[1] + 0.5).powi(2)).sqrt();
    assert!(
        err(&lin.x) > 0.2,
        "linear loss should be pulled away: {}",
        lin.x
    );
    assert!(
        err(&rob.x) < 0.03,
        "soft_l1 should recover the line: {}",
        rob.x
    );
    for loss in [Loss::Huber, Loss::Cauchy, Loss::Arctan] {
        let r = TrustRegionReflective::with_loss(loss, 0.1)
            .minimize(&p, DVector::from_vec(vec![0.0, 0.0]))
            .unwrap();
        assert!(err(&r.x) < 0.05, "{loss:?}: {}", r.x);
    }
}

/// y = (a + b) t: only a + b is identifiable, so J has rank 1.
struct Redundant {
    t: Vec<f64>,
    y: Vec<f64>,
}
impl Problem for Redundant {
    fn num_params(&self) -> usize {
        2
    }
    fn num_residuals(&self) -> usize {
        self.t.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        for i in 0..self.t.len() {
            r[i] = (x[0] + x[1]) * self.t[i] - self.y[i];
        }
    }
    fn jacobian(&self, _x: &DVector<f64>, j: &mut DMatrix<f64>) {
        for i in 0..self.t.len() {
            j[(i, 0)] = self.t[i];
            j[(i, 1)] = self.t[i];
        }
    }
}

#[test]
fn rank_deficient_jacobian_gives_finite_results_and_reports_its_rank() {
    let t: Vec<f64> = (1..30).map(|i| i as f64).collect();
    let y = t
        .iter()
        .enumerate()
        .map(|(i, v)| 3.0 * v + 0.01 * ((i % 3) as f64 - 1.0))
        .collect();
    let p = Redundant { t, y };
    let r = TrustRegionReflective::default()
        .minimize(&p, DVector::from_vec(vec![0.0, 0.0]))
        .unwrap();
    assert!(r.x.iter().all(|v| v.is_finite()));
    assert!(r.covariance.iter().all(|v| v.is_finite()));
    assert!((r.x[0] + r.x[1] - 3.0).abs() < 1e-3);
    assert_eq!(r.rank, 1);
}

#[test]
fn infeasible_start_is_an_error_not_a_panic() {
    let p = Rosenbrock {
        lower: [0.0, 0.0],
        upper: [1.0, 1.0],
    };
    let e = TrustRegionReflective::default()
        .minimize(&p, DVector::from_vec(vec![2.0, 0.5]))
        .unwrap_err();
    assert!(e.to_string().contains("outside its bounds"));
}

#[test]
fn an_exhausted_budget_is_reported_as_not_converged() {
    let p = Rosenbrock {
        lower: [f64::NEG_INFINITY; 2],
        upper: [f64::INFINITY; 2],
    };
    let solver = TrustRegionReflective {
        max_nfev: Some(3),
        ..TrustRegionReflective::default()
    };
    let r = solver
        .minimize(&p, DVector::from_vec(vec![-1.2, 1.0]))
        .unwrap();
    assert_eq!(r.termination, ctcr_lsq::TerminationReason::MaxEvaluations);
    assert!(!r.termination.converged());
    assert!(r.nfev <= 3);
}

/// `Precision::each`: a parameter of interest held to a tighter ε than the
/// rest. On the decay above, a fit stopped at ε = 1 for all parameters but
/// 0.01 for the amplitude has the amplitude within 0.01 of its standard
/// error of the converged fit's, and all three within 1 standard error in
/// the covariance metric; it takes fewer evaluations than ε = 0.01 for
/// all, and at least as many as ε = 1 for all.
#[test]
fn precision_each_holds_a_parameter_of_interest_to_its_own_eps() {
    let (p, x0) = short_decay();
    let solve = |precision| to_the_last_digit(&p, &x0, precision);
    let full = solve(None);
    let focused = solve(Some(Precision {
        all: 1.0,
        each: vec![(0, 0.01)],
        variance: ctcr_lsq::NoiseVariance::Residual,
    }));
    let tight = solve(Some(Precision::within(0.01)));
    let loose = solve(Some(Precision::within(1.0)));
    assert_eq!(focused.termination, ctcr_lsq::TerminationReason::Precision);
    let z0 = (focused.x[0] - full.x[0]) / full.std_err(0);
    let d = &focused.x - &full.x;
    let c = full.covariance.clone().cholesky().expect("full rank");
    let distance = d.dot(&c.solve(&d)).sqrt();
    assert!(
        z0.abs() < 0.01,
        "amplitude {z0} standard errors from the minimum"
    );
    assert!(
        distance < 1.0,
        "{distance} standard errors from the minimum"
    );
    assert!(focused.nfev < tight.nfev && focused.nfev >= loose.nfev);
    // Without `each` the amplitude is left farther than 0.01 away.
    let z_loose = (loose.x[0] - full.x[0]) / full.std_err(0);
    assert!(z_loose.abs() > 0.01, "{z_loose}");
}

/// `NoiseVariance::SecondDifferences`: where a smooth misfit (a slow
/// oscillation the decay model lacks) inflates s² far above the noise, ε
/// counts standard errors of the noise instead. At ε = 0.3 the fit ends
/// within 0.3 noise standard errors of the minimum (in the covariance
/// metric σ²(JᵀJ)⁻¹ with the noise's σ²), where ε in units of s allows
/// s/σ times that, and here stops beyond it.
#[test]
fn precision_in_second_difference_units_counts_the_noise_not_the_misfit() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let sigma = 0.01;
    let t: Vec<f64> = (0..500).map(|i| i as f64 * 0.004).collect();
    let y = t
        .iter()
        .map(|&ti| {
            2.5 * (-1.3 * ti).exp() + 0.5 + 0.05 * (6.0 * ti).sin() + sigma * normal(&mut rng)
        })
        .collect();
    let p = ExpDecay { t, y };
    let x0 = DVector::from_vec(vec![1.0, 3.0, 1.0]);
    let solve = |precision| to_the_last_digit(&p, &x0, precision);
    let full = solve(None);
    let s2 = 2.0 * full.cost / (500 - 3) as f64;
    let noise2 = ctcr_lsq::second_difference_variance(full.residuals.as_slice());
    assert!(
        s2 > 4.0 * noise2,
        "the misfit dominates s²: {s2} vs {noise2}"
    );
    assert!(
        (noise2.sqrt() / sigma - 1.0).abs() < 0.1,
        "{}",
        noise2.sqrt()
    );
    // Distance from the minimum in standard errors of the noise.
    let noise_distance = |x: &DVector<f64>| {
        let d = x - &full.x;
        let c = (&full.covariance * (noise2 / s2))
            .cholesky()
            .expect("a full-rank covariance");
        d.dot(&c.solve(&d)).sqrt()
    };
    let in_noise = solve(Some(Precision {
        variance: ctcr_lsq::NoiseVariance::SecondDifferences,
        ..Precision::within(0.3)
    }));
    let in_s = solve(Some(Precision::within(0.3)));
    assert_eq!(in_noise.termination, ctcr_lsq::TerminationReason::Precision);
    assert!(noise_distance(&in_noise.x) < 0.3);
    // In units of s the same ε stops farther out.
    assert!(noise_distance(&in_s.x) > 0.3);
}

/// The decay with its offset bounded below its least-squares value: the
/// constrained minimum lies on that bound. A precision test holds the
/// offset once its step would cross that bound and the bound lies within
/// ε of its standard error, ends the fit sooner than the tolerances, marks
/// that bound active as the converged fit does (though the offset is not
/// on it to `xtol`: the hold, not the distance, makes it active), and
/// leaves the free parameters within ε standard errors of theirs.
#[test]
fn precision_holds_a_parameter_on_its_bound_and_reports_it_active() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let t: Vec<f64> = (0..400).map(|i| i as f64 * 0.005).collect();
    let y = t
        .iter()
        .map(|&ti| 2.5 * (-1.3 * ti).exp() + 0.5 + 0.01 * normal(&mut rng))
        .collect();
    struct Bounded(ExpDecay);
    impl Problem for Bounded {
        fn num_params(&self) -> usize {
            self.0.num_params()
        }
        fn num_residuals(&self) -> usize {
            self.0.num_residuals()
        }
        fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
            self.0.residuals(x, r)
        }
        fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
            self.0.jacobian(x, j)
        }
        fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
            (
                DVector::from_element(3, f64::NEG_INFINITY),
                DVector::from_vec(vec![f64::INFINITY, f64::INFINITY, 0.3]),
            )
        }
    }
    let p = Bounded(ExpDecay { t, y });
    let x0 = DVector::from_vec(vec![1.0, 3.0, 0.0]);
    let solve = |precision| to_the_last_digit(&p, &x0, precision);
    let full = solve(None);
    assert_eq!(full.active_mask, vec![0, 0, 1], "{}", full.x);
    let eps = 0.01;
    let near = solve(Some(Precision::within(eps)));
    assert_eq!(near.termination, ctcr_lsq::TerminationReason::Precision);
    assert_eq!(near.active_mask, vec![0, 0, 1]);
    assert!(0.3 - near.x[2] > 1e-14, "{}", near.x[2]);
    assert!(near.nfev < full.nfev, "{} vs {}", near.nfev, full.nfev);
    for k in 0..2 {
        let z = (near.x[k] - full.x[k]) / full.std_err(k);
        assert!(z.abs() < eps, "parameter {k}: {z} standard errors");
    }
}
