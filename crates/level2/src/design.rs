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
    /// Candidate configurations sampled.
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
    /// Snapping freedom is also required of the nominal robot with every
    /// precurvature this fraction larger (its true value is uncertain).
    pub stress_kappa_rel: f64,
    /// Shortest exposed length of the outermost tube (mm).
    pub min_exposed_mm: f64,
    /// Longest exposed length of the outermost tube (mm).
    pub max_exposed_mm: f64,
    /// Longest protrusion of a tube beyond the next outer one (mm).
    pub max_protrusion_mm: f64,
    /// Tracker noise per axis the design plans for (mm).
    pub noise_mm: f64,
    /// What the greedy selection optimises.
    pub criterion: DesignCriterion,
}

/// The optimality criterion of the greedy selection. Both work on the
/// information matrix M of the parameters measured in their target
/// accuracies ([`crate::ParamKind::target_accuracy`]), with the prior
/// uncertainties ([`crate::ParamKind::prior_scale`]) as its start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DesignCriterion {
    /// Maximise log det M (the volume of the confidence ellipsoid; the
    /// classic choice, blind to which parameter is worst determined).
    DOptimal,
    /// Minimise tr M⁻¹: the sum of the squared predicted errors, each in
    /// units of its target accuracy, so the worst-determined parameter (the
    /// outermost tube's offset on the paper robot) gets the poses it needs.
    AOptimal,
}

impl Default for DesignOptions {
    /// 600 candidates, seed 1, α within ±180°, 3.5 mm margin (β offsets of
    /// ±2 mm and length errors of ±1 mm with room to spare), singular
    /// value above half its aligned start (a fold of the perturbed true robot
    /// may sit near a nominal dip to 0.25), 24 continuation steps, 0.04 mm
    /// tracker noise, A-optimal.
    fn default() -> Self {
        Self {
            candidates: 600,
            seed: 1,
            alpha_limit_deg: 180.0,
            margin_mm: 3.5,
            min_singular_fraction: 0.5,
            path_steps: 24,
            stress_kappa_rel: 0.1,
            min_exposed_mm: 5.0,
            max_exposed_mm: 150.0,
            max_protrusion_mm: 150.0,
            noise_mm: 0.04,
            criterion: DesignCriterion::AOptimal,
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
    /// log det of the information matrix (target-accuracy units, prior
    /// included).
    pub log_det: f64,
    /// Predicted standard error of each parameter (its own unit) for the
    /// design at the planned noise: what identification should reach.
    pub predicted_std_err: Vec<f64>,
}

/// Whether `q` stays feasible with every tube shifted by ±`margin_m`.
pub fn feasible_with_margin(robot: &Robot, q: &Joints, margin_m: f64) -> bool {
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
/// configuration to `q` as a bench drives it — every joint from 0 to its
/// reading on one coordinated profile, so the relative angles α_i − α_1
/// grow linearly, unwrapped — has no jump and keeps the singular value up,
/// and the rotation the other way round (the path to the other solution
/// branch, if there is one) and a cold solve end at the same tip. Where two
/// stable branches coexist (near 180° relative rotation of curved tubes) the
/// robot's shape depends on how it got there, so such a configuration
/// cannot be used for identification.
fn snapping_free(solver: &FkSolver, robot: &Robot, q: &Joints, o: &DesignOptions) -> bool {
    let steps = o.path_steps.max(2);
    let tau = std::f64::consts::TAU;
    let a1 = q.alpha_rad[0];
    // The relative angles as driven, and the same configuration reached
    // the other way round each relative rotation.
    let rel_driven: Vec<f64> = q.alpha_rad.iter().map(|&a| a - a1).collect();
    let rel_other: Vec<f64> = rel_driven
        .iter()
        .map(|&d| {
            let short = {
                let w = d.rem_euclid(tau);
                if w > 0.5 * tau {
                    w - tau
                } else {
                    w
                }
            };
            if (short - d).abs() > 1e-12 {
                short
            } else if d == 0.0 {
                0.0
            } else {
                d - tau * d.signum()
            }
        })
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
    let Ok(driven) = follow_path(solver, robot, &path(&rel_driven)) else {
        return false;
    };
    let start = driven.points[0].min_singular_value;
    if !driven.jumps.is_empty()
        || driven
            .points
            .iter()
            .any(|p| p.min_singular_value < o.min_singular_fraction * start)
    {
        return false;
    }
    let end = driven.points[steps].solution.tip_m;
    let Ok(other) = follow_path(solver, robot, &path(&rel_other)) else {
        return false;
    };
    let Ok(cold) = solver.solve(robot, q) else {
        return false;
    };
    // 1 µm: far above the solver's error, far below any second branch.
    (other.points[steps].solution.tip_m - end).norm() < 1e-6 && (cold.tip_m - end).norm() < 1e-6
}

/// Tip Jacobian rows (3 × p, mm per target accuracy) of one configuration
/// at the nominal parameters, by central differences.
fn scaled_rows(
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
        let d = (tip(&vp)? - tip(&vm)?) / (2.0 * h) * kind.target_accuracy(v0[c]);
        rows.set_column(c, &d);
    }
    Some(rows)
}

/// A candidate configuration (joint readings) from 2n numbers in [0, 1):
/// α_i uniform within ±`alpha_limit_deg`; the outermost tube exposed
/// between `min_exposed_mm` and min(`max_exposed_mm`, L_n); each inner tube
/// reaching 5 mm to min(`max_protrusion_mm`, L_i − L_{i+1}) beyond the
/// next. Unlike the model's generic sampler, the outermost tube may be
/// nearly retracted, with its curved part partly behind the base plate:
/// there its translation changes the exposed curved length, which is what
/// determines its offset.
fn candidate(robot: &Robot, u: &[f64], o: &DesignOptions) -> Joints {
    let n = robot.len();
    let l: Vec<f64> = robot.tubes.iter().map(|t| t.length_m() * 1e3).collect();
    let alpha_rad = u[..n]
        .iter()
        .map(|x| ((2.0 * x - 1.0) * o.alpha_limit_deg.min(180.0)).to_radians())
        .collect();
    let mut exposed = vec![0.0; n];
    let hi = o.max_exposed_mm.min(l[n - 1]);
    let lo = o.min_exposed_mm.min(hi);
    exposed[n - 1] = lo + u[2 * n - 1] * (hi - lo);
    for i in (0..n - 1).rev() {
        let room = o.max_protrusion_mm.min(l[i] - l[i + 1]).max(0.0);
        let gap = 5f64.min(room);
        exposed[i] = exposed[i + 1] + gap + u[n + i] * (room - gap);
    }
    let beta_true: Vec<f64> = (0..n)
        .map(|i| (exposed[i] - l[i]).min(0.0) * 1e-3)
        .collect();
    Joints {
        alpha_rad,
        beta_m: robot.reading_beta_m(&beta_true),
    }
}

/// Designs `count` configurations for identifying `set` on `nominal`.
///
/// Candidates come from `Joints::feasible_from_unit` (seeded), limited to
/// |α| ≤ `alpha_limit_deg`, kept if feasible with the margin and snapping
/// free. Each candidate's tip Jacobian is measured in the parameters'
/// target accuracies, and the information matrix starts from their prior
/// uncertainties. Greedy selection then adds, one at a time, the candidate
/// that best improves the [`DesignCriterion`] (closed-form rank-3 updates).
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
    let margin_ok = options.margin_mm.is_finite() && options.margin_mm >= 0.0;
    let noise_ok = options.noise_mm.is_finite() && options.noise_mm > 0.0;
    if !(limit_ok && margin_ok && noise_ok) {
        return Err(Level2Error::Settings(
            "the rotation limit must be > 0°, the margin ≥ 0 mm and the noise > 0 mm".into(),
        ));
    }
    let solver = crate::model_solver();
    let n = nominal.len();
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    // The true robot differs: a candidate must also be snapping free on a
    // robot 10 % more curved than nominal (the stability number grows with
    // curvature and with stiffness; E ±10 % and κ ±5 % move it by less).
    let mut stressed = nominal.clone();
    for t in &mut stressed.tubes {
        t.kappa_per_m *= 1.0 + options.stress_kappa_rel;
    }
    let mut cands: Vec<(Joints, DMatrix<f64>)> = Vec::new();
    for _ in 0..options.candidates {
        let u: Vec<f64> = (0..2 * n).map(|_| rng.gen()).collect();
        let q = candidate(nominal, &u, options);
        if !feasible_with_margin(nominal, &q, options.margin_mm * 1e-3)
            || !snapping_free(&solver, nominal, &q, options)
            || !snapping_free(&solver, &stressed, &q, options)
        {
            continue;
        }
        if let Some(rows) = scaled_rows(&solver, nominal, set, &q) {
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
    let v0 = set.values(nominal);
    let sigma2 = options.noise_mm * options.noise_mm;
    // Information in target-accuracy units, times σ²: the prior's
    // (accuracy/prior)² σ² plus Σ Jᵀ J of the chosen poses.
    let mut info = DMatrix::<f64>::from_diagonal(&nalgebra::DVector::from_iterator(
        p,
        set.kinds
            .iter()
            .zip(&v0)
            .map(|(k, &v)| sigma2 * (k.target_accuracy(v) / k.prior_scale(v)).powi(2)),
    ));
    let mut taken = vec![false; cands.len()];
    let mut configs = Vec::with_capacity(count);
    let eye3 = DMatrix::<f64>::identity(3, 3);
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
            let ji = j * &inv;
            let s = &eye3 + &ji * j.transpose();
            let gain = match options.criterion {
                // Determinant lemma: det(M + JᵀJ) = det M · det(I + J M⁻¹ Jᵀ).
                DesignCriterion::DOptimal => s.determinant().max(f64::MIN_POSITIVE).ln(),
                // Woodbury: tr M⁻¹ falls by tr(M⁻¹ Jᵀ S⁻¹ J M⁻¹).
                DesignCriterion::AOptimal => match s.clone().try_inverse() {
                    Some(si) => (ji.transpose() * si * &ji).trace(),
                    None => f64::NEG_INFINITY,
                },
            };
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
    let inv = info
        .clone()
        .try_inverse()
        .ok_or_else(|| Level2Error::Settings("information matrix singular".into()))?;
    let predicted_std_err = set
        .kinds
        .iter()
        .zip(&v0)
        .enumerate()
        .map(|(i, (k, &v))| k.target_accuracy(v) * (sigma2 * inv[(i, i)]).max(0.0).sqrt())
        .collect();
    Ok(Design {
        configs,
        usable_candidates: cands.len(),
        log_det,
        predicted_std_err,
    })
}
