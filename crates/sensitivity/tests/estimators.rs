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
    let (k, dims) = (8, ctcr_sensitivity::MAX_SOBOL_DIMS);
    let n = 1 << k;
    let pts = sobol_points(n, dims).unwrap();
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

/// Joe–Kuo's published direction numbers (new-joe-kuo-6.21201) in every
/// dimension: points 1000 and 65535 (Gray-code order, the origin is point 0,
/// which `sobol_points` skips) of SciPy 1.17's `qmc.Sobol(d=64,
/// scramble=False, bits=32)`, which reads the same file, times 2³². Point
/// 65535 combines direction numbers v_1..v_16, so the recurrence beyond the
/// initial m_1..m_s (s ≤ 9) is checked too.
#[test]
fn sobol_points_match_scipy_joe_kuo_in_all_64_dimensions() {
    #[rustfmt::skip]
    const P1000: [u64; 64] = [943718400, 415236096, 2227175424, 2906652672, 1203765248, 3896508416, 197132288, 3862953984, 2151677952, 297795584, 364904448, 1094713344, 692060160, 1648361472, 616562688, 1589641216, 3091202048, 1480589312, 4257218560, 3116367872, 2243952640, 2361393152, 4081057792, 2319450112, 2503999488, 3896508416, 171966464, 4206886912, 255852544, 1463812096, 633339904, 624951296, 1270874112, 2545942528, 3443523584, 3309305856, 3644850176, 3569352704, 1321205760, 2059403264, 3921674240, 1094713344, 4123000832, 3015704576, 3611295744, 398458880, 3745513472, 3946840064, 4290772992, 2059403264, 1514143744, 2218786816, 3233808384, 1883242496, 541065216, 3829399552, 1950351360, 339738624, 3795845120, 2453667840, 1916796928, 2587885568, 1111490560, 1916796928];
    #[rustfmt::skip]
    const P65535: [u64; 64] = [65536, 4294901760, 2421489664, 3271884800, 1085997056, 2344288256, 2221342720, 3125346304, 3844407296, 703922176, 739180544, 308740096, 4013359104, 1409875968, 1977548800, 2058420224, 687538176, 800260096, 566296576, 1879244800, 2432892928, 1828782080, 188940288, 1195573248, 1257439232, 2909863936, 3216179200, 2895183872, 356974592, 4202496000, 3425107968, 2186215424, 3769565184, 911015936, 2985623552, 2220687360, 3874422784, 3571777536, 1937309696, 1870725120, 1781858304, 1650524160, 4257939456, 522780672, 1910571008, 2343895040, 3855941632, 1033961472, 1882128384, 1057685504, 4237623296, 3541237760, 948895744, 3662610432, 2269970432, 185008128, 3100573696, 3389980672, 3424190464, 1492189184, 1427832832, 166133760, 1693384704, 1272905728];
    let dims = ctcr_sensitivity::MAX_SOBOL_DIMS;
    assert_eq!(dims, 64);
    let pts = sobol_points(65535, dims).unwrap();
    for (point, want) in [(1000, &P1000), (65535, &P65535)] {
        let row = &pts[(point - 1) * dims..point * dims];
        for j in 0..dims {
            assert_eq!(
                (row[j] * 4294967296.0) as u64,
                want[j],
                "point {point}, dimension {}",
                j + 1
            );
        }
    }
}

/// A 4-tube robot's home offsets are D = 8 parameters: a Sobol' design of
/// 2D = 16 sequence dimensions must exist; beyond 64 dimensions it is a
/// typed error, not a panic.
#[test]
fn sobol_designs_reach_32_parameters_and_refuse_more() {
    let d8 = Design::new(64, 8, Sampling::Sobol, 1).unwrap();
    assert_eq!((d8.a.len(), d8.b.len()), (64 * 8, 64 * 8));
    assert!(d8.a.iter().chain(&d8.b).all(|v| (0.0..1.0).contains(v)));
    assert!(Design::new(16, 32, Sampling::Sobol, 1).is_ok());
    assert!(matches!(
        Design::new(16, 33, Sampling::Sobol, 1),
        Err(ctcr_sensitivity::SensitivityError::Size { max: 32, .. })
    ));
    assert!(matches!(
        sobol_points(4, 65),
        Err(ctcr_sensitivity::SensitivityError::SobolDimensions { dims: 65, max: 64 })
    ));
    assert!(sobol_points(4, 0).is_err());
}

#[test]
fn the_study_gives_identical_results_whatever_the_thread_count() {
    let robot = ctcr_model::Robot::paper();
    let settings = study::StudySettings {
        configs: 2,
        samples: 64,
        // More than one batch of bootstrap resamples (they are drawn in
        // turn and estimated in parallel, 32 at a time).
        resamples: 70,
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

/// S1 and ST of every parameter.
type Estimate = (Vec<f64>, Vec<f64>);

/// SALib's estimators written out one index at a time, and its bootstrap:
/// resample k's rows are the k-th n draws of `gen_range(0..n)` from
/// ChaCha8 seeded with the seed given to [`indices`].
fn salib_by_hand(n: usize, d: usize, y: &[f64], resamples: usize, seed: u64) -> [Vec<f64>; 4] {
    use rand::{Rng, SeedableRng};
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let sd = (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / y.len() as f64).sqrt();
    let y: Vec<f64> = y.iter().map(|v| (v - mean) / sd).collect();
    let f = |block: usize, i: usize| y[block * n + i];
    let estimate = |rows: &[usize]| {
        let m = rows.len() as f64;
        let ab: Vec<f64> = rows
            .iter()
            .map(|&i| f(0, i))
            .chain(rows.iter().map(|&i| f(1, i)))
            .collect();
        let mean = ab.iter().sum::<f64>() / ab.len() as f64;
        let var = ab.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / ab.len() as f64;
        let s1: Vec<f64> = (0..d)
            .map(|j| {
                rows.iter()
                    .map(|&i| f(1, i) * (f(2 + j, i) - f(0, i)))
                    .sum::<f64>()
                    / m
                    / var
            })
            .collect();
        let st: Vec<f64> = (0..d)
            .map(|j| {
                0.5 * rows
                    .iter()
                    .map(|&i| (f(0, i) - f(2 + j, i)).powi(2))
                    .sum::<f64>()
                    / m
                    / var
            })
            .collect();
        (s1, st)
    };
    let all: Vec<usize> = (0..n).collect();
    let (s1, st) = estimate(&all);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let draws: Vec<Estimate> = (0..resamples)
        .map(|_| estimate(&(0..n).map(|_| rng.gen_range(0..n)).collect::<Vec<_>>()))
        .collect();
    let half_width = |pick: &dyn Fn(&Estimate) -> f64| {
        let v: Vec<f64> = draws.iter().map(pick).collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        1.959963984540054
            * (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    let s1_conf = (0..d).map(|j| half_width(&|e| e.0[j])).collect();
    let st_conf = (0..d).map(|j| half_width(&|e| e.1[j])).collect();
    [s1, s1_conf, st, st_conf]
}

#[test]
fn the_indices_and_their_intervals_are_salibs_estimators_on_the_documented_resamples() {
    // To the bit: the same sums in the same order (each from −0.0, as
    // `Iterator::sum`), whatever the loops' arrangement and thread count.
    // The small designs have an input without effect, whose S1 is a sum
    // of −0.0 terms when every resampled f(B) is negative.
    let cases: Vec<(usize, usize, u64)> = std::iter::once((300, 4, 5))
        .chain((0..40).map(|seed| (2, 2, seed)))
        .collect();
    for (n, d, seed) in cases {
        let design = Design::new(n, d, Sampling::Random, seed).unwrap();
        let f = |x: &[f64]| match d {
            4 => x[0] + 2.0 * x[1] * x[2] + (3.0 * x[3]).sin(),
            _ => x[0],
        };
        let y: Vec<f64> = design.points().iter().map(|p| f(p)).collect();
        let resamples = 75;
        let got = indices(&design, &y, resamples, seed + 9).unwrap();
        let want = salib_by_hand(n, d, &y, resamples, seed + 9);
        for (name, got, want) in [
            ("S1", &got.s1, &want[0]),
            ("S1_conf", &got.s1_conf, &want[1]),
            ("ST", &got.st, &want[2]),
            ("ST_conf", &got.st_conf, &want[3]),
        ] {
            for j in 0..d {
                assert_eq!(
                    got[j].to_bits(),
                    want[j].to_bits(),
                    "n = {n}, seed {seed}: {name}[{j}] = {} against {}",
                    got[j],
                    want[j]
                );
            }
        }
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
            c.summary.config, c.position.st
        );
    }
}
