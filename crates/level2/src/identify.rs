//! Identification: bounded robust least squares on the tip positions, with
//! an identifiability check before the fit and the covariance after it.

use ctcr_lsq::{covariance, Loss, Problem, TerminationReason, TrustRegionReflective};
use ctcr_model::{FkSolver, Joints, Robot};
use nalgebra::{DMatrix, DVector, Vector3};

use crate::params::{ParamKind, ParamSet, Registration};
use crate::poses::Pose;
use crate::Level2Error;

/// Settings of [`identify`].
#[derive(Debug, Clone)]
pub struct IdentifyOptions {
    /// The model's solver settings.
    pub solver: FkSolver,
    /// A direction of the column-scaled Jacobian whose singular value is
    /// below this fraction of the largest is not determined by the poses:
    /// the parameter dominating it is held at nominal. 1e-3 means a noise
    /// amplification of up to 1000 over the best-determined direction.
    pub min_singular_ratio: f64,
    /// Robust loss against tracker glitches (Huber, then Cauchy at the
    /// estimated noise scale); `false` fits ordinary least squares.
    pub robust: bool,
    /// Evaluation budget per least-squares stage.
    pub max_nfev: usize,
}

impl Default for IdentifyOptions {
    fn default() -> Self {
        Self {
            solver: crate::model_solver(),
            min_singular_ratio: 1e-3,
            robust: true,
            max_nfev: 200,
        }
    }
}

/// One parameter's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamEstimate {
    /// Which parameter.
    pub kind: ParamKind,
    /// Its name (see [`ParamKind::name`]).
    pub name: String,
    /// Identified value (the nominal one when held).
    pub value: f64,
    /// Standard error (0 when held: not estimated).
    pub std_err: f64,
    /// Value in the nominal robot.
    pub nominal: f64,
    /// Held at nominal because the poses cannot determine it.
    pub held: bool,
    /// Why it was held.
    pub held_reason: Option<String>,
}

/// A pose the fit did not use.
#[derive(Debug, Clone, PartialEq)]
pub struct DroppedPose {
    /// 1-based pose number in the input.
    pub pose: usize,
    /// Why.
    pub reason: String,
}

/// The result of [`identify`].
#[derive(Debug, Clone)]
pub struct Identification {
    /// Every selected parameter, in order, with value and standard error.
    pub params: Vec<ParamEstimate>,
    /// Correlation matrix over `params` (held parameters are constants:
    /// 1 on the diagonal, 0 elsewhere).
    pub correlation: Vec<Vec<f64>>,
    /// The robot with the identified values.
    pub robot: Robot,
    /// The identified registration (identity unless selected).
    pub registration: Registration,
    /// Singular values of the column-scaled Jacobian at nominal, over all
    /// selected parameters (descending; the identifiability check).
    pub singular_values: Vec<f64>,
    /// The same over the parameters actually fitted.
    pub singular_values_fitted: Vec<f64>,
    /// Tip error norm per used pose before (nominal robot), mm.
    pub tip_errors_before_mm: Vec<f64>,
    /// Tip error norm per used pose after, mm.
    pub tip_errors_after_mm: Vec<f64>,
    /// 1-based input numbers of the used poses (same order as the errors).
    pub used_poses: Vec<usize>,
    /// Poses dropped (their configuration did not converge in the model).
    pub dropped: Vec<DroppedPose>,
    /// Used poses down-weighted as outliers by the robust loss (1-based).
    pub outliers: Vec<usize>,
    /// Robust estimate of the per-axis tracker noise from the residuals (mm).
    pub noise_sigma_mm: f64,
    /// Why the final least-squares stage stopped.
    pub termination: TerminationReason,
    /// Model evaluations (residual vectors) over all stages.
    pub evaluations: usize,
}

impl Identification {
    /// RMS of the tip error before identification (mm).
    pub fn tip_rms_before_mm(&self) -> f64 {
        rms(&self.tip_errors_before_mm)
    }
    /// RMS of the tip error after identification (mm).
    pub fn tip_rms_after_mm(&self) -> f64 {
        rms(&self.tip_errors_after_mm)
    }
}

/// Root mean square of values (0 for none).
pub fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Model tips (mm, tracker frame) of the poses, `None` where the model does
/// not converge.
pub fn predicted_tips_mm(
    solver: &FkSolver,
    robot: &Robot,
    registration: &Registration,
    poses: &[Pose],
) -> Vec<Option<Vector3<f64>>> {
    poses
        .iter()
        .map(|p| {
            solver
                .solve(robot, &p.joints())
                .ok()
                .map(|s| registration.apply(&(s.tip_m * 1e3)))
        })
        .collect()
}

/// Tip error norms (mm) of the poses for a robot, `None` where the model
/// does not converge: how held-out poses are scored.
pub fn tip_errors_mm(
    solver: &FkSolver,
    robot: &Robot,
    registration: &Registration,
    poses: &[Pose],
) -> Vec<Option<f64>> {
    predicted_tips_mm(solver, robot, registration, poses)
        .into_iter()
        .zip(poses)
        .map(|(t, p)| t.map(|t| (t - p.tip_mm).norm()))
        .collect()
}

/// The tip model over the fitted parameters; held ones stay at nominal.
struct TipProblem<'a> {
    nominal: &'a Robot,
    set: &'a ParamSet,
    /// Full parameter vector; free entries are overwritten from x.
    base: Vec<f64>,
    /// Indices of the free parameters in `set`.
    free: Vec<usize>,
    joints: Vec<Joints>,
    measured: Vec<Vector3<f64>>,
    /// u_z(0) of each pose at nominal: the warm start of every solve.
    warm: Vec<Vec<f64>>,
    solver: FkSolver,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl TipProblem<'_> {
    fn full(&self, x: &DVector<f64>) -> Vec<f64> {
        let mut v = self.base.clone();
        for (k, &i) in self.free.iter().enumerate() {
            v[i] = x[k];
        }
        v
    }

    /// Base-frame tips (mm) for a full parameter vector; NaN where the
    /// model fails (the solver then rejects the step).
    fn tips(&self, full: &[f64]) -> Vec<Vector3<f64>> {
        let (robot, _) = self.set.apply(self.nominal, full);
        self.joints
            .iter()
            .zip(&self.warm)
            .map(|(q, w)| {
                self.solver
                    .solve_from(&robot, q, Some(w))
                    .or_else(|_| self.solver.solve(&robot, q))
                    .map(|s| s.tip_m * 1e3)
                    .unwrap_or_else(|_| Vector3::repeat(f64::NAN))
            })
            .collect()
    }

    fn fill(&self, tips: &[Vector3<f64>], reg: &Registration, out: &mut [f64]) {
        for (k, (t, m)) in tips.iter().zip(&self.measured).enumerate() {
            let e = reg.apply(t) - m;
            out[3 * k..3 * k + 3].copy_from_slice(e.as_slice());
        }
    }

    /// Jacobian over the columns `cols` (indices into `set`) at `full`.
    fn jacobian_cols(&self, full: &[f64], cols: &[usize]) -> DMatrix<f64> {
        let m = 3 * self.joints.len();
        let mut j = DMatrix::zeros(m, cols.len());
        let (_, reg0) = self.set.apply(self.nominal, full);
        let mut tips0: Option<Vec<Vector3<f64>>> = None;
        let mut plus = vec![0.0; m];
        let mut minus = vec![0.0; m];
        for (c, &i) in cols.iter().enumerate() {
            let kind = self.set.kinds[i];
            let h = kind.fd_step(full[i]);
            let mut vp = full.to_vec();
            let mut vm = full.to_vec();
            vp[i] += h;
            vm[i] -= h;
            if kind.is_registration() {
                // The robot does not change: one set of tips serves all six.
                let tips = tips0.get_or_insert_with(|| self.tips(full));
                self.fill(tips, &self.set.apply(self.nominal, &vp).1, &mut plus);
                self.fill(tips, &self.set.apply(self.nominal, &vm).1, &mut minus);
            } else {
                self.fill(&self.tips(&vp), &reg0, &mut plus);
                self.fill(&self.tips(&vm), &reg0, &mut minus);
            }
            for r in 0..m {
                j[(r, c)] = (plus[r] - minus[r]) / (2.0 * h);
            }
        }
        j
    }
}

impl Problem for TipProblem<'_> {
    fn num_params(&self) -> usize {
        self.free.len()
    }
    fn num_residuals(&self) -> usize {
        3 * self.joints.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        let full = self.full(x);
        let (_, reg) = self.set.apply(self.nominal, &full);
        self.fill(&self.tips(&full), &reg, r.as_mut_slice());
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let full = self.full(x);
        j.copy_from(&self.jacobian_cols(&full, &self.free));
    }
    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        (
            DVector::from_iterator(self.free.len(), self.free.iter().map(|&i| self.lower[i])),
            DVector::from_iterator(self.free.len(), self.free.iter().map(|&i| self.upper[i])),
        )
    }
}

/// Singular values (descending) and right singular vectors of `j` with its
/// columns scaled to unit norm.
fn scaled_svd(j: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
    let mut s = j.clone();
    for mut c in s.column_iter_mut() {
        let n = c.norm();
        if n > 0.0 {
            c /= n;
        }
    }
    let svd = s.svd(false, true);
    let v_t = svd.v_t.expect("requested");
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let values = order.iter().map(|&k| svd.singular_values[k]).collect();
    let p = j.ncols();
    let v = DMatrix::from_fn(p, order.len(), |r, c| v_t[(order[c], r)]);
    (values, v)
}

/// Decides which parameters the poses determine. Returns the free indices
/// and, per held index, the reason.
fn identifiable(
    j: &DMatrix<f64>,
    names: &[String],
    min_ratio: f64,
) -> (Vec<usize>, Vec<(usize, String)>) {
    let norms: Vec<f64> = j.column_iter().map(|c| c.norm()).collect();
    let max_norm = norms.iter().cloned().fold(0.0, f64::max);
    let mut held = Vec::new();
    let mut free: Vec<usize> = Vec::new();
    for (k, &n) in norms.iter().enumerate() {
        let moves = n.is_finite() && n > 1e-9 * max_norm;
        if !moves || max_norm == 0.0 {
            held.push((k, "the poses do not move the tip with it".to_string()));
        } else {
            free.push(k);
        }
    }
    while free.len() > 1 {
        let sub = DMatrix::from_fn(j.nrows(), free.len(), |r, c| j[(r, free[c])]);
        let (s, v) = scaled_svd(&sub);
        let (smax, smin) = (s[0], s[s.len() - 1]);
        if smin >= min_ratio * smax {
            break;
        }
        let weak = v.column(s.len() - 1);
        let (worst, _) = weak
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .expect("non-empty");
        let partners: Vec<&str> = weak
            .iter()
            .enumerate()
            .filter(|&(c, w)| c != worst && w.abs() > 0.2)
            .map(|(c, _)| names[free[c]].as_str())
            .collect();
        let reason = if partners.is_empty() {
            format!(
                "the poses barely determine it (scaled singular value {:.1e} of the largest)",
                smin / smax
            )
        } else {
            format!(
                "the poses cannot separate it from {} (scaled singular value {:.1e} of the largest)",
                partners.join(", "),
                smin / smax
            )
        };
        held.push((free[worst], reason));
        free.remove(worst);
    }
    held.sort_by_key(|h| h.0);
    (free, held)
}

/// 1.4826 × median absolute value: the noise σ of Gaussian residuals,
/// unmoved by a few glitches.
fn robust_sigma(r: &DVector<f64>) -> f64 {
    let mut a: Vec<f64> = r
        .iter()
        .map(|v| v.abs())
        .filter(|v| v.is_finite())
        .collect();
    if a.is_empty() {
        return f64::NAN;
    }
    a.sort_by(|x, y| x.total_cmp(y));
    1.4826 * a[a.len() / 2]
}

/// Identifies the parameters `set` of `nominal` from tracked `poses`.
///
/// Every pose must satisfy the nominal robot's joint constraints (else an
/// error naming it); a pose whose configuration does not converge in the
/// model is dropped and listed. The Jacobian is by central differences
/// ([`ParamKind::fd_step`]). Before the fit, the column-scaled Jacobian at
/// nominal is checked: a parameter whose column vanishes, or which
/// dominates a direction with a singular value below
/// `min_singular_ratio` of the largest, is held at nominal and named. The
/// fit is the bounded trust-region solver with, when `robust`, a Huber loss
/// (scale 1 mm, convex, from the nominal start) and then a Cauchy loss at
/// 2.385 σ̂ (σ̂ from the residuals' median absolute value), which gives a
/// tracker glitch no pull. The covariance is s² (Jᵀ W J)⁻¹ from the final
/// Jacobian J, the loss's IRLS weights W and s² = Σ w r² / (m − p).
pub fn identify(
    nominal: &Robot,
    set: &ParamSet,
    poses: &[Pose],
    options: &IdentifyOptions,
) -> Result<Identification, Level2Error> {
    if !(options.min_singular_ratio > 0.0 && options.min_singular_ratio < 1.0) {
        return Err(Level2Error::Settings(format!(
            "min_singular_ratio must be in (0, 1), not {}",
            options.min_singular_ratio
        )));
    }
    let n = nominal.len();
    let solver = options.solver;
    let mut joints = Vec::new();
    let mut measured = Vec::new();
    let mut warm = Vec::new();
    let mut used = Vec::new();
    let mut dropped = Vec::new();
    let mut before = Vec::new();
    for (k, p) in poses.iter().enumerate() {
        let pose = k + 1;
        if p.alpha_deg.len() != n || p.beta_mm.len() != n {
            return Err(Level2Error::Pose {
                pose,
                message: format!(
                    "{} rotations and {} translations for a {n}-tube robot",
                    p.alpha_deg.len(),
                    p.beta_mm.len()
                ),
            });
        }
        let all: Vec<f64> = p
            .alpha_deg
            .iter()
            .chain(&p.beta_mm)
            .chain(p.tip_mm.iter())
            .copied()
            .collect();
        if all.iter().any(|v| !v.is_finite()) {
            return Err(Level2Error::Pose {
                pose,
                message: "joint readings and tip must be finite numbers".into(),
            });
        }
        let q = p.joints();
        nominal.check_joints(&q).map_err(|e| Level2Error::Pose {
            pose,
            message: format!("outside the joint limits: {e}"),
        })?;
        match solver.solve(nominal, &q) {
            Ok(s) => {
                before.push((s.tip_m * 1e3 - p.tip_mm).norm());
                warm.push(s.uz0_per_m);
                joints.push(q);
                measured.push(p.tip_mm);
                used.push(pose);
            }
            Err(e) => dropped.push(DroppedPose {
                pose,
                reason: format!("the model does not converge there ({e})"),
            }),
        }
    }
    let p_all = set.len();
    if used.len() < p_all {
        return Err(Level2Error::TooFewPoses {
            poses: used.len(),
            params: p_all,
        });
    }
    let nominal_values = set.values(nominal);
    let (lower, upper): (Vec<f64>, Vec<f64>) = set.kinds.iter().map(|k| k.bounds(nominal)).unzip();
    let names = set.names();
    let mut problem = TipProblem {
        nominal,
        set,
        base: nominal_values.clone(),
        free: (0..p_all).collect(),
        joints,
        measured,
        warm,
        solver,
        lower,
        upper,
    };
    let j0 = problem.jacobian_cols(&nominal_values, &problem.free.clone());
    let (singular_values, _) = scaled_svd(&j0);
    let (free, held) = identifiable(&j0, &names, options.min_singular_ratio);
    if free.is_empty() {
        return Err(Level2Error::NothingIdentifiable(names.join(", ")));
    }
    let sub = DMatrix::from_fn(j0.nrows(), free.len(), |r, c| j0[(r, free[c])]);
    let (singular_values_fitted, _) = scaled_svd(&sub);
    problem.free = free.clone();
    let x0 = DVector::from_iterator(free.len(), free.iter().map(|&i| nominal_values[i]));

    let stage = |loss: Loss, scale: f64, x: DVector<f64>| {
        TrustRegionReflective {
            max_nfev: Some(options.max_nfev),
            ..TrustRegionReflective::with_loss(loss, scale)
        }
        .minimize(&problem, x)
    };
    let (report, loss, scale, mut evaluations) = if options.robust {
        let first = stage(Loss::Huber, 1.0, x0)?;
        let sigma = robust_sigma(&first.residuals).max(1e-4);
        let scale = 2.385 * sigma;
        let second = stage(Loss::Cauchy, scale, first.x.clone())?;
        let ev = first.nfev;
        (second, Loss::Cauchy, scale, ev)
    } else {
        (stage(Loss::Linear, 1.0, x0)?, Loss::Linear, 1.0, 0)
    };
    evaluations += report.nfev;
    let full = problem.full(&report.x);
    let (robot, registration) = set.apply(nominal, &full);

    // Covariance from the final Jacobian with the loss's IRLS weights.
    let r = &report.residuals;
    let m = r.len();
    let weights: Vec<f64> = r
        .iter()
        .map(|&v| match loss {
            Loss::Cauchy => 1.0 / (1.0 + (v / scale).powi(2)),
            _ => 1.0,
        })
        .collect();
    let jf = problem.jacobian_cols(&full, &free);
    let pf = free.len();
    let mut gram = DMatrix::zeros(pf, pf);
    let mut wcost = 0.0;
    for i in 0..m {
        let row = jf.row(i);
        gram += weights[i] * row.transpose() * row;
        wcost += 0.5 * weights[i] * r[i] * r[i];
    }
    let (cov, _) = covariance(&gram, wcost, m, pf);
    let mut params: Vec<ParamEstimate> = set
        .kinds
        .iter()
        .enumerate()
        .map(|(i, &kind)| ParamEstimate {
            kind,
            name: names[i].clone(),
            value: full[i],
            std_err: 0.0,
            nominal: nominal_values[i],
            held: false,
            held_reason: None,
        })
        .collect();
    for (i, reason) in &held {
        params[*i].held = true;
        params[*i].held_reason = Some(reason.clone());
    }
    let mut correlation = vec![vec![0.0; p_all]; p_all];
    for (i, row) in correlation.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for (a, &i) in free.iter().enumerate() {
        params[i].std_err = cov[(a, a)].max(0.0).sqrt();
        for (b, &k) in free.iter().enumerate() {
            let d = (cov[(a, a)] * cov[(b, b)]).sqrt();
            if a != b && d > 0.0 {
                correlation[i][k] = cov[(a, b)] / d;
            }
        }
    }
    let after: Vec<f64> = (0..m / 3)
        .map(|k| Vector3::new(r[3 * k], r[3 * k + 1], r[3 * k + 2]).norm())
        .collect();
    let noise_sigma_mm = robust_sigma(r);
    let outliers = if loss == Loss::Cauchy {
        (0..m / 3)
            .filter(|&k| (0..3).any(|a| r[3 * k + a].abs() > 3.0 * scale))
            .map(|k| used[k])
            .collect()
    } else {
        Vec::new()
    };
    Ok(Identification {
        params,
        correlation,
        robot,
        registration,
        singular_values,
        singular_values_fitted,
        tip_errors_before_mm: before,
        tip_errors_after_mm: after,
        used_poses: used,
        dropped,
        outliers,
        noise_sigma_mm,
        termination: report.termination,
        evaluations,
    })
}
