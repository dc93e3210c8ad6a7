//! The linearization a warm start is predicted from: its derivative is the
//! derivative of the solved u_z(0) with the joints (the implicit-function
//! theorem at a solution, checked against finite differences of solutions),
//! so the predicted start is wrong only to second order in the joint change;
//! and the secant start along a straight joint path ([`Continuation`]).

mod common;

use common::random_config;
use ctcr_model::{Continuation, FkSolution, FkSolver, Joints, Linearization, ModelError, Robot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The solved u_z(0) at `q`, Newton started from `guess`.
fn solved(solver: &FkSolver, robot: &Robot, q: &Joints, guess: &[f64]) -> Option<Vec<f64>> {
    solver
        .solve_from(robot, q, Some(guess))
        .ok()
        .map(|s| s.uz0_per_m)
}

/// `q` with joint coordinate `k` (α_1..α_n, then β_1..β_n) moved by `d`.
fn moved(q: &Joints, k: usize, d: f64) -> Joints {
    let n = q.alpha_rad.len();
    let mut p = q.clone();
    if k < n {
        p.alpha_rad[k] += d;
    } else {
        p.beta_m[k - n] += d;
    }
    p
}

/// One configuration of the paper robot with curved tubes side by side,
/// for the tests that need just one.
fn paper_config(robot: &Robot) -> Joints {
    Joints::feasible_from_unit(robot, &[0.3, 0.6, 0.2, 0.5, 0.7, 0.4])
}

/// A solver whose integration error (1e-9 mm at the tip) is far below the
/// errors the order tests compare: with the default 1e-4 mm, a solution
/// moves by up to about 1e-7 /m where a step count changes with β, a floor
/// that a second-order error at a sixteenth of a degree reaches.
fn fine() -> FkSolver {
    FkSolver {
        tolerance_mm: 1e-9,
        ..FkSolver::default()
    }
}

/// `count` random configurations of `robot` (seeded), each with its
/// solution and the solution's linearization.
fn linearized(
    solver: &FkSolver,
    robot: &Robot,
    seed: u64,
    count: usize,
) -> Vec<(Joints, FkSolution, Linearization)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let q = random_config(robot, &mut rng);
            let nominal = solver.solve(robot, &q).unwrap();
            let warm = solver.linearize(robot, &q, &nominal).unwrap();
            (q, nominal, warm)
        })
        .collect()
}

/// The factor by which an error falls per halving of a change, as the
/// change goes to zero: the last ratio of `errors` (at changes halved from
/// one to the next) whose errors are both above 1e-8 /m, a hundred times
/// the solves' own precision (their residual of 1e-10 /m).
/// `None` when no two are (both starts exact: no curved tubes overlap, so
/// u_z ≡ 0).
fn rate_per_halving(errors: &[f64]) -> Option<f64> {
    errors
        .windows(2)
        .rfind(|w| w[1] > 1e-8)
        .map(|w| w[1] / w[0])
}

/// The order checks of a test over its configurations: that the errors of
/// a start taken as is fall in proportion to the change and those of a
/// predicted start with its square, at changes halved from one to the
/// next, and in how many configurations the second could be judged (above
/// the solves' precision).
#[derive(Default)]
struct Orders {
    judged: usize,
}

impl Orders {
    fn check(&mut self, first: (&str, &[f64]), second: (&str, &[f64])) {
        for ((name, errors), range) in [(first, 0.45..0.55), (second, 0.22..0.28)] {
            if let Some(rate) = rate_per_halving(errors) {
                assert!(
                    range.contains(&rate),
                    "{name}: error ×{rate} per halving, {errors:?}"
                );
            }
        }
        self.judged += usize::from(rate_per_halving(second.1).is_some());
    }

    /// At least half of 10 configurations have curved tubes side by side.
    fn assert_judged_in_half_of_ten(&self) {
        assert!(
            self.judged >= 5,
            "{} configurations with a curved overlap",
            self.judged
        );
    }
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

#[test]
fn the_derivative_is_that_of_the_solved_base_torsion() {
    let (robot, solver) = (Robot::paper(), fine());
    let n = robot.len();
    let mut compared = 0;
    for (q, nominal, warm) in linearized(&solver, &robot, 11, 10) {
        let derivative = warm.derivative();
        assert_eq!(derivative.len(), n);
        for k in 0..2 * n {
            // Central differences of whole solves, with steps far larger
            // than the linearization's own (1e-3 rad, 0.1 mm): an
            // independent estimate, good to O(h²).
            let h = if k < n { 1e-3 } else { 1e-4 };
            let (Some(up), Some(down)) = (
                solved(&solver, &robot, &moved(&q, k, h), &nominal.uz0_per_m),
                solved(&solver, &robot, &moved(&q, k, -h), &nominal.uz0_per_m),
            ) else {
                continue;
            };
            let column: Vec<f64> = (0..n).map(|i| derivative[i][k]).collect();
            let by_solves: Vec<f64> = (0..n).map(|i| (up[i] - down[i]) / (2.0 * h)).collect();
            let scale = by_solves.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = max_abs_diff(&column, &by_solves);
            assert!(
                err <= 1e-4 * scale + 1e-6,
                "joint {k}: derivative {column:?} against {by_solves:?} from solves"
            );
            compared += 1;
        }
    }
    // Every coordinate of every configuration: the random configurations
    // keep their tubes away from the translation limits.
    assert_eq!(compared, 10 * 2 * n);
}

#[test]
fn a_predicted_start_is_wrong_to_second_order_and_saves_newton_iterations() {
    let (robot, solver) = (Robot::paper(), fine());
    let n = robot.len();
    let mut directions = ChaCha8Rng::seed_from_u64(112);
    // Newton iterations from the nominal and the predicted start.
    let mut iterations = Vec::new();
    let mut orders = Orders::default();
    for (q, nominal, warm) in linearized(&solver, &robot, 12, 10) {
        // A change of up to 4° and 2 mm per joint saves iterations. Its
        // rotations, halved again and again, show the orders: the
        // predicted start's error falls with the square of the change (×¼
        // per halving), the nominal start's only in proportion (×½), once
        // the change is small next to the configuration's own nonlinearity
        // (near a snap that takes small changes indeed). Rotations only,
        // because translations move the tubes' curve starts and ends:
        // u_z(0) is smooth in β only between the values where one of them
        // passes another's, and a random configuration may have such a kink
        // within a fraction of a millimetre.
        let direction: Vec<f64> = (0..2 * n)
            .map(|k| {
                let size = if k < n { 4f64.to_radians() } else { 2e-3 };
                size * directions.gen_range(-1.0..1.0)
            })
            .collect();
        let solve_both = |change: &[f64], scale: f64| {
            let mut p = q.clone();
            for (k, d) in change.iter().enumerate() {
                p = moved(&p, k, scale * d);
            }
            let truth = solver
                .solve_from(&robot, &p, Some(&nominal.uz0_per_m))
                .unwrap();
            let guess = warm.uz0_guess(&p);
            let predicted = solver.solve_from(&robot, &p, Some(&guess)).unwrap();
            assert!((predicted.tip_m - truth.tip_m).norm() < 1e-12);
            (truth, predicted, guess)
        };
        let (truth, predicted, _) = solve_both(&direction, 1.0);
        iterations.push((truth.iterations, predicted.iterations));
        let rotations_only: Vec<f64> = (0..2 * n)
            .map(|k| if k < n { direction[k] } else { 0.0 })
            .collect();
        let (mut nominal_errors, mut predicted_errors) = (Vec::new(), Vec::new());
        for halvings in 2..10 {
            let (truth, _, guess) = solve_both(&rotations_only, 0.5f64.powi(halvings));
            nominal_errors.push(max_abs_diff(&nominal.uz0_per_m, &truth.uz0_per_m));
            predicted_errors.push(max_abs_diff(&guess, &truth.uz0_per_m));
        }
        orders.check(
            ("nominal start", &nominal_errors),
            ("predicted start", &predicted_errors),
        );
    }
    orders.assert_judged_in_half_of_ten();
    // Away from a snap (where the nominal start converges within 3
    // iterations) the predicted start never takes more, and in all it
    // takes fewer. Near one, a change of 4° is outside the linearization's
    // reach and either start may take many: in the Fig. 3 study's 160,000
    // solves of 20 configurations the two take 2.3 and 1.8 on average, up
    // to 38 and 36 (`examples/iterations.rs` of the sensitivity crate).
    let regular: Vec<_> = iterations.iter().filter(|(n, _)| *n <= 3).collect();
    assert!(regular.len() >= 8, "{iterations:?}");
    assert!(
        regular.iter().all(|(n, p)| p <= n),
        "iterations (from nominal, from predicted): {iterations:?}"
    );
    let total = |pick: fn(&(usize, usize)) -> usize| regular.iter().map(|c| pick(c)).sum::<usize>();
    assert!(
        total(|c| c.1) < total(|c| c.0),
        "iterations (from nominal, from predicted): {iterations:?}"
    );
}

/// Checks column `k` of `warm` (the linearization of `nominal` at `q`)
/// against a one-sided difference of whole solves, forward (`sign` = 1) or
/// backward (−1). Both are one-sided, so good to O(h) only: 2e-5 m here
/// and 1e-5 m in the linearization, against the few centimetres over which
/// the torsion changes, leave about 1e-3. (With `fine`, the solves carry no
/// step-count jumps at that scale.)
fn assert_one_sided(
    solver: &FkSolver,
    robot: &Robot,
    (q, nominal, warm): (&Joints, &FkSolution, &Linearization),
    k: usize,
    sign: f64,
) {
    let h = 2e-5;
    let other = solved(solver, robot, &moved(q, k, sign * h), &nominal.uz0_per_m).unwrap();
    for i in 0..robot.len() {
        let by_solves = sign * (other[i] - nominal.uz0_per_m[i]) / h;
        let d = warm.derivative()[i][k];
        assert!(
            (d - by_solves).abs() <= 2e-3 * by_solves.abs().max(d.abs()) + 1e-6,
            "joint {k}, tube {}: {d} against {by_solves} from solves",
            i + 1
        );
    }
}

#[test]
fn at_a_joint_limit_the_difference_is_taken_on_the_feasible_side() {
    let (robot, solver) = (Robot::paper(), fine());
    let n = robot.len();
    // Tube 3's proximal end on the base plate (β_3 = 0): a step out is
    // refused by the joint limits, so its column is a backward difference.
    let mut q = paper_config(&robot);
    let shift = -q.beta_m[n - 1];
    for b in &mut q.beta_m {
        *b += shift;
    }
    assert!(robot.check_joints(&moved(&q, 2 * n - 1, 1e-6)).is_err());
    let nominal = solver.solve(&robot, &q).unwrap();
    let warm = solver.linearize(&robot, &q, &nominal).unwrap();
    assert_one_sided(&solver, &robot, (&q, &nominal, &warm), 2 * n - 1, -1.0);
}

#[test]
fn where_tubes_are_flush_the_columns_are_one_sided_or_zero() {
    // All three proximal ends together (β_1 = β_2 = β_3, legal: flush
    // tubes): tube 1 may only move back, tube 3 only forward, tube 2 not at
    // all (β_1 ≤ β_2 ≤ β_3). On the paper robot flush tubes have no two
    // curved sections side by side, so no torsion and nothing to
    // differentiate; here the straight sections are made nearly equal
    // (tube i curved from 439, 430 and 445 mm of its own length), so that
    // the three curved sections overlap.
    let mut robot = Robot::paper();
    for (tube, straight_mm) in robot.tubes.iter_mut().zip([439.0, 430.0, 445.0]) {
        tube.straight_m = straight_mm * 1e-3;
    }
    let solver = fine();
    let n = robot.len();
    let q = Joints {
        alpha_rad: [20.0f64, -70.0, 110.0].map(f64::to_radians).to_vec(),
        beta_m: vec![-0.3; n],
    };
    robot.check_joints(&q).unwrap();
    for (k, d) in [(n, 1e-6), (n + 1, 1e-6), (n + 1, -1e-6), (2 * n - 1, -1e-6)] {
        assert!(
            robot.check_joints(&moved(&q, k, d)).is_err(),
            "joint {k} by {d}"
        );
    }
    let nominal = solver.solve(&robot, &q).unwrap();
    let warm = solver.linearize(&robot, &q, &nominal).unwrap();
    let case = (&q, &nominal, &warm);
    let column_scale = |k: usize| {
        warm.derivative()
            .iter()
            .fold(0.0f64, |m, row| m.max(row[k].abs()))
    };
    // Both columns carry the torsion's dependence on the translations
    // (1/m², u_z of order 1/m changing over millimetres).
    assert!(
        column_scale(n) > 1.0 && column_scale(2 * n - 1) > 1.0,
        "{:?}",
        warm.derivative()
    );
    assert_one_sided(&solver, &robot, case, n, -1.0);
    assert_one_sided(&solver, &robot, case, 2 * n - 1, 1.0);
    assert!(
        warm.derivative().iter().all(|row| row[n + 1] == 0.0),
        "tube 2 cannot move: no column, {:?}",
        warm.derivative()
    );
    // The prediction still serves as a start.
    let mut near = moved(&q, 0, 2f64.to_radians());
    near = moved(&near, n, -1e-3);
    let s = solver
        .solve_from(&robot, &near, Some(&warm.uz0_guess(&near)))
        .unwrap();
    assert!(s.residual_per_m <= solver.tolerance_per_m);
}

#[test]
fn rotations_enter_relative_to_tube_1_the_short_way_round() {
    let (robot, solver) = (Robot::paper(), FkSolver::default());
    let n = robot.len();
    let q = paper_config(&robot);
    let nominal = solver.solve(&robot, &q).unwrap();
    let warm = solver.linearize(&robot, &q, &nominal).unwrap();
    // Turning the whole robot turns only its backbone: the rotation
    // columns sum to zero (to the differences' rounding).
    for (i, row) in warm.derivative().iter().enumerate() {
        let sum: f64 = row[..n].iter().sum();
        let scale = row[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(sum.abs() <= 1e-6 * scale + 1e-9, "tube {}: {row:?}", i + 1);
    }
    let tau = std::f64::consts::TAU;
    let one_degree = moved(&q, 1, 1f64.to_radians());
    let expected = warm.uz0_guess(&one_degree);
    assert_ne!(expected, nominal.uz0_per_m);
    // The same configuration written with whole turns added, and the whole
    // robot turned by half a revolution with tube 2 one degree further:
    // the same relative rotations, the same prediction.
    let mut turns = one_degree.clone();
    turns.alpha_rad[0] += tau;
    turns.alpha_rad[2] -= 2.0 * tau;
    let mut half = q.clone();
    for (k, a) in half.alpha_rad.iter_mut().enumerate() {
        *a += 179.5f64.to_radians() + if k == 1 { 1f64.to_radians() } else { 0.0 };
    }
    for other in [turns, half] {
        let guess = warm.uz0_guess(&other);
        assert!(
            max_abs_diff(&guess, &expected) <= 1e-9,
            "{guess:?} against {expected:?}"
        );
    }
}

#[test]
fn a_solution_of_another_robot_is_refused_and_another_size_gets_the_solved_start() {
    let (robot, solver) = (Robot::paper(), FkSolver::default());
    let q = paper_config(&robot);
    let nominal = solver.solve(&robot, &q).unwrap();
    let mut two_tubes = nominal.clone();
    two_tubes.uz0_per_m.truncate(2);
    assert!(matches!(
        solver.linearize(&robot, &q, &two_tubes),
        Err(ModelError::SolutionMismatch {
            solution_tubes: 2,
            robot_tubes: 3
        })
    ));
    let warm = solver.linearize(&robot, &q, &nominal).unwrap();
    let other = Joints {
        alpha_rad: vec![0.0; 2],
        beta_m: vec![-0.1; 2],
    };
    assert_eq!(warm.uz0_guess(&other), nominal.uz0_per_m);
    // The same configuration predicts its own solution.
    assert_eq!(warm.uz0_guess(&q), nominal.uz0_per_m);
}

/// Solves `q` from `path`'s start and records it; returns its u_z(0).
fn solve_along(solver: &FkSolver, robot: &Robot, path: &mut Continuation, q: &Joints) -> Vec<f64> {
    let s = solver
        .solve_from(robot, q, path.start(q).as_deref())
        .unwrap();
    path.push(q.clone(), s.uz0_per_m.clone());
    s.uz0_per_m
}

#[test]
fn on_a_straight_joint_path_the_secant_start_is_wrong_to_second_order() {
    let (robot, solver) = (Robot::paper(), fine());
    let n = robot.len();
    let mut orders = Orders::default();
    for (q, _, _) in linearized(&solver, &robot, 13, 10) {
        // A sweep of tube 1 together with a slower, opposite one of tube 2:
        // one straight line in joint space. (No translation: it would move
        // the tubes' curve starts and ends, where u_z(0) has kinks; see the
        // predicted-start test.)
        let direction: Vec<f64> = (0..2 * n)
            .map(|k| match k {
                0 => 0.25f64.to_radians(),
                1 => -0.1f64.to_radians(),
                _ => 0.0,
            })
            .collect();
        let along = |t: f64| {
            let mut p = q.clone();
            for (k, d) in direction.iter().enumerate() {
                p = moved(&p, k, t * d);
            }
            p
        };
        let (mut last_errors, mut secant_errors) = (Vec::new(), Vec::new());
        for halvings in 0..8 {
            let step = 0.5f64.powi(halvings);
            let mut path = Continuation::default();
            assert!(path.start(&q).is_none(), "no start before a solve");
            let u0 = solve_along(&solver, &robot, &mut path, &along(0.0));
            assert_eq!(
                path.start(&along(step)),
                Some(u0.clone()),
                "one solve: its own start"
            );
            let u1 = solve_along(&solver, &robot, &mut path, &along(step));
            let next = along(2.0 * step);
            let secant = path.start(&next).unwrap();
            let truth = solver
                .solve_from(&robot, &next, Some(&u1))
                .unwrap()
                .uz0_per_m;
            last_errors.push(max_abs_diff(&u1, &truth));
            secant_errors.push(max_abs_diff(&secant, &truth));
        }
        orders.check(
            ("last solution as the start", &last_errors),
            ("secant start", &secant_errors),
        );
    }
    orders.assert_judged_in_half_of_ten();
}

#[test]
fn off_the_last_steps_line_or_far_beyond_it_the_start_is_the_last_solution() {
    let (robot, solver) = (Robot::paper(), FkSolver::default());
    let q = paper_config(&robot);
    let mut path = Continuation::default();
    solve_along(&solver, &robot, &mut path, &q);
    let step = moved(&q, 0, 0.01);
    let last = solve_along(&solver, &robot, &mut path, &step);
    // A turn (tube 2 moves instead), a step off the line by a millionth of
    // its length, a reversal and a jump of 5 steps.
    for next in [
        moved(&step, 1, 0.01),
        moved(&moved(&step, 0, 0.01), 1, 1e-8),
        moved(&step, 0, -0.01),
        moved(&step, 0, 0.05),
    ] {
        assert_eq!(path.start(&next), Some(last.clone()));
    }
    // Straight on, or off the line by rounding only, the start is the
    // secant's, not the last solution.
    for next in [
        moved(&step, 0, 0.01),
        moved(&moved(&step, 0, 0.01), 1, 1e-14),
    ] {
        assert_ne!(path.start(&next), Some(last.clone()));
    }
    assert_eq!(path.last(), Some((&step, &last[..])));
}

#[test]
fn along_full_turns_the_path_solves_wherever_the_last_solution_alone_does() {
    // Tube 2 turned through a whole revolution in 2° steps on random
    // configurations, sweeps that pass close to snaps: the path's solves
    // agree with those from the last solution (the start before the
    // secant) and take fewer iterations.
    let (robot, solver) = (Robot::paper(), FkSolver::default());
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let (mut solves, mut iterations_secant, mut iterations_last) = (0, 0, 0);
    for _ in 0..20 {
        let q0 = random_config(&robot, &mut rng);
        let mut path = Continuation::default();
        let mut last: Option<Vec<f64>> = None;
        for step in 0..=180 {
            let q = moved(&q0, 1, f64::from(step) * 2f64.to_radians());
            let Ok(alone) = solver.solve_from(&robot, &q, last.as_deref()) else {
                // The old start fails too: the sweep ends here for both.
                break;
            };
            last = Some(alone.uz0_per_m.clone());
            let along = path
                .solve(&solver, &robot, &q)
                .unwrap_or_else(|e| panic!("step {step}: {e}"));
            assert!((along.tip_m - alone.tip_m).norm() < 1e-9, "step {step}");
            solves += 1;
            iterations_secant += along.iterations;
            iterations_last += alone.iterations;
        }
    }
    assert!(solves > 1000, "{solves} solves");
    assert!(
        iterations_secant < iterations_last,
        "{iterations_secant} iterations along the path, {iterations_last} from the last solution"
    );
}

#[test]
fn where_the_secant_start_fails_the_path_solves_from_the_last_solution() {
    // Near a snap the secant can lead Newton astray (rare: one 2° step in
    // 7,000 of a reviewer's sweeps, 40 iterations without converging).
    // Made certain here: a history whose earlier solve is far off makes
    // the secant start wild, and a solver allowed 4 iterations cannot
    // come back from it, while the last solution, 1° away, takes 2.
    let robot = Robot::paper();
    let solver = FkSolver {
        max_iterations: 4,
        ..FkSolver::default()
    };
    let q0 = paper_config(&robot);
    let q1 = moved(&q0, 1, 1f64.to_radians());
    let q2 = moved(&q1, 1, 1f64.to_radians());
    let u1 = solver.solve(&robot, &q1).unwrap().uz0_per_m;
    let mut path = Continuation::default();
    path.push(q0, u1.iter().map(|u| u - 1e4).collect());
    path.push(q1, u1.clone());
    let wild = path.start(&q2).unwrap();
    assert!(
        solver.solve_from(&robot, &q2, Some(&wild)).is_err(),
        "the secant start {wild:?} should fail"
    );
    let from_last = solver.solve_from(&robot, &q2, Some(&u1)).unwrap();
    let along = path.solve(&solver, &robot, &q2).unwrap();
    assert_eq!(along.uz0_per_m, from_last.uz0_per_m);
    assert_eq!(path.last(), Some((&q2, &along.uz0_per_m[..])));
}

/// The tip-only solve along a path is the full solve's: whole-robot turns
/// (which leave the torsion as it was and converge at their start, after
/// which `solve_tip` integrates the next start in full first), then
/// translations (the first of which is such a start that is not converged
/// after all), sweeps of one tube, a reversal and a rest, on several
/// configurations. Tips within 1e-12 m, and the paths record the same
/// solutions.
#[test]
fn the_tip_only_solve_along_a_path_is_the_full_solve() {
    let (robot, solver) = (Robot::paper(), FkSolver::default());
    let n = robot.len();
    let (mut at_start, mut failed) = (0, 0);
    for (q, _, _) in linearized(&solver, &robot, 17, 6) {
        let (mut tips, mut full) = (Continuation::default(), Continuation::default());
        let mut p = q.clone();
        // (joint, step): rotations in rad, translations in m.
        let mut moves: Vec<(Vec<usize>, f64)> = Vec::new();
        moves.extend((0..4).map(|_| ((0..n).collect(), 0.4f64.to_radians())));
        moves.extend((0..3).map(|_| ((n..2 * n).collect(), -0.2e-3)));
        moves.extend((0..4).map(|_| (vec![0], 0.3f64.to_radians())));
        moves.extend((0..2).map(|_| (vec![1], -0.3f64.to_radians())));
        moves.push((vec![], 0.0));
        moves.extend((0..3).map(|_| ((0..n).collect(), -0.4f64.to_radians())));
        for (joints, step) in moves {
            for &k in &joints {
                p = moved(&p, k, step);
            }
            let (tip, s) = match (
                tips.solve_tip(&solver, &robot, &p),
                full.solve(&solver, &robot, &p),
            ) {
                (Ok(tip), Ok(s)) => (tip, s),
                (Err(_), Err(_)) => {
                    failed += 1;
                    continue;
                }
                (a, b) => panic!("tip only {a:?}, full {:?}", b.map(|s| s.tip_m)),
            };
            at_start += usize::from(s.iterations == 0);
            assert!(
                (tip - s.tip_m).norm() < 1e-12,
                "{:e}",
                (tip - s.tip_m).norm()
            );
            let (a, b) = (tips.last().unwrap().1, full.last().unwrap().1);
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() < 1e-9, "{x} vs {y}");
            }
        }
    }
    // Solves that converged at their start, the case solve_tip treats apart,
    // and few that failed both ways.
    assert!(at_start > 20, "{at_start}");
    assert!(failed < 10, "{failed}");
}
