//! Global variance-based sensitivity analysis.
//!
//! * [`Design`]: the A / B sample matrices (N × D in the unit cube) from a
//!   seeded random or a Sobol' sequence; AB_j is A with column j from B, so a
//!   study costs N·(D + 2) model evaluations (no second order).
//! * [`indices`]: SALib 1.6's estimators, so results compare with SALib:
//!   outputs normalised, V = population variance of [f(A), f(B)],
//!   S1_j = mean(f(B)·(f(AB_j) − f(A)))/V (Saltelli 2010),
//!   ST_j = ½ mean((f(A) − f(AB_j))²)/V (Jansen), confidence intervals
//!   z_{0.975}·std of the estimates over bootstrap resamples of the rows.
//! * [`study`]: the paper's Fig. 3 — home-position offsets Δα_i, Δβ_i against
//!   tip position and orientation error, per robot configuration.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

pub mod study;

/// How the base samples are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sampling {
    /// Seeded pseudo-random (ChaCha8).
    Random,
    /// Sobol' low-discrepancy sequence (Joe–Kuo direction numbers), with a
    /// seeded random digital shift.
    Sobol,
}

/// Base sample matrices A and B, row-major, values in [0, 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// Rows N.
    pub n: usize,
    /// Dimensions D.
    pub d: usize,
    /// A (N × D).
    pub a: Vec<f64>,
    /// B (N × D).
    pub b: Vec<f64>,
}

/// Errors of the analysis.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SensitivityError {
    /// The design is too small or too wide.
    #[error(
        "a Sobol analysis needs N ≥ 2 samples and 1 ≤ D ≤ {max} parameters (got N = {n}, D = {d})"
    )]
    Size { n: usize, d: usize, max: usize },
    /// A Sobol' sequence of more dimensions than there are direction numbers.
    #[error("a Sobol' sequence has 1 to {max} dimensions here (asked for {dims}); use random sampling for more")]
    SobolDimensions {
        /// Dimensions asked for.
        dims: usize,
        /// [`MAX_SOBOL_DIMS`].
        max: usize,
    },
    /// The outputs have no variance.
    #[error("the model output does not vary over the design: indices are undefined")]
    NoVariance,
    /// Output arrays of the wrong length.
    #[error("expected {expected} outputs, got {got}")]
    Length { expected: usize, got: usize },
}

/// Joe–Kuo direction numbers (file new-joe-kuo-6.21201 of "Constructing
/// Sobol sequences with better two-dimensional projections", SIAM J. Sci.
/// Comput. 30, 2008) for dimensions 2..=64: the degree s of the primitive
/// polynomial, its middle coefficients a as an integer, and m_1..m_s (zero
/// padded). Dimension 1 is van der Corput's. The test
/// `sobol_points_match_scipy_joe_kuo_in_all_64_dimensions` checks every
/// dimension against SciPy's unscrambled `qmc.Sobol`, which reads the same file.
#[rustfmt::skip]
const JOE_KUO: [(u32, u32, [u32; 9]); MAX_SOBOL_DIMS - 1] = [
    (1, 0, [1, 0, 0, 0, 0, 0, 0, 0, 0]), // dimension 2
    (2, 1, [1, 3, 0, 0, 0, 0, 0, 0, 0]), // dimension 3
    (3, 1, [1, 3, 1, 0, 0, 0, 0, 0, 0]), // dimension 4
    (3, 2, [1, 1, 1, 0, 0, 0, 0, 0, 0]), // dimension 5
    (4, 1, [1, 1, 3, 3, 0, 0, 0, 0, 0]), // dimension 6
    (4, 4, [1, 3, 5, 13, 0, 0, 0, 0, 0]), // dimension 7
    (5, 2, [1, 1, 5, 5, 17, 0, 0, 0, 0]), // dimension 8
    (5, 4, [1, 1, 5, 5, 5, 0, 0, 0, 0]), // dimension 9
    (5, 7, [1, 1, 7, 11, 19, 0, 0, 0, 0]), // dimension 10
    (5, 11, [1, 1, 5, 1, 1, 0, 0, 0, 0]), // dimension 11
    (5, 13, [1, 1, 1, 3, 11, 0, 0, 0, 0]), // dimension 12
    (5, 14, [1, 3, 5, 5, 31, 0, 0, 0, 0]), // dimension 13
    (6, 1, [1, 3, 3, 9, 7, 49, 0, 0, 0]), // dimension 14
    (6, 13, [1, 1, 1, 15, 21, 21, 0, 0, 0]), // dimension 15
    (6, 16, [1, 3, 1, 13, 27, 49, 0, 0, 0]), // dimension 16
    (6, 19, [1, 1, 1, 15, 7, 5, 0, 0, 0]), // dimension 17
    (6, 22, [1, 3, 1, 15, 13, 25, 0, 0, 0]), // dimension 18
    (6, 25, [1, 1, 5, 5, 19, 61, 0, 0, 0]), // dimension 19
    (7, 1, [1, 3, 7, 11, 23, 15, 103, 0, 0]), // dimension 20
    (7, 4, [1, 3, 7, 13, 13, 15, 69, 0, 0]), // dimension 21
    (7, 7, [1, 1, 3, 13, 7, 35, 63, 0, 0]), // dimension 22
    (7, 8, [1, 3, 5, 9, 1, 25, 53, 0, 0]), // dimension 23
    (7, 14, [1, 3, 1, 13, 9, 35, 107, 0, 0]), // dimension 24
    (7, 19, [1, 3, 1, 5, 27, 61, 31, 0, 0]), // dimension 25
    (7, 21, [1, 1, 5, 11, 19, 41, 61, 0, 0]), // dimension 26
    (7, 28, [1, 3, 5, 3, 3, 13, 69, 0, 0]), // dimension 27
    (7, 31, [1, 1, 7, 13, 1, 19, 1, 0, 0]), // dimension 28
    (7, 32, [1, 3, 7, 5, 13, 19, 59, 0, 0]), // dimension 29
    (7, 37, [1, 1, 3, 9, 25, 29, 41, 0, 0]), // dimension 30
    (7, 41, [1, 3, 5, 13, 23, 1, 55, 0, 0]), // dimension 31
    (7, 42, [1, 3, 7, 3, 13, 59, 17, 0, 0]), // dimension 32
    (7, 50, [1, 3, 1, 3, 5, 53, 69, 0, 0]), // dimension 33
    (7, 55, [1, 1, 5, 5, 23, 33, 13, 0, 0]), // dimension 34
    (7, 56, [1, 1, 7, 7, 1, 61, 123, 0, 0]), // dimension 35
    (7, 59, [1, 1, 7, 9, 13, 61, 49, 0, 0]), // dimension 36
    (7, 62, [1, 3, 3, 5, 3, 55, 33, 0, 0]), // dimension 37
    (8, 14, [1, 3, 1, 15, 31, 13, 49, 245, 0]), // dimension 38
    (8, 21, [1, 3, 5, 15, 31, 59, 63, 97, 0]), // dimension 39
    (8, 22, [1, 3, 1, 11, 11, 11, 77, 249, 0]), // dimension 40
    (8, 38, [1, 3, 1, 11, 27, 43, 71, 9, 0]), // dimension 41
    (8, 47, [1, 1, 7, 15, 21, 11, 81, 45, 0]), // dimension 42
    (8, 49, [1, 3, 7, 3, 25, 31, 65, 79, 0]), // dimension 43
    (8, 50, [1, 3, 1, 1, 19, 11, 3, 205, 0]), // dimension 44
    (8, 52, [1, 1, 5, 9, 19, 21, 29, 157, 0]), // dimension 45
    (8, 56, [1, 3, 7, 11, 1, 33, 89, 185, 0]), // dimension 46
    (8, 67, [1, 3, 3, 3, 15, 9, 79, 71, 0]), // dimension 47
    (8, 70, [1, 3, 7, 11, 15, 39, 119, 27, 0]), // dimension 48
    (8, 84, [1, 1, 3, 1, 11, 31, 97, 225, 0]), // dimension 49
    (8, 97, [1, 1, 1, 3, 23, 43, 57, 177, 0]), // dimension 50
    (8, 103, [1, 3, 7, 7, 17, 17, 37, 71, 0]), // dimension 51
    (8, 115, [1, 3, 1, 5, 27, 63, 123, 213, 0]), // dimension 52
    (8, 122, [1, 1, 3, 5, 11, 43, 53, 133, 0]), // dimension 53
    (9, 8, [1, 3, 5, 5, 29, 17, 47, 173, 479]), // dimension 54
    (9, 13, [1, 3, 3, 11, 3, 1, 109, 9, 69]), // dimension 55
    (9, 16, [1, 1, 1, 5, 17, 39, 23, 5, 343]), // dimension 56
    (9, 22, [1, 3, 1, 5, 25, 15, 31, 103, 499]), // dimension 57
    (9, 25, [1, 1, 1, 11, 11, 17, 63, 105, 183]), // dimension 58
    (9, 44, [1, 1, 5, 11, 9, 29, 97, 231, 363]), // dimension 59
    (9, 47, [1, 1, 5, 15, 19, 45, 41, 7, 383]), // dimension 60
    (9, 52, [1, 3, 7, 7, 31, 19, 83, 137, 221]), // dimension 61
    (9, 55, [1, 1, 1, 3, 23, 15, 111, 223, 83]), // dimension 62
    (9, 59, [1, 1, 5, 13, 31, 15, 55, 25, 161]), // dimension 63
    (9, 62, [1, 1, 3, 13, 25, 47, 39, 87, 257]), // dimension 64
];

/// Most dimensions of a Sobol' sequence; a design uses 2D of them (A and B),
/// so D ≤ 32 parameters (a 4-tube robot's home offsets need D = 8).
pub const MAX_SOBOL_DIMS: usize = 64;

/// Direction numbers v_k (k = 1..32, scaled to 32 bits) for one dimension.
fn directions(dim: usize) -> [u32; 32] {
    let mut v = [0u32; 32];
    if dim == 0 {
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = 1u32 << (31 - k);
        }
        return v;
    }
    let (s, a, m) = JOE_KUO[dim - 1];
    let s = s as usize;
    for k in 0..s {
        v[k] = m[k] << (31 - k);
    }
    for k in s..32 {
        let mut x = v[k - s] ^ (v[k - s] >> s);
        for j in 1..s {
            if (a >> (s - 1 - j)) & 1 == 1 {
                x ^= v[k - j];
            }
        }
        v[k] = x;
    }
    v
}

/// The first `n` points of a `dims`-dimensional Sobol' sequence (Gray-code
/// order, starting after the origin), row-major; 1 ≤ `dims` ≤
/// [`MAX_SOBOL_DIMS`].
pub fn sobol_points(n: usize, dims: usize) -> Result<Vec<f64>, SensitivityError> {
    if dims == 0 || dims > MAX_SOBOL_DIMS {
        return Err(SensitivityError::SobolDimensions {
            dims,
            max: MAX_SOBOL_DIMS,
        });
    }
    let v: Vec<[u32; 32]> = (0..dims).map(directions).collect();
    let mut x = vec![0u32; dims];
    let mut out = Vec::with_capacity(n * dims);
    for i in 0..n as u64 {
        // Point i+1: flip by the direction of the lowest zero bit of i.
        let c = (!i).trailing_zeros() as usize;
        for j in 0..dims {
            x[j] ^= v[j][c.min(31)];
            out.push(x[j] as f64 / 4294967296.0);
        }
    }
    Ok(out)
}

impl Design {
    /// N × D matrices A and B from a seed.
    pub fn new(
        n: usize,
        d: usize,
        sampling: Sampling,
        seed: u64,
    ) -> Result<Self, SensitivityError> {
        let max = match sampling {
            Sampling::Random => 64,
            Sampling::Sobol => MAX_SOBOL_DIMS / 2,
        };
        if n < 2 || d == 0 || d > max {
            return Err(SensitivityError::Size { n, d, max });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (a, b) = match sampling {
            Sampling::Random => {
                let a = (0..n * d).map(|_| rng.gen::<f64>()).collect();
                let b = (0..n * d).map(|_| rng.gen::<f64>()).collect();
                (a, b)
            }
            Sampling::Sobol => {
                // A from the first D dimensions of a 2D-dimensional sequence,
                // B from the last D (Saltelli's construction), shifted.
                let pts = sobol_points(n, 2 * d)?;
                let shift: Vec<f64> = (0..2 * d).map(|_| rng.gen::<f64>()).collect();
                let at = |i: usize, j: usize| (pts[i * 2 * d + j] + shift[j]).fract();
                let a = (0..n)
                    .flat_map(|i| (0..d).map(move |j| (i, j)))
                    .map(|(i, j)| at(i, j))
                    .collect();
                let b = (0..n)
                    .flat_map(|i| (0..d).map(move |j| (i, j)))
                    .map(|(i, j)| at(i, d + j))
                    .collect();
                (a, b)
            }
        };
        Ok(Self { n, d, a, b })
    }

    /// Every evaluation point in order: A (N rows), B (N rows), then AB_j for
    /// j = 0..D (N rows each): N·(D + 2) rows of D.
    pub fn points(&self) -> Vec<Vec<f64>> {
        let (n, d) = (self.n, self.d);
        let row = |m: &[f64], i: usize| m[i * d..(i + 1) * d].to_vec();
        let mut out = Vec::with_capacity(n * (d + 2));
        out.extend((0..n).map(|i| row(&self.a, i)));
        out.extend((0..n).map(|i| row(&self.b, i)));
        for j in 0..d {
            out.extend((0..n).map(|i| {
                let mut r = row(&self.a, i);
                r[j] = self.b[i * d + j];
                r
            }));
        }
        out
    }
}

/// First-order and total indices with confidence half-widths.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Indices {
    /// First-order S1 per parameter.
    pub s1: Vec<f64>,
    /// Confidence half-width of S1.
    pub s1_conf: Vec<f64>,
    /// Total effect ST per parameter.
    pub st: Vec<f64>,
    /// Confidence half-width of ST.
    pub st_conf: Vec<f64>,
}

/// The outputs the estimators read, row by row: f(A), f(B) and, row-major,
/// f(AB_j) for every j (one row's d values side by side, so that one pass
/// over a resample's rows updates all 2d sums).
struct Outputs<'a> {
    fa: &'a [f64],
    fb: &'a [f64],
    /// f(AB_j)(row i) at i·d + j.
    fab: Vec<f64>,
    d: usize,
}

impl Outputs<'_> {
    /// S1 and ST over `rows` (with repeats, for a bootstrap resample). Every
    /// sum runs over the rows in their order from −0.0, as `Iterator::sum`
    /// per index would, so the estimates are those of one sum per index to
    /// the bit, however the loops are arranged.
    fn estimates(&self, rows: &[usize]) -> (Vec<f64>, Vec<f64>) {
        let (fa, fb, d) = (self.fa, self.fb, self.d);
        let m = rows.len() as f64;
        // V over [f(A), f(B)] of the rows: f(A)'s first, then f(B)'s.
        let count = 2.0 * m;
        let sum_a = rows.iter().fold(-0.0, |acc, &i| acc + fa[i]);
        let mean = rows.iter().fold(sum_a, |acc, &i| acc + fb[i]) / count;
        let sq_a = rows
            .iter()
            .fold(-0.0, |acc, &i| acc + (fa[i] - mean).powi(2));
        let var = rows
            .iter()
            .fold(sq_a, |acc, &i| acc + (fb[i] - mean).powi(2))
            / count;
        let mut first = vec![-0.0; d];
        let mut total = vec![-0.0; d];
        for &i in rows {
            let (a, b) = (fa[i], fb[i]);
            let row = &self.fab[i * d..(i + 1) * d];
            for ((f, s1), st) in row.iter().zip(&mut first).zip(&mut total) {
                *s1 += b * (f - a);
                *st += (a - f).powi(2);
            }
        }
        (
            first.iter().map(|s| s / m / var).collect(),
            total.iter().map(|s| 0.5 * s / m / var).collect(),
        )
    }
}

/// Sobol indices from the outputs at [`Design::points`] (in that order).
/// `resamples` bootstrap resamples (seeded) give the 95 % half-widths.
pub fn indices(
    design: &Design,
    y: &[f64],
    resamples: usize,
    seed: u64,
) -> Result<Indices, SensitivityError> {
    let (n, d) = (design.n, design.d);
    let expected = n * (d + 2);
    if y.len() != expected {
        return Err(SensitivityError::Length {
            expected,
            got: y.len(),
        });
    }
    // SALib normalises the outputs by their mean and standard deviation.
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let sd = (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / y.len() as f64).sqrt();
    if sd.is_nan() || sd <= 0.0 || !sd.is_finite() {
        return Err(SensitivityError::NoVariance);
    }
    let y: Vec<f64> = y.iter().map(|v| (v - mean) / sd).collect();
    let outputs = Outputs {
        fa: &y[..n],
        fb: &y[n..2 * n],
        fab: (0..n)
            .flat_map(|i| (0..d).map(move |j| (i, j)))
            .map(|(i, j)| y[(2 + j) * n + i])
            .collect(),
        d,
    };
    let all: Vec<usize> = (0..n).collect();
    let (s1, st) = outputs.estimates(&all);
    let z = 1.959963984540054;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b1: Vec<Vec<f64>> = vec![Vec::with_capacity(resamples); d];
    let mut bt: Vec<Vec<f64>> = vec![Vec::with_capacity(resamples); d];
    // The rows of a batch of resamples are drawn in turn from the one
    // generator (so the intervals do not depend on the thread count), the
    // batch's estimates in parallel: between two configurations' model
    // solves this was the study's one serial part.
    const BATCH: usize = 32;
    let mut left = resamples;
    while left > 0 {
        let batch: Vec<Vec<usize>> = (0..left.min(BATCH))
            .map(|_| (0..n).map(|_| rng.gen_range(0..n)).collect())
            .collect();
        left -= batch.len();
        let estimates: Vec<(Vec<f64>, Vec<f64>)> = batch
            .par_iter()
            .map(|rows| outputs.estimates(rows))
            .collect();
        for (r1, rt) in estimates {
            for j in 0..d {
                b1[j].push(r1[j]);
                bt[j].push(rt[j]);
            }
        }
    }
    let sd1 = |v: &[f64]| {
        if v.len() < 2 {
            return f64::NAN;
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    Ok(Indices {
        s1,
        s1_conf: b1.iter().map(|v| z * sd1(v)).collect(),
        st,
        st_conf: bt.iter().map(|v| z * sd1(v)).collect(),
    })
}
