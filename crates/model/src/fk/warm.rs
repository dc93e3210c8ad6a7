//! Warm starts predicted from solved configurations.
//!
//! Starting Newton from a nearby solution's u_z(0) leaves a residual of
//! first order in the joint change. Two predictions leave one of second
//! order:
//! - [`Linearization`], u_z(0) + (∂u_z(0)/∂q)·Δq around one solution, for
//!   many configurations scattered about it: the Fig. 3 study, whose solves
//!   take 1.76 Newton iterations from it against 2.31 from the solution's
//!   own u_z(0);
//! - [`Continuation`], the secant through the last two solutions of a path,
//!   for a sweep sampled in time: the simulated bench, where a moving
//!   sample's solve takes one iteration instead of two.

use nalgebra::Vector3;

use super::newton::solve_small;
use super::segments::Setup;
use super::{FkSolution, FkSolver};
use crate::robot::{Joints, Robot, MAX_TUBES};
use crate::ModelError;

/// Finite-difference step in a rotation (rad): the shooting residual is
/// smooth in α, and 1e-5 rad keeps rounding (≈1e-16 / 1e-5) and the
/// central difference's h² error both far below what a warm start needs.
const ALPHA_STEP_RAD: f64 = 1e-5;
/// Finite-difference step in a translation (m). A translation moves the
/// segment ends, so a step count may change between the two sides; the
/// integration error that changes with it (within the solver's tolerance)
/// divided by 2·10 µm stays small next to the derivative.
const BETA_STEP_M: f64 = 1e-5;

/// A solved configuration and the first-order change of its u_z(0) with
/// the joints, from [`FkSolver::linearize`].
///
/// ```
/// use ctcr_model::{FkSolver, Joints, Robot};
/// let robot = Robot::paper();
/// let solver = FkSolver::default();
/// let q = Joints::feasible_from_unit(&robot, &[0.3, 0.6, 0.2, 0.5, 0.7, 0.4]);
/// let nominal = solver.solve(&robot, &q).unwrap();
/// let warm = solver.linearize(&robot, &q, &nominal).unwrap();
/// let mut near = q.clone();
/// near.alpha_rad[0] += 3f64.to_radians();
/// near.beta_m[1] -= 2e-3;
/// let from_nominal = solver.solve_from(&robot, &near, Some(&nominal.uz0_per_m)).unwrap();
/// let predicted = solver.solve_from(&robot, &near, Some(&warm.uz0_guess(&near))).unwrap();
/// assert!(predicted.iterations < from_nominal.iterations);
/// assert!((predicted.tip_m - from_nominal.tip_m).norm() < 1e-12);
/// ```
#[derive(Debug, Clone)]
pub struct Linearization {
    /// The solved configuration.
    joints: Joints,
    /// Its u_z(0) (1/m).
    uz0_per_m: Vec<f64>,
    /// ∂u_iz(0)/∂α_k (1/(m·rad)) in columns 0..n and ∂u_iz(0)/∂β_k (1/m²)
    /// in columns n..2n; row i per tube.
    derivative: Vec<Vec<f64>>,
}

impl Linearization {
    /// u_z(0) (1/m) predicted for `q`: the solved one plus the derivative
    /// times the joint change. A starting point for
    /// [`FkSolver::solve_from`]; `q` must have as many tubes as the solved
    /// configuration (otherwise the solved u_z(0)).
    ///
    /// The torsion sees the rotations only through their differences to
    /// tube 1's (turning the whole robot turns its backbone, nothing else),
    /// so the rotations' change enters as each tube's change relative to
    /// tube 1, the short way round: a turn of the whole robot by half a
    /// revolution predicts as no turn at all. (The derivative's rotation
    /// columns sum to zero for the same reason.)
    pub fn uz0_guess(&self, q: &Joints) -> Vec<f64> {
        let n = self.uz0_per_m.len();
        if q.alpha_rad.len() != n || q.beta_m.len() != n {
            return self.uz0_per_m.clone();
        }
        let tau = std::f64::consts::TAU;
        let turn = |k: usize| q.alpha_rad[k] - self.joints.alpha_rad[k];
        let change: Vec<f64> = (0..n)
            .map(|k| {
                let d = (turn(k) - turn(0)).rem_euclid(tau);
                if d > 0.5 * tau {
                    d - tau
                } else {
                    d
                }
            })
            .chain((0..n).map(|k| q.beta_m[k] - self.joints.beta_m[k]))
            .collect();
        self.uz0_per_m
            .iter()
            .zip(&self.derivative)
            .map(|(u, row)| u + row.iter().zip(&change).map(|(d, c)| d * c).sum::<f64>())
            .collect()
    }

    /// ∂u_iz(0)/∂(α, β): row i per tube, columns α_1..α_n (1/(m·rad)) then
    /// β_1..β_n (1/m²).
    pub fn derivative(&self) -> &[Vec<f64>] {
        &self.derivative
    }
}

impl FkSolver {
    /// The first-order change of `solution`'s u_z(0) with the joints at `q`
    /// (the configuration it solves), for warm starts near it
    /// ([`Linearization::uz0_guess`]).
    ///
    /// At a solution the shooting residual r(u_z(0), q) vanishes, so
    /// ∂u_z(0)/∂q = −(∂r/∂u_z(0))⁻¹ ∂r/∂q: the first factor from the
    /// variational equations, the second by central differences of the
    /// residual in each joint (one-sided where a step would leave the joint
    /// limits; a zero column where neither side is feasible). 4n + 1
    /// shooting integrations.
    pub fn linearize(
        &self,
        robot: &Robot,
        q: &Joints,
        solution: &FkSolution,
    ) -> Result<Linearization, ModelError> {
        let rule = self.step_rule()?;
        let setup = Setup::new(robot, q, rule)?;
        let n = setup.n;
        if solution.uz0_per_m.len() != n {
            return Err(ModelError::SolutionMismatch {
                solution_tubes: solution.uz0_per_m.len(),
                robot_tubes: n,
            });
        }
        let mut u = [0.0; MAX_TUBES];
        u[..n].copy_from_slice(&solution.uz0_per_m);
        let (at_solution, sensitivities) = setup.shoot(&u);
        let mut jacobian = [[0.0; MAX_TUBES]; MAX_TUBES];
        for i in 0..n {
            jacobian[i][..n].copy_from_slice(&sensitivities[i][..n]);
        }
        let residual = |p: &Joints| {
            Setup::new(robot, p, rule).ok().map(|st| {
                let (x, _) = st.shoot(&u);
                x
            })
        };
        let mut derivative = vec![vec![0.0; 2 * n]; n];
        for k in 0..2 * n {
            let h = if k < n { ALPHA_STEP_RAD } else { BETA_STEP_M };
            let side = |sign: f64| {
                let mut p = q.clone();
                if k < n {
                    p.alpha_rad[k] += sign * h;
                } else {
                    p.beta_m[k - n] += sign * h;
                }
                residual(&p)
            };
            let mut dr = [0.0; MAX_TUBES];
            match (side(1.0), side(-1.0)) {
                (Some(a), Some(b)) => (0..n).for_each(|i| dr[i] = -(a[i] - b[i]) / (2.0 * h)),
                (Some(a), None) => (0..n).for_each(|i| dr[i] = -(a[i] - at_solution[i]) / h),
                (None, Some(b)) => (0..n).for_each(|i| dr[i] = -(at_solution[i] - b[i]) / h),
                (None, None) => continue,
            }
            let column = solve_small(&jacobian, &dr, n).ok_or(ModelError::Singular)?;
            for i in 0..n {
                derivative[i][k] = column[i];
            }
        }
        Ok(Linearization {
            joints: q.clone(),
            uz0_per_m: solution.uz0_per_m.clone(),
            derivative,
        })
    }
}

/// Warm starts along a path of configurations solved one after another (a
/// sweep sampled in time): the last solution's u_z(0), extrapolated along
/// the last joint change when the next configuration continues it.
///
/// On a straight joint path (a sweep of one joint, or of several at fixed
/// speed ratios) the secant start leaves Newton a residual of second order
/// in the step instead of first order; anywhere else the last solution's
/// u_z(0) is the start.
///
/// ```
/// use ctcr_model::{Continuation, FkSolver, Joints, Robot};
/// let robot = Robot::paper();
/// let solver = FkSolver::default();
/// let mut path = Continuation::default();
/// let mut q = Joints::feasible_from_unit(&robot, &[0.3, 0.6, 0.2, 0.5, 0.7, 0.4]);
/// let mut iterations = Vec::new();
/// for _ in 0..5 {
///     q.alpha_rad[0] += 0.2f64.to_radians();
///     iterations.push(path.solve(&solver, &robot, &q).unwrap().iterations);
/// }
/// // From the third solve on, the start is the secant's.
/// assert!(iterations[2..].iter().all(|&k| k < iterations[1]));
/// ```
#[derive(Debug, Clone, Default)]
pub struct Continuation {
    /// The newest solve: joints and u_z(0).
    last: Option<(Joints, Vec<f64>)>,
    /// The solve before it.
    before: Option<(Joints, Vec<f64>)>,
    /// Whether the newest solve converged at its start (then the next one
    /// likely does too: [`Continuation::solve_tip`]).
    converged_at_start: bool,
}

impl Continuation {
    /// The joint change along which a start is extrapolated may leave the
    /// last one's line by this fraction of its length (rounding in the
    /// joints a path is sampled from).
    const COLLINEAR: f64 = 1e-9;
    /// Extrapolate at most this many last steps ahead.
    const MAX_RATIO: f64 = 4.0;

    /// Newton's start for `q`: `None` before the first solve.
    pub fn start(&self, q: &Joints) -> Option<Vec<f64>> {
        let (q1, u1) = self.last.as_ref()?;
        let Some((q0, u0)) = &self.before else {
            return Some(u1.clone());
        };
        let (Some(last_step), Some(step)) = (joint_change(q0, q1), joint_change(q1, q)) else {
            return Some(u1.clone());
        };
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let last_sq = dot(&last_step, &last_step);
        if last_sq == 0.0 || u0.len() != u1.len() {
            return Some(u1.clone());
        }
        let ratio = dot(&step, &last_step) / last_sq;
        let off_line_sq = step
            .iter()
            .zip(&last_step)
            .map(|(s, l)| (s - ratio * l).powi(2))
            .sum::<f64>();
        let on_line = off_line_sq <= Self::COLLINEAR.powi(2) * dot(&step, &step);
        if !(on_line && ratio > 0.0 && ratio <= Self::MAX_RATIO) {
            return Some(u1.clone());
        }
        Some(
            u1.iter()
                .zip(u0)
                .map(|(a, b)| a + ratio * (a - b))
                .collect(),
        )
    }

    /// The newest solve: its joints and u_z(0) (1/m).
    pub fn last(&self) -> Option<(&Joints, &[f64])> {
        self.last.as_ref().map(|(q, u)| (q, u.as_slice()))
    }

    /// Solves `q` from [`Continuation::start`], and where that fails from
    /// the last solution (near a snap the secant can lead Newton astray
    /// where the last solution does not); records the solve. The error is
    /// the last start's.
    pub fn solve(
        &mut self,
        solver: &FkSolver,
        robot: &Robot,
        q: &Joints,
    ) -> Result<FkSolution, ModelError> {
        self.solve_by(q, |guess| solver.solve_from(robot, q, guess))
    }

    /// [`Continuation::solve`] for a caller that needs only the tip (m).
    /// Where the last solve converged at its start, this one likely does
    /// too (a robot turned as a whole, its relative angles and translations
    /// held): its start is then integrated in full first, which spares the
    /// shooting with sensitivities that only Newton's next step would use.
    /// The solution and the recorded solve are [`Continuation::solve`]'s,
    /// to rounding.
    ///
    /// ```
    /// use ctcr_model::{Continuation, FkSolver, Joints, Robot};
    /// let robot = Robot::paper();
    /// let solver = FkSolver::default();
    /// let (mut a, mut b) = (Continuation::default(), Continuation::default());
    /// let mut q = Joints::feasible_from_unit(&robot, &[0.3, 0.6, 0.2, 0.5, 0.7, 0.4]);
    /// for k in 0..6 {
    ///     // Three steps of the whole robot, then three of tube 1 alone.
    ///     let turned = if k < 3 { 0..3 } else { 0..1 };
    ///     q.alpha_rad[turned].iter_mut().for_each(|a| *a += 0.5f64.to_radians());
    ///     let tip = a.solve_tip(&solver, &robot, &q).unwrap();
    ///     let full = b.solve(&solver, &robot, &q).unwrap();
    ///     assert!((tip - full.tip_m).norm() < 1e-12);
    /// }
    /// ```
    pub fn solve_tip(
        &mut self,
        solver: &FkSolver,
        robot: &Robot,
        q: &Joints,
    ) -> Result<Vector3<f64>, ModelError> {
        let expect_converged = self.converged_at_start;
        self.solve_by(q, |guess| {
            if expect_converged {
                solver.solve_from_expecting_converged(robot, q, guess)
            } else {
                solver.solve_from(robot, q, guess)
            }
        })
        .map(|s| s.tip_m)
    }

    /// Solves `q` by `solve` from [`Continuation::start`], and where that
    /// fails from the last solution; records the solve and whether it
    /// converged at its start.
    fn solve_by(
        &mut self,
        q: &Joints,
        solve: impl Fn(Option<&[f64]>) -> Result<FkSolution, ModelError>,
    ) -> Result<FkSolution, ModelError> {
        let start = self.start(q);
        let solved = solve(start.as_deref()).or_else(|e| match self.last() {
            Some((_, last)) if start.as_deref() != Some(last) => solve(Some(last)),
            _ => Err(e),
        })?;
        self.push(q.clone(), solved.uz0_per_m.clone());
        self.converged_at_start = solved.iterations == 0;
        Ok(solved)
    }

    /// Records a solve of `q` (its solution's u_z(0)); the next
    /// [`Continuation::solve_tip`] then starts as after a solve that did
    /// not converge at its start.
    pub fn push(&mut self, q: Joints, uz0_per_m: Vec<f64>) {
        self.before = self.last.replace((q, uz0_per_m));
        self.converged_at_start = false;
    }
}

/// `to − from` as one vector (rotations in rad, then translations in m),
/// when both have the same number of tubes.
fn joint_change(from: &Joints, to: &Joints) -> Option<Vec<f64>> {
    let n = from.alpha_rad.len();
    if to.alpha_rad.len() != n || from.beta_m.len() != n || to.beta_m.len() != n {
        return None;
    }
    Some(
        to.alpha_rad
            .iter()
            .zip(&from.alpha_rad)
            .chain(to.beta_m.iter().zip(&from.beta_m))
            .map(|(t, f)| t - f)
            .collect(),
    )
}
