//! Step-halving study: max tip change when halving the RK4 step (dev aid).
use ctcr_model::{FkSolver, Joints, Robot};
use rand::{Rng, SeedableRng};
fn main() {
    let robot = Robot::paper();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let qs: Vec<Joints> = (0..200)
        .map(|_| {
            Joints::feasible_from_unit(&robot, &(0..6).map(|_| rng.gen()).collect::<Vec<f64>>())
        })
        .collect();
    for h in [1e-3, 2e-3, 3e-3, 4e-3, 5e-3] {
        let a = FkSolver {
            max_step_m: h,
            ..FkSolver::default()
        };
        let b = FkSolver {
            max_step_m: h / 2.0,
            ..FkSolver::default()
        };
        let worst = qs
            .iter()
            .map(|q| (a.solve(&robot, q).unwrap().tip_m - b.solve(&robot, q).unwrap().tip_m).norm())
            .fold(0.0, f64::max);
        let it: f64 = qs
            .iter()
            .map(|q| a.solve(&robot, q).unwrap().iterations as f64)
            .sum::<f64>()
            / qs.len() as f64;
        println!(
            "h = {} mm: worst halving change {:.3e} m, mean Newton iterations {it:.2}",
            h * 1e3,
            worst
        );
    }
}
