//! Experiment design: N feasible, snapping-free configurations that make
//! the parameters best determined (greedy D-optimal selection over sampled
//! candidates).

use ctcr_model::{follow_path, FkSolver, Joints, Robot};
use nalgebra::{DMatrix, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::params::ParamSet;
use crate::Level2Error;

/// Settings of [`design`].
#[derive(Debug, Clone)]
pub struct DesignOptions {
    /// Candidate configurations sampled (`Joints::feasible_from_unit`).
    pub candidates: usize,
    /// Seed of the candidate sampler.
    pub seed: u64,
    /// Rotation limit: |α_i| ≤ this (deg).
    pub alpha_limit_deg: f64,
    /// Every candidate must stay feasible if any tube's true translation
    /// differs from nominal by up to this (mm): the offsets being
    /// identified must not push a designed pose out of the joint limits.
    pub margin_mm: f64,
    /// Snapping-free: along the rotation from the aligned configuration
    /// (every α = 0) to the candidate, continuation finds no jump and the
    /// shooting Jacobian's smallest singular value stays above this
    /// fraction of its value at the aligned start.
    pub min_singular_fraction: f64,
    /// Steps of that continuation path.
    pub path_steps: usize,
}

impl Default for DesignOptions {
    /// 600 candidates, seed 1, α within ±180°, 3.5 mm margin (β offsets of
    /// ±2 mm and length errors of ±1 mm with room to spare), singular
    /// value above half its aligned start (a fold of the perturbed true robot
    /// may sit near a nominal dip to 0.25), 24 continuation steps.
    fn default() -> Self {
        Self {
            candidates: 600,
            seed: 1,
            alpha_limit_deg: 180.0,
            margin_mm: 3.5,
            min_singular_fraction: 0.5,
            path_steps: 24,
        }
    }
}

/// A designed set of configurations.
#[derive(Debug, Clone)]
pub struct Design {
    /// The chosen configurations (joint readings), in selection order.
    pub configs: Vec<Joints>,
    /// Candidates that passed the feasibility and snapping checks.
    pub usable_candidates: usize,
    /// log det of the prior-scaled information matrix Σ Jᵀ J of the design.
    pub log_det: f64,
}

/// Whether `q` stays feasible with every tube shifted by ±`margin_m`.
fn feasible_with_margin(robot: &Robot, q: &Joints, margin_m: f64) -> bool {
    let n = robot.len();
    (0..1usize << n).all(|mask| {
        let mut qq = q.clone();
        for i in 0..n {
            qq.beta_m[i] += if mask >> i & 1 == 1 {
                margin_m
            } else {
                -margin_m
            };
        }
        robot.check_joints(&qq).is_ok()
    })
}

/// Whether `q` is free of snapping (see
/// [`DesignOptions::min_singular_fraction`]): the rotation from the aligned
/// configuration to `q` — relative angles the short way round — has no
/// jump and keeps the singular value up, and the same rotation the long way
/// round (the path to the other solution branch, if there is one) and a
/// cold solve end at the same tip. Where two stable branches coexist (near
/// 180° relative rotation of curved tubes) the robot's shape depends on how
/// it got there, so such a configuration cannot be used for identification.
fn snapping_free(solver: &FkSolver, robot: &Robot, q: &Joints, o: &DesignOptions) -> bool {
    let steps = o.path_steps.max(2);
    let tau = std::f64::consts::TAU;
    let a1 = q.alpha_rad[0];
    let rel_short: Vec<f64> = q
        .alpha_rad
        .iter()
        .map(|&a| {
            let d = (a - a1).rem_euclid(tau);
            if d > 0.5 * tau {
                d - tau
            } else {
                d
            }
        })
        .collect();
    let rel_long: Vec<f64> = rel_short
        .iter()
        .map(|&d| if d == 0.0 { 0.0 } else { d - tau * d.signum() })
        .collect();
    let path = |rel: &[f64]| -> Vec<Joints> {
        (0..=steps)
            .map(|k| {
                let t = k as f64 / steps as f64;
                Joints {
                    alpha_rad: rel.iter().map(|d| t * a1 + t * d).collect(),
                    beta_m: q.beta_m.clone(),
                }
            })
            .collect()
    };
    let Ok(short) = follow_path(solver, robot, &path(&rel_short)) else {
        return false;
    };
    let start = short.points[0].min_singular_value;
    if !short.jumps.is_empty()
        || short
            .points
            .iter()
            .any(|p| p.min_singular_value < o.min_singular_fraction * start)
    {
        return false;
    }
    let end = short.points[steps].solution.tip_m;
    let Ok(long) = follow_path(solver, robot, &path(&rel_long)) else {
        return false;
    };
    let Ok(cold) = solver.solve(robot, q) else {
        return false;
    };
    // 1 µm: far above the solver's error, far below any second branch.
    (long.points[steps].solution.tip_m - end).norm() < 1e-6 && (cold.tip_m - end).norm() < 1e-6
}

/// Tip Jacobian rows (3 × p, mm per prior scale) of one configuration at
/// the nominal parameters, by central differences.
fn prior_scaled_rows(
    solver: &FkSolver,
    nominal: &Robot,
    set: &ParamSet,
    q: &Joints,
) -> Option<DMatrix<f64>> {
    let v0 = set.values(nominal);
    let base = solver.solve(nominal, q).ok()?;
    let tip = |v: &[f64]| -> Option<Vector3<f64>> {
        let (robot, reg) = set.apply(nominal, v);
        let s = solver.solve_from(&robot, q, Some(&base.uz0_per_m)).ok()?;
        Some(reg.apply(&(s.tip_m * 1e3)))
    };
    let mut rows = DMatrix::zeros(3, set.len());
    for (c, kind) in set.kinds.iter().enumerate() {
        let h = kind.fd_step(v0[c]);
        let (mut vp, mut vm) = (v0.clone(), v0.clone());
        vp[c] += h;
        vm[c] -= h;
        let d = (tip(&vp)? - tip(&vm)?) / (2.0 * h) * kind.prior_scale(v0[c]);
        rows.set_column(c, &d);
    }
    Some(rows)
}

/// Designs `count` configurations for identifying `set` on `nominal`.
///
/// Candidates come from `Joints::feasible_from_unit` (seeded), limited to
/// |α| ≤ `alpha_limit_deg`, kept if feasible with the margin and snapping
/// free. Each candidate's tip Jacobian is scaled by the parameters' prior
/// uncertainties ([`crate::ParamKind::prior_scale`]), so that the
/// information matrix M = Σ Jᵀ J weighs a millimetre of tip against each
/// parameter's plausible error. Greedy D-optimal selection then adds, one at
/// a time, the candidate that most increases log det M (by the matrix
/// determinant lemma, log det(I₃ + J M⁻¹ Jᵀ)), starting from M = 10⁻⁶ I.
pub fn design(
    nominal: &Robot,
    set: &ParamSet,
    count: usize,
    options: &DesignOptions,
) -> Result<Design, Level2Error> {
    if count == 0 {
        return Err(Level2Error::Settings(
            "the design needs at least one configuration".into(),
        ));
    }
    let limit_ok = options.alpha_limit_deg > 0.0 && options.alpha_limit_deg.is_finite();
    if !limit_ok || !options.margin_mm.is_finite() || options.margin_mm < 0.0 {
        return Err(Level2Error::Settings(
            "the rotation limit must be > 0° and the margin ≥ 0 mm".into(),
        ));
    }
    let solver = FkSolver::default();
    let n = nominal.len();
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let frac = (options.alpha_limit_deg / 180.0).min(1.0);
    let mut cands: Vec<(Joints, DMatrix<f64>)> = Vec::new();
    for _ in 0..options.candidates {
        let mut u: Vec<f64> = (0..2 * n).map(|_| rng.gen()).collect();
        for a in &mut u[..n] {
            *a = 0.5 + frac * (*a - 0.5);
        }
        let q = Joints::feasible_from_unit(nominal, &u);
        if !feasible_with_margin(nominal, &q, options.margin_mm * 1e-3)
            || !snapping_free(&solver, nominal, &q, options)
        {
            continue;
        }
        if let Some(rows) = prior_scaled_rows(&solver, nominal, set, &q) {
            cands.push((q, rows));
        }
    }
    if cands.len() < count {
        return Err(Level2Error::TooFewCandidates {
            found: cands.len(),
            wanted: count,
        });
    }
    let p = set.len();
    let mut info = DMatrix::<f64>::identity(p, p) * 1e-6;
    let mut taken = vec![false; cands.len()];
    let mut configs = Vec::with_capacity(count);
    for _ in 0..count {
        let inv = info
            .clone()
            .try_inverse()
            .ok_or_else(|| Level2Error::Settings("information matrix singular".into()))?;
        let mut best = (f64::NEG_INFINITY, 0);
        for (k, (_, j)) in cands.iter().enumerate() {
            if taken[k] {
                continue;
            }
            let s = DMatrix::<f64>::identity(3, 3) + j * &inv * j.transpose();
            let gain = s.determinant().max(f64::MIN_POSITIVE).ln();
            if gain > best.0 {
                best = (gain, k);
            }
        }
        let k = best.1;
        taken[k] = true;
        info += cands[k].1.transpose() * &cands[k].1;
        configs.push(cands[k].0.clone());
    }
    let log_det = info.determinant().max(f64::MIN_POSITIVE).ln();
    Ok(Design {
        configs,
        usable_candidates: cands.len(),
        log_det,
    })
}
