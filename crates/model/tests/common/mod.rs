//! What the model tests and the step-study example share: random
//! configurations and the robots and reference solution the step rule is
//! judged on.

// Each test file is its own crate and uses only some of these.
#![allow(dead_code)]

use ctcr_model::{FkSolver, Joints, Robot};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A random feasible configuration (see `Joints::feasible_from_unit`).
pub fn random_config(robot: &Robot, rng: &mut ChaCha8Rng) -> Joints {
    let u: Vec<f64> = (0..2 * robot.len()).map(|_| rng.gen()).collect();
    Joints::feasible_from_unit(robot, &u)
}

/// The robots the step rule is judged on, by name: the paper robot and one
/// with three times its precurvatures (larger bending, torsional and twist
/// rates).
pub fn step_study_robots() -> [(&'static str, Robot); 2] {
    let paper = Robot::paper();
    let mut curly = paper.clone();
    for t in &mut curly.tubes {
        t.kappa_per_m *= 3.0;
    }
    [("paper", paper), ("3x curvature", curly)]
}

/// The 0.25 mm-step solution tip errors are measured against.
pub fn fine_solver() -> FkSolver {
    FkSolver {
        tolerance_mm: 1e-12,
        max_step_m: 0.25e-3,
        ..FkSolver::default()
    }
}
