//! Damped Newton on the shooting residual u_iz(end_i), with continuation
//! from the aligned configuration when a cold start fails.

use super::segments::{Setup, StepRule};
use super::{BackbonePoint, FkSolution, FkSolver, State};
use crate::robot::{Joints, Robot, MAX_TUBES};
use crate::ModelError;

/// Solves J Δ = b for n ≤ 4 by Gaussian elimination with partial pivoting.
pub(super) fn solve_small(
    j: &[[f64; MAX_TUBES]; MAX_TUBES],
    b: &[f64; MAX_TUBES],
    n: usize,
) -> Option<[f64; MAX_TUBES]> {
    let mut a = *j;
    let mut x = *b;
    for col in 0..n {
        let piv = (col..n).max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs()))?;
        if a[piv][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, piv);
        x.swap(col, piv);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            for c in col..n {
                a[row][c] -= f * a[col][c];
            }
            x[row] -= f * x[col];
        }
    }
    for col in (0..n).rev() {
        let mut v = x[col];
        for c in col + 1..n {
            v -= a[col][c] * x[c];
        }
        x[col] = v / a[col][col];
    }
    Some(x)
}

/// Where a Newton step from a residual of norm r is expected to leave one
/// above the tolerance even at a fast quadratic rate (r' ≈ κ r², κ at most
/// this, in metres), its trial point is shot with sensitivities at once:
/// it will need the Jacobian, and a full integration there would be wasted.
/// Only a cost heuristic: the residual at a trial point is the same from
/// either integration but for rounding (their step lengths are summed
/// differently), so the iterates are Newton's either way. On the paper
/// robot's Fig. 3 study κ = r₁/r₀² lies between 2.3e-3 m (1st percentile)
/// and 0.16 m (99th), median 0.04 m.
const NOT_YET_CONVERGED_M: f64 = 2e-3;

/// max |r_i| over the first n, NaN if any is NaN (`f64::max` alone would
/// pass over it, and a residual of NaNs would read as converged).
fn max_abs(r: &[f64; MAX_TUBES], n: usize) -> f64 {
    r[..n].iter().fold(0.0, |m: f64, v| {
        if m.is_nan() || v.is_nan() {
            f64::NAN
        } else {
            m.max(v.abs())
        }
    })
}

impl FkSolver {
    pub(super) fn step_rule(&self) -> Result<StepRule, ModelError> {
        let ok = |x: f64| x > 0.0 && !x.is_nan();
        if !(ok(self.max_step_m) && ok(self.tolerance_mm) && ok(self.tolerance_per_m)) {
            return Err(ModelError::Joints(
                "solver step, tip tolerance and residual tolerance must be positive".into(),
            ));
        }
        Ok(StepRule {
            max_step_m: self.max_step_m,
            tolerance_m: self.tolerance_mm * 1e-3,
        })
    }

    /// Forward kinematics from a cold start: Newton from u_z(0) = 0, and if
    /// that fails (near a bifurcation, Newton can stall), continuation from
    /// the aligned configuration (where u_z ≡ 0 is exact) by rotating the
    /// tubes' relative angles to their targets, first the short way round,
    /// then the long way (which reaches the other solution branch).
    pub fn solve(&self, robot: &Robot, q: &Joints) -> Result<FkSolution, ModelError> {
        let first = self.solve_from(robot, q, None);
        match first {
            Err(ModelError::NotConverged { .. }) | Err(ModelError::Singular) => {
                let short = self.solve_by_homotopy(robot, q, false);
                if short.is_ok() {
                    return short;
                }
                self.solve_by_homotopy(robot, q, true).or(first)
            }
            other => other,
        }
    }

    /// Continuation from the aligned configuration to `q` in 36 steps.
    fn solve_by_homotopy(
        &self,
        robot: &Robot,
        q: &Joints,
        long_way: bool,
    ) -> Result<FkSolution, ModelError> {
        let tau = std::f64::consts::TAU;
        let a1 = q.alpha_rad[0];
        let delta: Vec<f64> = q
            .alpha_rad
            .iter()
            .map(|&a| {
                let d = (a - a1).rem_euclid(tau);
                let short = if d > 0.5 * tau { d - tau } else { d };
                if long_way && short != 0.0 {
                    short - tau * short.signum()
                } else {
                    short
                }
            })
            .collect();
        let steps = 36;
        let mut guess: Option<Vec<f64>> = Some(vec![0.0; robot.len()]);
        let mut last = Err(ModelError::Singular);
        for k in 1..=steps {
            let t = k as f64 / steps as f64;
            let qt = Joints {
                alpha_rad: delta.iter().map(|d| a1 + t * d).collect(),
                beta_m: q.beta_m.clone(),
            };
            last = self.solve_from(robot, &qt, guess.as_deref());
            match &last {
                Ok(sol) => guess = Some(sol.uz0_per_m.clone()),
                Err(_) => return last,
            }
        }
        last
    }

    /// Forward kinematics starting Newton from `uz0_guess` (1/m), e.g. the
    /// solution of a nearby configuration: the warm start for sweeps and
    /// Monte-Carlo studies.
    ///
    /// Damped Newton on the shooting residual u_iz(end_i). A trial point
    /// that is likely the solution is integrated once with frame and
    /// position but without sensitivities, and only if it is not yet
    /// converged are the sensitivities (the exact Jacobian) computed there
    /// for the next step. A trial point that is likely not the solution
    /// (see [`NOT_YET_CONVERGED_M`]) is shot with sensitivities at once, and
    /// the frame and position follow at the solution. Either way the
    /// iterates are Newton's (to rounding); the reported Jacobian is the
    /// last one computed: at the solution when it is the start or was shot
    /// with sensitivities, else at the last iterate before it.
    pub fn solve_from(
        &self,
        robot: &Robot,
        q: &Joints,
        uz0_guess: Option<&[f64]>,
    ) -> Result<FkSolution, ModelError> {
        self.newton(robot, q, uz0_guess, NOT_YET_CONVERGED_M, false)
    }

    /// [`FkSolver::solve_from`] for a caller that expects `uz0_guess` to
    /// be converged already (the last solve of a path converged at its
    /// start) and needs no Jacobian: the start is integrated in full first,
    /// which spares the shooting with sensitivities there when it is. The
    /// solution's `jacobian` is then empty.
    pub(super) fn solve_from_expecting_converged(
        &self,
        robot: &Robot,
        q: &Joints,
        uz0_guess: Option<&[f64]>,
    ) -> Result<FkSolution, ModelError> {
        self.newton(robot, q, uz0_guess, NOT_YET_CONVERGED_M, true)
    }

    /// The Newton solve of [`FkSolver::solve_from`], with the rate bound
    /// `not_yet_converged_m` (the tests compare [`NOT_YET_CONVERGED_M`] with
    /// 0, which never shoots a trial point with sensitivities, and
    /// infinity, which always does); with `start_in_full` the start is
    /// integrated in full first (see
    /// [`FkSolver::solve_from_expecting_converged`]; where that start is
    /// converged, `jacobian` is empty).
    fn newton(
        &self,
        robot: &Robot,
        q: &Joints,
        uz0_guess: Option<&[f64]>,
        not_yet_converged_m: f64,
        start_in_full: bool,
    ) -> Result<FkSolution, ModelError> {
        let setup = Setup::new(robot, q, self.step_rule()?)?;
        let n = setup.n;
        let mut u = [0.0; MAX_TUBES];
        if let Some(g) = uz0_guess {
            if g.len() == n && g.iter().all(|v| v.is_finite()) {
                u[..n].copy_from_slice(g);
            }
        }
        let residual = |x: &State| {
            let mut r = [0.0; MAX_TUBES];
            r[..n].copy_from_slice(&x[..n]);
            r
        };
        let sens_jacobian = |u: &[f64; MAX_TUBES]| {
            let (x, s) = setup.shoot(u);
            let mut j = [[0.0; MAX_TUBES]; MAX_TUBES];
            for i in 0..n {
                j[i][..n].copy_from_slice(&s[i][..n]);
            }
            (x, j)
        };
        let mut none = Vec::new();
        // The tip and frame at u, once integrated there.
        let mut tip_frame = None;
        let mut start_shot = !start_in_full;
        let (mut r, mut norm, mut j) = if start_in_full {
            let (tp, tf, x) = setup.integrate_full(&u, None, &mut none);
            tip_frame = Some((tp, tf));
            let r = residual(&x);
            (r, max_abs(&r, n), [[0.0; MAX_TUBES]; MAX_TUBES])
        } else {
            let (x, j) = sens_jacobian(&u);
            let r = residual(&x);
            (r, max_abs(&r, n), j)
        };
        if (norm > self.tolerance_per_m || norm.is_nan()) && !start_shot {
            // Not converged after all: the Jacobian at the start.
            let (x, sj) = sens_jacobian(&u);
            r = residual(&x);
            norm = max_abs(&r, n);
            j = sj;
            start_shot = true;
        }
        if !norm.is_finite() {
            // A start so far off that the shooting overflows.
            return Err(ModelError::NotConverged {
                iterations: 0,
                residual: norm,
            });
        }
        let mut it = 0;
        while norm > self.tolerance_per_m {
            if it >= self.max_iterations {
                return Err(ModelError::NotConverged {
                    iterations: it,
                    residual: norm,
                });
            }
            it += 1;
            let mut neg = [0.0; MAX_TUBES];
            for i in 0..n {
                neg[i] = -r[i];
            }
            let delta = solve_small(&j, &neg, n).ok_or(ModelError::Singular)?;
            let shoot_trial = not_yet_converged_m * norm * norm > self.tolerance_per_m;
            // Backtracking: accept the first step length that reduces the residual.
            let mut t = 1.0;
            loop {
                let mut trial = u;
                for i in 0..n {
                    trial[i] += t * delta[i];
                }
                let (tx, tj, at) = if shoot_trial {
                    let (tx, tj) = sens_jacobian(&trial);
                    (tx, Some(tj), None)
                } else {
                    let (tp, tf, tx) = setup.integrate_full(&trial, None, &mut none);
                    (tx, None, Some((tp, tf)))
                };
                let rt = residual(&tx);
                let nt = max_abs(&rt, n);
                if nt.is_finite() && (nt < norm || t < 1e-3) {
                    u = trial;
                    r = rt;
                    norm = nt;
                    tip_frame = at;
                    if let Some(tj) = tj {
                        j = tj;
                    } else if norm > self.tolerance_per_m {
                        j = sens_jacobian(&u).1;
                    }
                    break;
                }
                t *= 0.5;
            }
        }
        let (tip, frame) = match tip_frame {
            Some(at) => at,
            None => {
                let (tip, frame, _) = setup.integrate_full(&u, None, &mut none);
                (tip, frame)
            }
        };
        if !(tip.iter().chain(frame.iter()).all(|v| v.is_finite())) {
            // The torsion converged but the backbone overflowed (a start
            // of absurd curvatures): no solution to give.
            return Err(ModelError::NotConverged {
                iterations: it,
                residual: f64::NAN,
            });
        }
        Ok(FkSolution {
            tip_m: tip,
            frame,
            uz0_per_m: u[..n].to_vec(),
            iterations: it,
            residual_per_m: norm,
            jacobian: if start_shot {
                (0..n).map(|r| j[r][..n].to_vec()).collect()
            } else {
                Vec::new()
            },
        })
    }

    /// Backbone samples every `spacing_m` from the base plate to the tip
    /// (the last sample is the tip), for a solved configuration.
    pub fn backbone(
        &self,
        robot: &Robot,
        q: &Joints,
        solution: &FkSolution,
        spacing_m: f64,
    ) -> Result<Vec<BackbonePoint>, ModelError> {
        if !(spacing_m > 0.0 && spacing_m.is_finite()) {
            return Err(ModelError::Joints(
                "backbone spacing must be a positive length".into(),
            ));
        }
        let length: f64 = robot.tubes.iter().map(|t| t.length_m()).fold(0.0, f64::max);
        if length / spacing_m > 1e7 {
            return Err(ModelError::Joints(format!(
                "a backbone spacing of {:.3e} mm would give more than 10⁷ samples; use at least {:.3e} mm",
                spacing_m * 1e3,
                length / 1e7 * 1e3
            )));
        }
        let setup = Setup::new(robot, q, self.step_rule()?)?;
        let mut u = [0.0; MAX_TUBES];
        u[..setup.n].copy_from_slice(&solution.uz0_per_m);
        let mut out = Vec::new();
        setup.integrate_full(&u, Some(spacing_m), &mut out);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `count` configurations spread over the joint space without a random
    /// generator (`stride` picks the spread), with their cold solutions
    /// where they have one.
    fn solved_configs(
        robot: &Robot,
        count: usize,
        stride: [usize; 2],
        levels: usize,
    ) -> Vec<(usize, Joints, FkSolution)> {
        (0..count)
            .filter_map(|k| {
                let unit: Vec<f64> = (0..2 * robot.len())
                    .map(|i| ((k * stride[0] + i * stride[1]) % levels) as f64 / levels as f64)
                    .map(|u| u + 0.4 / levels as f64)
                    .collect();
                let q = Joints::feasible_from_unit(robot, &unit);
                let solved = FkSolver::default().solve(robot, &q).ok()?;
                Some((k, q, solved))
            })
            .collect()
    }

    /// Which integration a trial point gets changes the cost, not the
    /// solution: shooting no trial point with sensitivities, the rate
    /// bound's choice, and shooting every one give the same iterations,
    /// u_z(0) and tip but for rounding, from cold starts and from starts
    /// near the solution, on configurations across the joint space.
    #[test]
    fn the_trial_integration_changes_the_cost_not_the_solution() {
        let robot = Robot::paper();
        let solver = FkSolver::default();
        let mut multi_step = 0;
        for (k, q, near) in solved_configs(&robot, 60, [7, 13], 60) {
            let offset: Vec<f64> = near.uz0_per_m.iter().map(|u| u + 0.02).collect();
            for guess in [None, Some(&offset[..])] {
                let solve = |bound| solver.newton(&robot, &q, guess, bound, false);
                let (never, chosen, always) =
                    (solve(0.0), solve(NOT_YET_CONVERGED_M), solve(f64::INFINITY));
                let (Ok(never), Ok(chosen), Ok(always)) = (&never, &chosen, &always) else {
                    // A start that fails fails whichever integration its
                    // trial points get.
                    assert!(
                        never.is_err() && chosen.is_err() && always.is_err(),
                        "config {k}: {:?} {:?} {:?}",
                        never.as_ref().err(),
                        chosen.as_ref().err(),
                        always.as_ref().err()
                    );
                    continue;
                };
                multi_step += usize::from(never.iterations >= 2);
                for other in [chosen, always] {
                    assert_eq!(other.iterations, never.iterations, "config {k}");
                    assert!((other.tip_m - never.tip_m).norm() < 1e-12, "config {k}");
                    assert!((other.frame - never.frame).amax() < 1e-12, "config {k}");
                    assert!(other.residual_per_m <= solver.tolerance_per_m, "config {k}");
                    for (a, b) in other.uz0_per_m.iter().zip(&never.uz0_per_m) {
                        assert!((a - b).abs() < 1e-9, "config {k}: {a} vs {b}");
                    }
                }
            }
        }
        // Trial points that were not the solution, whose integration the
        // choice is about.
        assert!(multi_step > 20, "{multi_step}");
    }

    /// A start expected to be converged is integrated in full first: where
    /// it is, the solve is done without a Jacobian (none is computed);
    /// where it is not, the solve is `solve_from`'s, Jacobian and all.
    #[test]
    fn a_start_expected_converged_is_integrated_in_full_first() {
        let robot = Robot::paper();
        let solver = FkSolver::default();
        for (k, q, solved) in solved_configs(&robot, 12, [5, 11], 24) {
            let at = solver
                .solve_from_expecting_converged(&robot, &q, Some(&solved.uz0_per_m))
                .unwrap();
            assert_eq!(at.iterations, 0, "config {k}");
            assert!(
                at.jacobian.is_empty(),
                "config {k}: a Jacobian was computed"
            );
            assert_eq!(
                at.tip_m,
                solver
                    .solve_from(&robot, &q, Some(&solved.uz0_per_m))
                    .unwrap()
                    .tip_m
            );
            let off: Vec<f64> = solved.uz0_per_m.iter().map(|u| u + 0.05).collect();
            let (a, b) = (
                solver
                    .solve_from_expecting_converged(&robot, &q, Some(&off))
                    .unwrap(),
                solver.solve_from(&robot, &q, Some(&off)).unwrap(),
            );
            assert!(
                a.iterations > 0 && a.iterations == b.iterations,
                "config {k}"
            );
            assert_eq!(a.jacobian.len(), robot.len(), "config {k}");
            assert!((a.tip_m - b.tip_m).norm() < 1e-12, "config {k}");
            for (x, y) in a.jacobian.iter().flatten().zip(b.jacobian.iter().flatten()) {
                assert!((x - y).abs() <= 1e-9 * y.abs().max(1.0), "config {k}");
            }
        }
    }

    /// A residual with a NaN in it is NaN, never a converged norm.
    #[test]
    fn a_nan_residual_has_a_nan_norm() {
        let mut r = [0.0; MAX_TUBES];
        r[..3].copy_from_slice(&[1e-12, f64::NAN, 2e-12]);
        assert!(max_abs(&r, 3).is_nan());
        r[1] = -3e-12;
        assert_eq!(max_abs(&r, 3), 3e-12);
    }

    /// A start so far off that the backbone overflows is an error, not a
    /// tip of NaNs.
    #[test]
    fn a_start_whose_shooting_overflows_is_not_converged() {
        let robot = Robot::paper();
        let q = Joints::feasible_from_unit(&robot, &[0.3, 0.6, 0.2, 0.5, 0.7, 0.4]);
        let far = [1.7e308, -1.7e308, 0.0];
        match FkSolver::default().solve_from(&robot, &q, Some(&far)) {
            Err(ModelError::NotConverged { .. }) => {}
            other => panic!("{other:?}"),
        }
    }
}
