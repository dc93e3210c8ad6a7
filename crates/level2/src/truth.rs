//! A "true" robot for simulation: the nominal one with seeded manufacturing
//! and assembly errors, and tracked tip positions recorded from it.

use ctcr_model::{Joints, Robot};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::poses::Pose;
use crate::Level2Error;

/// Half-widths of the uniform errors of a true robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// Relative precurvature error (0.05: κ ± 5 %).
    pub kappa_rel: f64,
    /// Relative Young's modulus error (0.10: E ± 10 %).
    pub youngs_rel: f64,
    /// Translational joint offset (mm).
    pub beta_offset_mm: f64,
    /// Straight-length error (mm); at the tip it acts as an offset.
    pub straight_mm: f64,
    /// Curved-length error (mm).
    pub curved_mm: f64,
}

impl Default for Perturbation {
    /// κ ± 5 %, E ± 10 %, β offsets ± 2 mm, (straight) lengths ± 1 mm;
    /// curved lengths exact.
    fn default() -> Self {
        Self {
            kappa_rel: 0.05,
            youngs_rel: 0.10,
            beta_offset_mm: 2.0,
            straight_mm: 1.0,
            curved_mm: 0.0,
        }
    }
}

/// Draws a true robot: every tube's κ, E, offset and lengths moved by an
/// independent uniform error within `p`, seeded.
pub fn perturbed_robot(nominal: &Robot, p: &Perturbation, seed: u64) -> Robot {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = |half: f64| half * (2.0 * rng.gen::<f64>() - 1.0);
    let mut r = nominal.clone();
    r.name = format!("{}-true-seed{seed}", nominal.name);
    for t in &mut r.tubes {
        t.kappa_per_m *= 1.0 + u(p.kappa_rel);
        t.youngs_pa *= 1.0 + u(p.youngs_rel);
        t.beta_offset_m += u(p.beta_offset_mm) * 1e-3;
        t.straight_m += u(p.straight_mm) * 1e-3;
        t.curved_m += u(p.curved_mm) * 1e-3;
    }
    r
}

/// The offsets (mm) a model with the nominal straight lengths must carry to
/// put each tube's curve and end where the true robot has them: the true
/// offset minus the straight-length error. This is what identification of
/// `beta_offset_mm` on the nominal geometry recovers.
pub fn effective_offsets_mm(nominal: &Robot, truth: &Robot) -> Vec<f64> {
    nominal
        .tubes
        .iter()
        .zip(&truth.tubes)
        .map(|(n, t)| (t.beta_offset_m - (t.straight_m - n.straight_m)) * 1e3)
        .collect()
}

/// Records the tip of the true robot at each configuration (joint
/// readings), with independent Gaussian tracker noise of `noise_mm` per
/// axis (seeded). A configuration where the model does not converge is an
/// error.
pub fn simulate_poses(
    truth: &Robot,
    configs: &[Joints],
    noise_mm: f64,
    seed: u64,
) -> Result<Vec<Pose>, Level2Error> {
    if !(noise_mm >= 0.0 && noise_mm.is_finite()) {
        return Err(Level2Error::Settings(format!(
            "tracker noise must be a finite number ≥ 0 mm, not {noise_mm}"
        )));
    }
    let solver = crate::model_solver();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, noise_mm.max(f64::MIN_POSITIVE)).expect("σ > 0");
    let mut out = Vec::with_capacity(configs.len());
    for q in configs {
        let s = solver.solve(truth, q)?;
        let mut noise = || {
            if noise_mm > 0.0 {
                normal.sample(&mut rng)
            } else {
                0.0
            }
        };
        let tip = s.tip_m * 1e3 + Vector3::new(noise(), noise(), noise());
        out.push(Pose {
            alpha_deg: q.alpha_rad.iter().map(|a| a.to_degrees()).collect(),
            beta_mm: q.beta_m.iter().map(|b| b * 1e3).collect(),
            tip_mm: tip,
            quat: None,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturbation_stays_within_its_ranges_and_is_seeded() {
        let n = Robot::paper();
        let p = Perturbation::default();
        let a = perturbed_robot(&n, &p, 7);
        assert_eq!(a, perturbed_robot(&n, &p, 7));
        assert_ne!(a, perturbed_robot(&n, &p, 8));
        for (t, o) in a.tubes.iter().zip(&n.tubes) {
            assert!((t.kappa_per_m / o.kappa_per_m - 1.0).abs() <= 0.05);
            assert!((t.youngs_pa / o.youngs_pa - 1.0).abs() <= 0.10);
            assert!(t.beta_offset_m.abs() <= 2e-3);
            assert!((t.straight_m - o.straight_m).abs() <= 1e-3);
            assert_eq!(t.curved_m, o.curved_m);
        }
        assert!(a.validate().is_ok());
    }
}
