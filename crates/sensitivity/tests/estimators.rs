//! The estimators against analytic indices, the Sobol' design, and
//! determinism of the study across thread counts.

use ctcr_sensitivity::{indices, sobol_points, study, Design, Sampling};
use std::f64::consts::PI;

/// Ishigami: sin x1 + a sin² x2 + b x3⁴ sin x1 on [−π, π]³.
fn ishigami(x: &[f64]) -> f64 {
    let (a, b) = (7.0, 0.1);
    let v: Vec<f64> = x.iter().map(|u| -PI + 2.0 * PI * u).collect();
    v[0].sin() + a * v[1].sin().powi(2) + b * v[2].powi(4) * v[0].sin()
}

fn analyse(
    f: &dyn Fn(&[f64]) -> f64,
    n: usize,
    d: usize,
    sampling: Sampling,
) -> ctcr_sensitivity::Indices {
    let design = Design::new(n, d, sampling, 42).unwrap();
    let y: Vec<f64> = design.points().iter().map(|p| f(p)).collect();
    indices(&design, &y, 100, 7).unwrap()
}

#[test]
fn ishigami_indices_match_the_analytic_values() {
    // Analytic (a = 7, b = 0.1): S1 = 0.3139, 0.4424, 0; ST = 0.5576, 0.4424, 0.2437.
    let s1 = [0.3139, 0.4424, 0.0];
    let st = [0.5576, 0.4424, 0.2437];
    for sampling in [Sampling::Random, Sampling::Sobol] {
        let r = analyse(&ishigami, 1 << 14, 3, sampling);
        for j in 0..3 {
            // 16384 base samples: estimator error ≈ 0.01; tolerance 0.03.
            assert!(
                (r.s1[j] - s1[j]).abs() < 0.03,
                "{sampling:?} S1[{j}] = {}",
                r.s1[j]
            );
            assert!(
                (r.st[j] - st[j]).abs() < 0.03,
                "{sampling:?} ST[{j}] = {}",
                r.st[j]
            );
            // The bootstrap interval covers the truth (at 95 %, with slack).
            assert!(
                (r.st[j] - st[j]).abs() < 2.0 * r.st_conf[j] + 0.005,
                "{sampling:?} ST[{j}] outside its CI"
            );
        }
    }
}

#[test]
fn a_linear_model_has_first_order_equal_to_total_equal_to_its_variance_shares() {
    // y = Σ c_j x_j with x_j uniform: S1_j = ST_j = c_j² / Σ c².
    let c = [1.0, 2.0, 3.0, 0.0];
    let f = |x: &[f64]| x.iter().zip(&c).map(|(a, b)| a * b).sum::<f64>();
    let total: f64 = c.iter().map(|v| v * v).sum();
    let r = analyse(&f, 1 << 13, 4, Sampling::Sobol);
    for j in 0..4 {
        let share = c[j] * c[j] / total;
        assert!((r.s1[j] - share).abs() < 0.02, "S1[{j}] = {}", r.s1[j]);
        assert!((r.st[j] - share).abs() < 0.02, "ST[{j}] = {}", r.st[j]);
    }
}

#[test]
fn sobol_points_stratify_every_dimension() {
    // The first 2^k points of each dimension fall one per interval of 2^-k.
    let (k, dims) = (8, 13);
    let n = 1 << k;
    let pts = sobol_points(n, dims);
    for j in 0..dims {
        let mut seen = vec![false; n];
        // Points 1..2^k plus the origin form the net; we skip the origin,
        // so exactly one interval (the one containing 0) stays empty.
        for i in 0..n {
            seen[(pts[i * dims + j] * n as f64) as usize] = true;
        }
        assert_eq!(seen.iter().filter(|s| !**s).count(), 1, "dimension {j}");
    }
}

#[test]
fn the_study_gives_identical_results_whatever_the_thread_count() {
    let robot = ctcr_model::Robot::paper();
    let settings = study::StudySettings {
        configs: 2,
        samples: 64,
        resamples: 10,
        ..study::StudySettings::default()
    };
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| study::run(&robot, &settings, &|_| {}).unwrap())
    };
    let (a, b) = (run(1), run(2));
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.position, y.position);
        assert_eq!(x.orientation, y.orientation);
    }
}

#[test]
fn the_paper_robot_position_error_is_dominated_by_dbeta1() {
    // Fig. 3: the tip position error is mainly caused by Δβ_1.
    let robot = ctcr_model::Robot::paper();
    let settings = study::StudySettings {
        configs: 4,
        samples: 512,
        resamples: 20,
        ..study::StudySettings::default()
    };
    let r = study::run(&robot, &settings, &|_| {}).unwrap();
    let names = study::parameter_names(3);
    for c in &r {
        let top = (0..6)
            .max_by(|&i, &j| c.position.st[i].total_cmp(&c.position.st[j]))
            .unwrap();
        assert_eq!(
            names[top], "dbeta1",
            "config {}: ST = {:?}",
            c.config, c.position.st
        );
    }
}
