//! The paper's Fig. 3: how offsets of the home position, Δα_i ∈ ±5° and
//! Δβ_i ∈ ±3 mm, contribute to the tip position error ‖r − r*‖ and the tip
//! orientation error ∠(t, t*) over random robot configurations.

use std::sync::atomic::{AtomicUsize, Ordering};

use ctcr_model::{FkSolver, Joints, ModelError, Robot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use crate::{indices, Design, Indices, Sampling, SensitivityError};

/// Study settings (boundary units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StudySettings {
    /// Random robot configurations.
    pub configs: usize,
    /// Base samples N per configuration (N·(2n + 2) solves each).
    pub samples: usize,
    /// Seed of configurations, design and bootstrap.
    pub seed: u64,
    /// Δα_i uniform in ±this (deg).
    pub alpha_range_deg: f64,
    /// Δβ_i uniform in ±this (mm).
    pub beta_range_mm: f64,
    /// Design.
    pub sampling: Sampling,
    /// Bootstrap resamples for the confidence intervals.
    pub resamples: usize,
}

impl Default for StudySettings {
    /// The paper's study: 20 configurations, 5000 samples, ±5°, ±3 mm.
    fn default() -> Self {
        Self {
            configs: 20,
            samples: 5000,
            seed: 1,
            alpha_range_deg: 5.0,
            beta_range_mm: 3.0,
            sampling: Sampling::Random,
            resamples: 100,
        }
    }
}

impl StudySettings {
    /// The design of configuration `c` (0-based) over `parameters`
    /// offsets: its own seed, derived from the study's.
    pub fn design(&self, c: usize, parameters: usize) -> Result<Design, SensitivityError> {
        Design::new(
            self.samples,
            parameters,
            self.sampling,
            self.seed.wrapping_mul(7919).wrapping_add(c as u64),
        )
    }

    /// `q` offset by the design point `u` (unit cube, rotations then
    /// translations): Δα_i = (2u_i − 1)·`alpha_range_deg`, Δβ_i =
    /// (2u_{n+i} − 1)·`beta_range_mm`.
    pub fn perturbed(&self, q: &Joints, u: &[f64]) -> Joints {
        let n = q.alpha_rad.len();
        let mut p = q.clone();
        for i in 0..n {
            p.alpha_rad[i] += ((2.0 * u[i] - 1.0) * self.alpha_range_deg).to_radians();
            p.beta_m[i] += (2.0 * u[n + i] - 1.0) * self.beta_range_mm * 1e-3;
        }
        p
    }
}

/// Errors of the study.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Sensitivity(#[from] SensitivityError),
    #[error("configuration {config}: {source}")]
    Model { config: usize, source: ModelError },
    #[error("could not find {wanted} configurations whose every perturbation is feasible ({found} after {tries} tries)")]
    NoConfigs {
        wanted: usize,
        found: usize,
        tries: usize,
    },
    #[error("invalid setting: {0}")]
    Setting(String),
}

/// One configuration and the mean tip errors its perturbations caused:
/// what every report of a configuration states, whichever indices it holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConfigSummary {
    /// Configuration number (1-based).
    pub config: usize,
    /// Nominal rotations (deg).
    pub alpha_deg: Vec<f64>,
    /// Nominal translations (mm).
    pub beta_mm: Vec<f64>,
    /// Nominal tip (mm).
    pub tip_mm: [f64; 3],
    /// Mean tip position error over the design (mm).
    pub mean_position_error_mm: f64,
    /// Mean tip orientation error (deg).
    pub mean_orientation_error_deg: f64,
}

/// One configuration's result.
#[derive(Debug, Clone, Serialize)]
pub struct ConfigResult {
    /// The configuration and its mean errors.
    #[serde(flatten)]
    pub summary: ConfigSummary,
    /// Indices for the tip position error.
    pub position: Indices,
    /// Indices for the tip orientation error.
    pub orientation: Indices,
}

/// Parameter names in design order: Δα_1..Δα_n, Δβ_1..Δβ_n.
pub fn parameter_names(tubes: usize) -> Vec<String> {
    (1..=tubes)
        .map(|i| format!("dalpha{i}"))
        .chain((1..=tubes).map(|i| format!("dbeta{i}")))
        .collect()
}

/// `count` random feasible configurations whose every perturbation by up
/// to ±`beta_range_mm` stays feasible (the constraints are linear in β, so
/// checking the corners of the perturbation box suffices).
pub fn configurations(
    robot: &Robot,
    count: usize,
    beta_range_mm: f64,
    seed: u64,
) -> Result<Vec<Joints>, StudyError> {
    let n = robot.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(count);
    let tries = 1000 * count.max(1);
    for _ in 0..tries {
        if out.len() == count {
            break;
        }
        let u: Vec<f64> = (0..2 * n).map(|_| rng.gen()).collect();
        let q = Joints::feasible_from_unit(robot, &u);
        let ok = (0..1u32 << n).all(|corner| {
            let mut p = q.clone();
            for i in 0..n {
                let s = if corner >> i & 1 == 1 { 1.0 } else { -1.0 };
                p.beta_m[i] += s * beta_range_mm * 1e-3;
            }
            robot.check_joints(&p).is_ok()
        });
        if ok {
            out.push(q);
        }
    }
    if out.len() < count {
        return Err(StudyError::NoConfigs {
            wanted: count,
            found: out.len(),
            tries,
        });
    }
    Ok(out)
}

/// The study's model solver: the model's defaults but for Newton's
/// tolerance on the shooting residual, 1e-8 /m. The outputs are tip errors
/// computed to the model's integration tolerance (1e-4 mm); a residual of
/// 1e-8 /m moves a tip by at most about 1e-7 mm on the paper robot (8.5e-8
/// mm the worst of 300 random cold solves against a 1e-13 /m solver), a
/// thousandth of that, where the model's default of 1e-10 /m costs a
/// second Newton step in most of the study's warm solves.
pub fn solver() -> FkSolver {
    FkSolver {
        tolerance_per_m: 1e-8,
        ..FkSolver::default()
    }
}

/// Runs the study. `progress` is told how many model solves are done
/// (called from worker threads).
pub fn run(
    robot: &Robot,
    s: &StudySettings,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<ConfigResult>, StudyError> {
    let bad_range = |r: f64| r.is_nan() || r < 0.0;
    if s.configs == 0 || bad_range(s.alpha_range_deg) || bad_range(s.beta_range_mm) {
        return Err(StudyError::Setting(
            "need ≥ 1 configuration and non-negative ranges".into(),
        ));
    }
    let n = robot.len();
    let d = 2 * n;
    let solver = solver();
    let configs = configurations(robot, s.configs, s.beta_range_mm, s.seed)?;
    let done = AtomicUsize::new(0);
    let mut results = Vec::with_capacity(configs.len());
    for (c, q) in configs.iter().enumerate() {
        let nominal = solver.solve(robot, q).map_err(|e| StudyError::Model {
            config: c + 1,
            source: e,
        })?;
        let design = s.design(c, d)?;
        let points = design.points();
        // Every perturbed solve starts from the nominal solution's
        // linearization (not from a neighbour), so the result cannot depend
        // on the thread count; the first-order start takes 1.8 Newton
        // iterations where the nominal's own u_z(0) takes 2.3. The start
        // is only that: where the linearization fails (a singular shooting
        // Jacobian), the nominal's u_z(0).
        let warm = solver.linearize(robot, q, &nominal).ok();
        let outputs: Vec<Result<(f64, f64), ModelError>> = points
            .par_iter()
            .map(|u| {
                let p = s.perturbed(q, u);
                let start = warm
                    .as_ref()
                    .map_or_else(|| nominal.uz0_per_m.clone(), |w| w.uz0_guess(&p));
                let sol = match solver.solve_from(robot, &p, Some(&start)) {
                    Ok(x) => x,
                    Err(_) => solver.solve(robot, &p)?,
                };
                let k = done.fetch_add(1, Ordering::Relaxed) + 1;
                if k.is_multiple_of(4096) {
                    progress(k);
                }
                let (t, ts) = (nominal.tangent(), sol.tangent());
                let angle = t.cross(&ts).norm().atan2(t.dot(&ts));
                Ok(((sol.tip_m - nominal.tip_m).norm() * 1e3, angle.to_degrees()))
            })
            .collect();
        let mut pos = Vec::with_capacity(points.len());
        let mut ori = Vec::with_capacity(points.len());
        for o in outputs {
            let (a, b) = o.map_err(|e| StudyError::Model {
                config: c + 1,
                source: e,
            })?;
            pos.push(a);
            ori.push(b);
        }
        let seed = s.seed.wrapping_add(1000 + c as u64);
        let tip = nominal.tip_m * 1e3;
        results.push(ConfigResult {
            summary: ConfigSummary {
                config: c + 1,
                alpha_deg: q.alpha_rad.iter().map(|a| a.to_degrees()).collect(),
                beta_mm: q.beta_m.iter().map(|b| b * 1e3).collect(),
                tip_mm: [tip.x, tip.y, tip.z],
                mean_position_error_mm: pos.iter().sum::<f64>() / pos.len() as f64,
                mean_orientation_error_deg: ori.iter().sum::<f64>() / ori.len() as f64,
            },
            position: indices(&design, &pos, s.resamples, seed)?,
            orientation: indices(&design, &ori, s.resamples, seed + 1)?,
        });
    }
    progress(done.load(Ordering::Relaxed));
    Ok(results)
}
