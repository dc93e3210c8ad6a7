//! Per-pass fit models: the sensor signal v as a function of the joint angle α.

use crate::RingMagnet;

/// A signal model for one pass, symmetric about `α0` = parameter 0.
///
/// The extremum of every model lies at α = α0 by construction, so the pass's
/// extremum is read off the fit directly, whatever the sign conventions.
pub trait PassModel: Sync {
    /// Parameter names, `alpha0_rad` first.
    fn param_names(&self) -> &'static [&'static str];
    /// Number of parameters.
    fn num_params(&self) -> usize {
        self.param_names().len()
    }
    /// Value at joint angle `alpha` (rad); fills ∂v/∂p into `grad`.
    fn eval(&self, alpha: f64, p: &[f64], grad: &mut [f64]) -> f64 {
        self.eval_half(HalfAngle::of(alpha - p[0]), p, grad)
    }
    /// [`PassModel::eval`] at the half angle from the extremum, (α − α0)/2:
    /// every model depends on α only through it, and a fit that evaluates
    /// many samples at one α0 gets it by angle subtraction
    /// ([`HalfAngle::between`]) without a trigonometric call per sample.
    fn eval_half(&self, half: HalfAngle, p: &[f64], grad: &mut [f64]) -> f64;
    /// [`PassModel::eval_half`] at every sample of a pass: sample i lies at
    /// `HalfAngle::between(half_alpha[i], h0)` from the extremum; its value
    /// goes to `values[i]` (when given) and ∂v/∂p_k to `columns[..][i]` for
    /// each `(k, column)` asked for. The same numbers as one call per
    /// sample, at a fraction of the cost: this provided body is compiled for
    /// each model, so `eval_half` is called directly and inlined rather than
    /// through the trait object once per sample.
    fn eval_pass(
        &self,
        half_alpha: &[HalfAngle],
        h0: HalfAngle,
        p: &[f64],
        mut values: Option<&mut [f64]>,
        columns: &mut [(usize, &mut [f64])],
    ) {
        let mut g = [0.0; MAX_PARAMS];
        let g = &mut g[..p.len()];
        for (i, &h) in half_alpha.iter().enumerate() {
            let v = self.eval_half(HalfAngle::between(h, h0), p, g);
            if let Some(values) = values.as_deref_mut() {
                values[i] = v;
            }
            for (k, column) in columns.iter_mut() {
                column[i] = g[*k];
            }
        }
    }
    /// Box bounds on all parameters except α0 (whose bounds come from the data).
    fn shape_bounds(&self) -> (Vec<f64>, Vec<f64>);
    /// Candidate values of the shape parameters (all but α0 and the linear
    /// offset/gain pair, which are solved for) to seed the nonlinear fit.
    fn shape_grid(&self) -> Vec<Vec<f64>>;
    /// Index range of the parameters that enter linearly as `c + k·φ(α)`:
    /// (offset index, gain index).
    fn linear_params(&self) -> (usize, usize) {
        (1, 2)
    }
}

/// The most parameters a [`PassModel`] may have (the size of the gradient
/// buffer of [`PassModel::eval_pass`]).
const MAX_PARAMS: usize = 8;

/// sin and cos of half an angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfAngle {
    /// sin(θ/2).
    pub sin: f64,
    /// cos(θ/2).
    pub cos: f64,
}

impl HalfAngle {
    /// Of a zero angle: angle subtraction of it returns a half angle bit
    /// for bit.
    pub const ZERO: HalfAngle = HalfAngle { sin: 0.0, cos: 1.0 };

    /// Of the angle `theta` (rad).
    pub fn of(theta: f64) -> Self {
        let (sin, cos) = (0.5 * theta).sin_cos();
        Self { sin, cos }
    }

    /// Of the difference a − b of two angles from their half angles.
    pub fn between(a: HalfAngle, b: HalfAngle) -> Self {
        Self {
            sin: a.sin * b.cos - a.cos * b.sin,
            cos: a.cos * b.cos + a.sin * b.sin,
        }
    }

    /// 1 − cos θ = 2 sin²(θ/2), without cancellation near θ = 0.
    pub fn one_minus_cos(self) -> f64 {
        2.0 * self.sin * self.sin
    }

    /// sin θ.
    pub fn sin_full(self) -> f64 {
        2.0 * self.sin * self.cos
    }
}

/// Inductive sensor (eq. 6): v = v₀ + k·d(α), d = √(g² + r² − 2gr cos(α − α0)).
///
/// `k·d` alone depends on k, g and r only through k·g and k·r, so (k, g, r)
/// are not identifiable. We fit the equivalent, well-conditioned form
///
/// v = c + A·h(α − α0; ρ),  h(φ; ρ) = 2(1 − cos φ) / (S + 1 − ρ),
/// S = √(1 + ρ² − 2ρ cos φ),
///
/// which is exactly v₀ + k·d with ρ = r/g, A = k·r, c = v₀ + k(g − r). It stays
/// smooth at ρ = 0 (a pure cosine: a sensor reading the axial coordinate, as
/// the paper's inductive sensor along y does) and allows ρ < 0 (a flatter
/// extremum) so that sensor non-linearity does not bias the fit.
/// Parameters: `[alpha0_rad, offset, gain, rho]`.
#[derive(Debug, Clone, Copy, Default)]
pub struct InductiveModel;

impl PassModel for InductiveModel {
    fn param_names(&self) -> &'static [&'static str] {
        &["alpha0_rad", "offset", "gain", "rho"]
    }
    #[inline(always)]
    fn eval_half(&self, half: HalfAngle, p: &[f64], grad: &mut [f64]) -> f64 {
        InductiveAt::new(p).eval_half(half, grad)
    }
    fn eval_pass(
        &self,
        half_alpha: &[HalfAngle],
        h0: HalfAngle,
        p: &[f64],
        values: Option<&mut [f64]>,
        columns: &mut [(usize, &mut [f64])],
    ) {
        InductiveAt::new(p).eval_pass_in_lanes(half_alpha, h0, values, columns);
    }
    fn shape_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (
            vec![f64::NEG_INFINITY, f64::NEG_INFINITY, -0.9],
            vec![f64::INFINITY, f64::INFINITY, 0.9],
        )
    }
    fn shape_grid(&self) -> Vec<Vec<f64>> {
        [-0.5, 0.0, 0.3, 0.6, 0.8]
            .iter()
            .map(|&r| vec![r])
            .collect()
    }
}

/// The inductive model at one parameter vector.
struct InductiveAt {
    c: f64,
    a: f64,
    rho: f64,
}

/// Per sample: 1 − cos φ, S and S + 1 − ρ, and h.
#[derive(Clone, Copy, Default)]
struct InductiveTerms {
    u: f64,
    s: f64,
    den: f64,
    h: f64,
}

impl InductiveAt {
    #[inline(always)]
    fn new(p: &[f64]) -> Self {
        Self {
            c: p[1],
            a: p[2],
            rho: p[3],
        }
    }
}

impl SampleTerms for InductiveAt {
    const NUM_PARAMS: usize = 4;
    type Terms = InductiveTerms;
    #[inline(always)]
    fn terms(&self, half: HalfAngle) -> InductiveTerms {
        let rho = self.rho;
        let u = half.one_minus_cos();
        let s = ((1.0 - rho).powi(2) + 2.0 * rho * u).sqrt();
        let den = s + 1.0 - rho;
        let h = 2.0 * u / den;
        InductiveTerms { u, s, den, h }
    }
    #[inline(always)]
    fn value(&self, t: &InductiveTerms) -> f64 {
        self.c + self.a * t.h
    }
    #[inline(always)]
    fn derivative(&self, index: usize, half: HalfAngle, t: &InductiveTerms) -> f64 {
        let (a, rho) = (self.a, self.rho);
        let InductiveTerms { u, s, den, h } = *t;
        match index {
            0 => {
                let dh_du = 2.0 / den - 2.0 * u * (rho / s) / (den * den);
                -a * dh_du * half.sin_full()
            }
            1 => 1.0,
            2 => h,
            3 => {
                let ds_drho = (u - (1.0 - rho)) / s;
                let dh_drho = -2.0 * u * (ds_drho - 1.0) / (den * den);
                a * dh_drho
            }
            _ => unreachable!("the inductive model has parameters 0 to 3, not {index}"),
        }
    }
}

/// Hall sensor (eq. 6 + 7): v = c + k·B(d(α)) with the ring magnet's on-axis
/// field B and d = √(g² + r² − 2gr cos(α − α0)), g = e + r.
///
/// The closest approach e = g − r (m) replaces g so that the bound e > 0
/// (target never touches the sensor) is a box bound. B is evaluated with
/// B_r = 1 T, so k carries the remanence and the sensor gain; c absorbs the
/// background field and the noise floor of the magnitude.
/// Parameters: `[alpha0_rad, offset, gain, gap_m, radius_m]`.
#[derive(Debug, Clone, Copy)]
pub struct HallModel {
    /// Target magnet geometry (its remanence is ignored: it is part of the gain).
    pub magnet: RingMagnet,
}

impl PassModel for HallModel {
    fn param_names(&self) -> &'static [&'static str] {
        &["alpha0_rad", "offset", "gain", "gap_m", "radius_m"]
    }
    #[inline(always)]
    fn eval_half(&self, half: HalfAngle, p: &[f64], grad: &mut [f64]) -> f64 {
        HallAt::new(self, p).eval_half(half, grad)
    }
    fn eval_pass(
        &self,
        half_alpha: &[HalfAngle],
        h0: HalfAngle,
        p: &[f64],
        values: Option<&mut [f64]>,
        columns: &mut [(usize, &mut [f64])],
    ) {
        HallAt::new(self, p).eval_pass_in_lanes(half_alpha, h0, values, columns);
    }
    fn shape_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (
            vec![f64::NEG_INFINITY, f64::NEG_INFINITY, 0.2e-3, 1e-3],
            vec![f64::INFINITY, f64::INFINITY, 80e-3, 300e-3],
        )
    }
    fn shape_grid(&self) -> Vec<Vec<f64>> {
        let mut grid = Vec::new();
        // Tip paths from a few mm (an outer tube) to tens of mm (tube 1).
        for e in [1e-3, 2e-3, 3e-3, 5e-3, 8e-3, 16e-3] {
            for r in [2e-3, 4e-3, 8e-3, 15e-3, 30e-3, 60e-3] {
                grid.push(vec![e, r]);
            }
        }
        grid
    }
}

/// The Hall model at one parameter vector.
struct HallAt {
    /// Offset, gain, closest approach e and radius r.
    c: f64,
    k: f64,
    e: f64,
    r: f64,
    /// The axis distance g = e + r.
    g: f64,
    /// The magnet at unit remanence (the gain carries it).
    unit: RingMagnet,
}

/// Per sample: 1 − cos φ, the distance d, the field B(d) and dB/dd.
#[derive(Clone, Copy, Default)]
struct HallTerms {
    u: f64,
    d: f64,
    b: f64,
    db: f64,
}

impl HallAt {
    #[inline(always)]
    fn new(model: &HallModel, p: &[f64]) -> Self {
        let (c, k, e, r) = (p[1], p[2], p[3], p[4]);
        Self {
            c,
            k,
            e,
            r,
            g: e + r,
            unit: RingMagnet {
                remanence_t: 1.0,
                ..model.magnet
            },
        }
    }
}

impl SampleTerms for HallAt {
    const NUM_PARAMS: usize = 5;
    type Terms = HallTerms;
    #[inline(always)]
    fn terms(&self, half: HalfAngle) -> HallTerms {
        let u = half.one_minus_cos();
        let d = (self.e * self.e + 2.0 * self.g * self.r * u).sqrt();
        let (b, db) = self.unit.on_axis(d);
        HallTerms { u, d, b, db }
    }
    #[inline(always)]
    fn value(&self, t: &HallTerms) -> f64 {
        self.c + self.k * t.b
    }
    #[inline(always)]
    fn derivative(&self, index: usize, half: HalfAngle, t: &HallTerms) -> f64 {
        let (k, e, r, g) = (self.k, self.e, self.r, self.g);
        let HallTerms { u, d, b, db } = *t;
        match index {
            0 => -k * db * g * r * half.sin_full() / d,
            1 => 1.0,
            2 => b,
            3 => k * db * (e + r * u) / d,
            4 => k * db * (e + 2.0 * r) * u / d,
            _ => unreachable!("the Hall model has parameters 0 to 4, not {index}"),
        }
    }
}

/// A model at one parameter vector, its work per sample split in two: the
/// terms every output needs, then the value and each derivative from them.
/// The split lets [`SampleTerms::eval_pass_in_lanes`] run each step over
/// several samples at once and compute only the derivatives asked for.
trait SampleTerms {
    /// The model's number of parameters.
    const NUM_PARAMS: usize;
    /// What the value and the derivatives share at one sample.
    type Terms: Copy + Default;
    /// The terms at the half angle from the extremum.
    fn terms(&self, half: HalfAngle) -> Self::Terms;
    /// The signal.
    fn value(&self, terms: &Self::Terms) -> f64;
    /// ∂v/∂p_index.
    fn derivative(&self, index: usize, half: HalfAngle, terms: &Self::Terms) -> f64;

    /// [`PassModel::eval_half`] from the split.
    #[inline(always)]
    fn eval_half(&self, half: HalfAngle, grad: &mut [f64]) -> f64 {
        let t = self.terms(half);
        for (k, g) in grad.iter_mut().enumerate().take(Self::NUM_PARAMS) {
            *g = self.derivative(k, half, &t);
        }
        self.value(&t)
    }

    /// [`PassModel::eval_pass`] eight samples at a time, each step over all
    /// eight before the next: the square roots and divisions that bound
    /// these models' cost then run as packed instructions. Each lane does
    /// the same IEEE operations in the same order as
    /// [`SampleTerms::eval_half`], so the numbers are the same bit for bit.
    #[inline(always)]
    fn eval_pass_in_lanes(
        &self,
        half_alpha: &[HalfAngle],
        h0: HalfAngle,
        mut values: Option<&mut [f64]>,
        columns: &mut [(usize, &mut [f64])],
    ) {
        const LANES: usize = 8;
        for (block, chunk) in half_alpha.chunks(LANES).enumerate() {
            let (from, n) = (block * LANES, chunk.len());
            // Lanes past the pass's end take the extremum: finite numbers
            // within the shape bounds, computed and dropped.
            let mut half = [HalfAngle::ZERO; LANES];
            for (h, &a) in half.iter_mut().zip(chunk) {
                *h = HalfAngle::between(a, h0);
            }
            let mut terms = [Self::Terms::default(); LANES];
            for l in 0..LANES {
                terms[l] = self.terms(half[l]);
            }
            if let Some(values) = values.as_deref_mut() {
                for (out, t) in values[from..from + n].iter_mut().zip(&terms) {
                    *out = self.value(t);
                }
            }
            for (k, column) in columns.iter_mut() {
                let mut g = [0.0; LANES];
                for l in 0..LANES {
                    g[l] = self.derivative(*k, half[l], &terms[l]);
                }
                for (out, x) in column[from..from + n].iter_mut().zip(g) {
                    *out = x;
                }
            }
        }
    }
}

/// Electromagnetic tracker (eq. 8) with a second harmonic:
/// y = h − r·sin(α − π/2 − α0) + r₂ cos 2(α − α0) = c + A cos φ + A₂ cos 2φ.
///
/// Eq. 8 assumes the tip moves on a circle in a plane parallel to x-y. A real
/// CTCR tip does not quite (torsion makes the tip angle a non-linear, odd
/// function of the joint angle; the path is not a circle), and because the EM
/// sweep is wide and generally not centred on the home, an unmodelled
/// symmetric term would bias α0. The cos 2φ term absorbs the leading part of
/// both effects while keeping the model symmetric about α0; on a true circle
/// A₂ → 0. Parameters: `[alpha0_rad, offset, amplitude, amplitude2]`.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmModel;

impl PassModel for EmModel {
    fn param_names(&self) -> &'static [&'static str] {
        &["alpha0_rad", "offset", "amplitude", "amplitude2"]
    }
    #[inline(always)]
    fn eval_half(&self, half: HalfAngle, p: &[f64], grad: &mut [f64]) -> f64 {
        let (s, c) = (half.sin_full(), 1.0 - half.one_minus_cos());
        let (s2, c2) = (2.0 * s * c, c * c - s * s);
        grad[0] = p[2] * s + 2.0 * p[3] * s2;
        grad[1] = 1.0;
        grad[2] = c;
        grad[3] = c2;
        p[1] + p[2] * c + p[3] * c2
    }
    fn shape_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![f64::NEG_INFINITY; 3], vec![f64::INFINITY; 3])
    }
    fn shape_grid(&self) -> Vec<Vec<f64>> {
        vec![vec![0.0]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_gradient(m: &dyn PassModel, p: &[f64], alphas: &[f64]) {
        let n = m.num_params();
        let mut g = vec![0.0; n];
        let mut scratch = vec![0.0; n];
        for &a in alphas {
            m.eval(a, p, &mut g);
            for k in 0..n {
                let h = 1e-6 * p[k].abs().max(1e-3);
                let mut pp = p.to_vec();
                pp[k] += h;
                let up = m.eval(a, &pp, &mut scratch);
                pp[k] -= 2.0 * h;
                let dn = m.eval(a, &pp, &mut scratch);
                let fd = (up - dn) / (2.0 * h);
                let tol = 1e-5 * (fd.abs() + g[k].abs()) + 1e-9;
                assert!(
                    (fd - g[k]).abs() < tol,
                    "param {k} at α={a}: fd {fd} vs {}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn analytic_gradients_match_finite_differences() {
        let alphas = [-0.6, -0.2, 0.01, 0.3, 0.7];
        check_gradient(&InductiveModel, &[0.05, 0.3, 1.2, 0.4], &alphas);
        check_gradient(&InductiveModel, &[0.05, 0.3, 1.2, -0.3], &alphas);
        check_gradient(
            &HallModel {
                magnet: RingMagnet::default(),
            },
            &[0.05, 0.1, 2.0, 3e-3, 20e-3],
            &alphas,
        );
        check_gradient(&EmModel, &[0.05, -30.0, -20.0, 1.5], &alphas);
    }

    /// A whole pass at once gives, bit for bit, what one `eval_half` per
    /// sample at the subtracted half angle gives, for every model: the
    /// values alone, each gradient column alone and with the values (the
    /// value and the gain are what a projected fit's residuals ask for),
    /// all columns at once; and nothing past the pass's samples is written.
    /// 41 samples: five blocks of eight lanes and a part block.
    #[test]
    fn a_pass_at_once_is_one_evaluation_per_sample() {
        let half_alpha: Vec<HalfAngle> = (0..41)
            .map(|i| HalfAngle::of(-0.6 + 1.2 * i as f64 / 40.0))
            .collect();
        let m = half_alpha.len();
        for (model, p) in every_model(0.05) {
            let model = model.as_ref();
            let h0 = HalfAngle::of(p[0]);
            let n = p.len();
            let mut expect_v = vec![0.0; m];
            let mut expect_g = vec![vec![0.0; n]; m];
            for (i, &h) in half_alpha.iter().enumerate() {
                expect_v[i] = model.eval_half(HalfAngle::between(h, h0), &p, &mut expect_g[i]);
            }
            let same = |got: &[f64], want: &dyn Fn(usize) -> f64, what: &str| {
                for i in 0..m {
                    assert_eq!(got[i].to_bits(), want(i).to_bits(), "{what} at sample {i}");
                }
                // A sentinel past the pass stays.
                assert!(
                    got[m..].iter().all(|x| *x == 7.0),
                    "{what}: written past the pass"
                );
            };
            // Buffers three longer than the pass: the sentinels past it must
            // stay.
            let mut values = vec![7.0; m + 3];
            model.eval_pass(&half_alpha, h0, &p, Some(&mut values), &mut []);
            same(&values, &|i| expect_v[i], "values alone");
            for k in 0..n {
                for with_values in [false, true] {
                    let (mut values, mut column) = (vec![7.0; m + 3], vec![7.0; m + 3]);
                    model.eval_pass(
                        &half_alpha,
                        h0,
                        &p,
                        with_values.then_some(&mut values[..]),
                        &mut [(k, &mut column[..])],
                    );
                    same(&column, &|i| expect_g[i][k], &format!("∂/∂p{k}"));
                    if with_values {
                        same(&values, &|i| expect_v[i], &format!("values with ∂/∂p{k}"));
                    }
                }
            }
            let mut all = vec![vec![7.0; m + 3]; n];
            let mut columns: Vec<(usize, &mut [f64])> = all
                .iter_mut()
                .enumerate()
                .map(|(k, c)| (k, &mut c[..]))
                .collect();
            model.eval_pass(&half_alpha, h0, &p, None, &mut columns);
            for (k, column) in all.iter().enumerate() {
                same(column, &|i| expect_g[i][k], &format!("∂/∂p{k} among all"));
            }
        }
    }

    /// The inductive and Hall models' values and gradients are, bit for
    /// bit, those of their formulas written out one sample at a time (the
    /// code these models had before their work was split for lanes): the
    /// split reorders no operation.
    #[test]
    fn the_split_models_compute_their_formulas_as_written() {
        fn inductive(half: HalfAngle, p: &[f64]) -> (f64, [f64; 4]) {
            let (c, a, rho) = (p[1], p[2], p[3]);
            let u = half.one_minus_cos();
            let s = ((1.0 - rho).powi(2) + 2.0 * rho * u).sqrt();
            let den = s + 1.0 - rho;
            let h = 2.0 * u / den;
            let dh_du = 2.0 / den - 2.0 * u * (rho / s) / (den * den);
            let ds_drho = (u - (1.0 - rho)) / s;
            let dh_drho = -2.0 * u * (ds_drho - 1.0) / (den * den);
            let g = [-a * dh_du * half.sin_full(), 1.0, h, a * dh_drho];
            (c + a * h, g)
        }
        fn hall(magnet: RingMagnet, half: HalfAngle, p: &[f64]) -> (f64, [f64; 5]) {
            let (c, k, e, r) = (p[1], p[2], p[3], p[4]);
            let u = half.one_minus_cos();
            let g = e + r;
            let d = (e * e + 2.0 * g * r * u).sqrt();
            let unit = RingMagnet {
                remanence_t: 1.0,
                ..magnet
            };
            let (b, db) = unit.on_axis(d);
            let grad = [
                -k * db * g * r * half.sin_full() / d,
                1.0,
                b,
                k * db * (e + r * u) / d,
                k * db * (e + 2.0 * r) * u / d,
            ];
            (c + k * b, grad)
        }
        let magnet = RingMagnet::from_mm(6.0, 2.0, 3.0, 1.2);
        let hall_model = HallModel { magnet };
        for i in 0..200 {
            let half = HalfAngle::of(-1.2 + 2.4 * i as f64 / 199.0);
            for p in [[0.05, 0.3, 1.2, 0.4], [-0.1, 0.2, -0.7, -0.6]] {
                let mut g = [0.0; 4];
                let v = InductiveModel.eval_half(half, &p, &mut g);
                let (want_v, want_g) = inductive(half, &p);
                assert_eq!(v.to_bits(), want_v.to_bits(), "inductive value {i}");
                assert_eq!(
                    g.map(f64::to_bits),
                    want_g.map(f64::to_bits),
                    "inductive {i}"
                );
            }
            for p in [
                [0.05, 0.1, 2.0, 3e-3, 20e-3],
                [0.2, -0.4, 0.8, 0.7e-3, 4e-3],
            ] {
                let mut g = [0.0; 5];
                let v = hall_model.eval_half(half, &p, &mut g);
                let (want_v, want_g) = hall(magnet, half, &p);
                assert_eq!(v.to_bits(), want_v.to_bits(), "Hall value {i}");
                assert_eq!(g.map(f64::to_bits), want_g.map(f64::to_bits), "Hall {i}");
            }
        }
    }

    /// The half angle of a difference from the two half angles is the half
    /// angle of the difference itself.
    #[test]
    fn half_angle_of_a_difference_by_angle_subtraction() {
        for (a, b) in [(0.3, 0.1), (-1.2, 0.4), (2.9, -2.9), (0.5, 0.5)] {
            let h = HalfAngle::between(HalfAngle::of(a), HalfAngle::of(b));
            let d = HalfAngle::of(a - b);
            assert!((h.sin - d.sin).abs() < 1e-15 && (h.cos - d.cos).abs() < 1e-15);
            assert!((h.sin_full() - (a - b).sin()).abs() < 1e-15);
            assert!((h.one_minus_cos() - (1.0 - (a - b).cos())).abs() < 1e-15);
        }
    }

    #[test]
    fn inductive_form_equals_offset_plus_gain_times_euclidean_distance() {
        // v0 + k·d with g = 25, r = 20 ⇔ c = v0 + k(g − r), A = k·r, ρ = r/g.
        let (v0, k, g, r, a0) = (0.2, 0.6, 25.0, 20.0, 0.1);
        let p = [a0, v0 + k * (g - r), k * r, r / g];
        let mut grad = [0.0; 4];
        for alpha in [-0.8f64, -0.1, 0.1, 0.5] {
            let d = (g * g + r * r - 2.0 * g * r * (alpha - a0).cos()).sqrt();
            let v = InductiveModel.eval(alpha, &p, &mut grad);
            assert!((v - (v0 + k * d)).abs() < 1e-12);
        }
    }

    /// Each model with typical parameters, its extremum at `alpha0` (rad).
    fn every_model(alpha0: f64) -> [(Box<dyn PassModel>, Vec<f64>); 3] {
        let hall = HallModel {
            magnet: RingMagnet::default(),
        };
        [
            (Box::new(InductiveModel), vec![alpha0, 0.3, 1.2, 0.4]),
            (Box::new(hall), vec![alpha0, 0.1, 2.0, 3e-3, 20e-3]),
            (Box::new(EmModel), vec![alpha0, -30.0, -20.0, 1.5]),
        ]
    }

    #[test]
    fn every_model_is_symmetric_about_alpha0() {
        for (m, p) in every_model(0.2) {
            let mut g = vec![0.0; m.num_params()];
            for d in [0.05, 0.3, 0.9] {
                let l = m.eval(0.2 - d, &p, &mut g);
                let r = m.eval(0.2 + d, &p, &mut g);
                assert!((l - r).abs() < 1e-12 * l.abs().max(1.0));
            }
            m.eval(0.2, &p, &mut g);
            assert!(g[0].abs() < 1e-12, "zero slope at the extremum");
        }
    }
}
