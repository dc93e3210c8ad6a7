//! Step study: the worst tip integration error against a 0.25 mm-step
//! solution, per tip tolerance, over 200 random configurations of the paper
//! robot and of one with three times its precurvatures (dev aid; the
//! figures calibrate the step rule's error constant). Both start from the
//! reference's u_z(0), so they compare the same solution branch.
//!
//! `cargo run --release -p ctcr-model --example stepstudy`
#[path = "../tests/common/mod.rs"]
mod common;
use ctcr_model::{FkSolver, Joints};
use rand::SeedableRng;
fn main() {
    let reference = common::fine_solver();
    for (name, robot) in &common::step_study_robots() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let qs: Vec<Joints> = (0..200)
            .map(|_| common::random_config(robot, &mut rng))
            .collect();
        let truth: Vec<_> = qs.iter().map(|q| reference.solve(robot, q).ok()).collect();
        for tol_mm in [1e-2, 1e-3, 1e-4, 1e-5, 1e-6] {
            let solver = FkSolver {
                tolerance_mm: tol_mm,
                ..FkSolver::default()
            };
            let (mut worst, mut compared, mut iterations) = (0.0f64, 0, 0.0);
            for (q, t) in qs.iter().zip(&truth) {
                // From the reference's u_z(0): a multistable robot may
                // otherwise settle on another branch, which is no
                // integration error.
                let Some(t) = t else { continue };
                let Ok(s) = solver.solve_from(robot, q, Some(&t.uz0_per_m)) else {
                    continue;
                };
                worst = worst.max((s.tip_m - t.tip_m).norm() * 1e3);
                iterations += s.iterations as f64;
                compared += 1;
            }
            println!(
                "{name}: tolerance {tol_mm:e} mm: worst tip error {worst:.3e} mm ({:.3} of the tolerance) over {compared}, mean Newton iterations {:.2}",
                worst / tol_mm,
                iterations / compared.max(1) as f64
            );
        }
    }
}
