//! Concentric tube continuum robot kinematics.
//!
//! * [`Robot`], [`Tube`], [`Joints`]: the robot file (`robot.toml`, mm/GPa at
//!   the boundary, SI inside) and joint values with validation of the
//!   translation constraints.
//! * [`FkSolver`]: the free-space, torsionally compliant Cosserat model
//!   (Rucker/Webster/Dupont 2010) solved by shooting on u_iz(0) with an exact
//!   (variational) Newton Jacobian; cold and warm starts.
//! * [`follow_path`]: continuation along a joint path that reports jumps
//!   between solution branches (snapping), with the smallest singular value
//!   of the shooting Jacobian as the indicator.
//!
//! ```
//! use ctcr_model::{FkSolver, Joints, Robot};
//! let robot = Robot::paper();
//! let q = Joints::from_deg_mm(&[0.0, 0.0, 0.0], &[-300.0, -200.0, -100.0]);
//! let sol = FkSolver::default().solve(&robot, &q).unwrap();
//! // All tubes aligned at α = 0: the tip bends toward −y, torsion-free.
//! assert!(sol.tip_m.y < 0.0 && sol.tip_m.x.abs() < 1e-12);
//! assert!(sol.uz0_per_m.iter().all(|u| u.abs() < 1e-9));
//! ```

mod fk;
mod robot;

pub use fk::{BackbonePoint, Continuation, FkSolution, FkSolver, Linearization};
pub use robot::{Joints, Robot, Tube, MAX_TUBES, PAPER_ROBOT_TOML};

/// Errors of the model.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum ModelError {
    /// The robot file's text cannot be parsed.
    #[error("robot file: {0}")]
    RobotFile(String),
    /// The robot's geometry or material is invalid.
    #[error("invalid robot: {0}")]
    InvalidRobot(String),
    /// Joint values violate a constraint.
    #[error("infeasible joints: {0}")]
    Joints(String),
    /// Newton did not reach the tolerance.
    #[error("the torsion boundary-value problem did not converge ({iterations} iterations, residual {residual:.3e} /m)")]
    NotConverged { iterations: usize, residual: f64 },
    /// The shooting Jacobian is singular (a bifurcation point).
    #[error(
        "the shooting Jacobian is singular: the configuration sits on a bifurcation (snapping)"
    )]
    Singular,
    /// A solution given with a robot is not one of that robot's (another
    /// number of tubes).
    #[error("a solution of {solution_tubes} tubes was given for a robot of {robot_tubes}; solve this robot's configuration first")]
    SolutionMismatch {
        solution_tubes: usize,
        robot_tubes: usize,
    },
}

/// A robot file that cannot be loaded; the message names the file.
#[derive(Debug, thiserror::Error)]
pub enum RobotFileError {
    /// The file cannot be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The robot file.
        path: std::path::PathBuf,
        /// Why it cannot be read.
        #[source]
        source: std::io::Error,
    },
    /// The file's text is not a valid robot.
    #[error("{}: {source}", path.display())]
    Invalid {
        /// The robot file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        #[source]
        source: ModelError,
    },
}

/// A point of a continuation sweep.
#[derive(Debug, Clone)]
pub struct PathPoint {
    /// The solution at this joint value.
    pub solution: FkSolution,
    /// Smallest singular value of the shooting Jacobian.
    pub min_singular_value: f64,
}

/// A jump between solution branches found by [`follow_path`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jump {
    /// Index of the path point after the jump.
    pub index: usize,
    /// Tip displacement across the jump (m).
    pub tip_jump_m: f64,
    /// Smallest singular value of the shooting Jacobian on the old branch,
    /// as close to the fold as continuation could follow it.
    pub min_singular_value_before: f64,
}

/// Result of a continuation sweep.
#[derive(Debug, Clone)]
pub struct PathReport {
    /// Solutions along the path.
    pub points: Vec<PathPoint>,
    /// Jumps between branches, in path order.
    pub jumps: Vec<Jump>,
}

/// Joint values a fraction `t` of the way from `a` to `b`.
fn lerp(a: &Joints, b: &Joints, t: f64) -> Joints {
    let mix = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(u, v)| u + t * (v - u)).collect();
    Joints {
        alpha_rad: mix(&a.alpha_rad, &b.alpha_rad),
        beta_m: mix(&a.beta_m, &b.beta_m),
    }
}

/// Follows `path` by continuation (each solve warm-started from the previous
/// solution) and reports jumps between solution branches (snapping).
///
/// A jump is either a step whose warm start fails — the branch ends at a
/// fold between the two path points; the old branch is then followed in
/// sub-steps as close to the fold as it goes, and the point is solved from a
/// cold start — or a step whose tip displacement exceeds both 10× the
/// median step and 1 mm.
pub fn follow_path(
    solver: &FkSolver,
    robot: &Robot,
    path: &[Joints],
) -> Result<PathReport, ModelError> {
    let mut points: Vec<PathPoint> = Vec::with_capacity(path.len());
    let mut folds: Vec<(usize, f64)> = Vec::new();
    for (k, q) in path.iter().enumerate() {
        let Some(prev) = points.last() else {
            let sol = solver.solve(robot, q)?;
            let sv = sol.min_singular_value();
            points.push(PathPoint {
                solution: sol,
                min_singular_value: sv,
            });
            continue;
        };
        let sol = match solver.solve_from(robot, q, Some(&prev.solution.uz0_per_m)) {
            Ok(s) => s,
            Err(ModelError::NotConverged { .. }) | Err(ModelError::Singular) => {
                // Follow the old branch toward the fold in sub-steps.
                let mut guess = prev.solution.uz0_per_m.clone();
                let mut sv = prev.min_singular_value;
                for j in 1..64 {
                    let qt = lerp(&path[k - 1], q, j as f64 / 64.0);
                    match solver.solve_from(robot, &qt, Some(&guess)) {
                        Ok(s) => {
                            sv = sv.min(s.min_singular_value());
                            guess = s.uz0_per_m;
                        }
                        Err(_) => break,
                    }
                }
                folds.push((k, sv));
                solver.solve(robot, q)?
            }
            Err(e) => return Err(e),
        };
        let sv = sol.min_singular_value();
        points.push(PathPoint {
            solution: sol,
            min_singular_value: sv,
        });
    }
    let steps: Vec<f64> = points
        .windows(2)
        .map(|w| (w[1].solution.tip_m - w[0].solution.tip_m).norm())
        .collect();
    let mut sorted = steps.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
    let jumps = steps
        .iter()
        .enumerate()
        .filter_map(|(k, &d)| {
            let index = k + 1;
            let fold = folds.iter().find(|f| f.0 == index);
            let large = d > 10.0 * median && d > 1e-3;
            (fold.is_some() || large).then(|| Jump {
                index,
                tip_jump_m: d,
                min_singular_value_before: fold
                    .map(|f| f.1)
                    .unwrap_or(points[k].min_singular_value),
            })
        })
        .collect();
    Ok(PathReport { points, jumps })
}
