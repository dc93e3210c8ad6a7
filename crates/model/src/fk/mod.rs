//! Free-space forward kinematics with torsion, by shooting on u_iz(0).
//!
//! Along the arc length s the torsion states (u_iz of every tube, and the
//! twist θ_i = ψ_i − ψ_1 of tubes 2..n relative to tube 1) evolve on their
//! own: bending is algebraic in free space, and position and frame do not
//! feed back. The shooting loop therefore integrates only those 2n − 1
//! states, with their sensitivities to the n unknowns u_iz(0) (variational
//! equations, so Newton has the exact Jacobian). Segments without a curved
//! tube are integrated in closed form; position and frame are integrated once,
//! after convergence.
//!
//! Model and boundary conditions: the free-space, torsionally compliant
//! Cosserat model of Rucker, Webster and Dupont (2010).
//!
//! Files: [`segments`] cuts the arc length at the tubes' breakpoints and fixes
//! the per-configuration constants and boundary values; [`torsion`]
//! integrates the torsion states (with sensitivities) and the full backbone;
//! [`newton`] is the damped Newton shooting with its continuation fallback;
//! [`warm`] predicts warm starts from solved configurations.

use nalgebra::{Matrix3, Vector3};

use crate::robot::MAX_TUBES;

mod newton;
mod segments;
mod torsion;
mod warm;

pub use warm::{Continuation, Linearization};

/// Torsion state dimension bound: n u_z plus n − 1 twists.
const MAXD: usize = 2 * MAX_TUBES - 1;
/// At most one segment per breakpoint (2 per tube) plus one.
const MAXSEG: usize = 2 * MAX_TUBES + 1;

type State = [f64; MAXD];
type Sens = [[f64; MAX_TUBES]; MAXD];

/// Solver settings.
///
/// ```
/// use ctcr_model::{FkSolver, Joints, Robot};
/// let robot = Robot::paper();
/// let q = Joints::feasible_from_unit(&robot, &[0.3, 0.6, 0.2, 0.5, 0.7, 0.4]);
/// // A looser tip tolerance takes longer steps; the tips agree within it.
/// let fine = FkSolver::default().solve(&robot, &q).unwrap();
/// let coarse = FkSolver { tolerance_mm: 1e-2, ..FkSolver::default() }
///     .solve(&robot, &q)
///     .unwrap();
/// assert!((fine.tip_m - coarse.tip_m).norm() * 1e3 < 1e-2);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct FkSolver {
    /// Integration error allowed at the tip (mm): the RK4 step in each
    /// curved segment is chosen from it and the rate at which the states
    /// turn there (bending curvature, torsional wavenumber).
    pub tolerance_mm: f64,
    /// Longest RK4 step along s in curved segments (m), whatever the
    /// tolerance allows.
    pub max_step_m: f64,
    /// Convergence: max |u_iz(end_i)| (1/m).
    pub tolerance_per_m: f64,
    /// Newton iterations before giving up.
    pub max_iterations: usize,
}

impl Default for FkSolver {
    /// Tip integration error within 0.1 µm (ten times below the
    /// micrometre that matters next to any sensor or tracker), steps of at
    /// most 50 mm; residual below 1e-10 /m; 40 Newton iterations.
    fn default() -> Self {
        Self {
            tolerance_mm: 1e-4,
            max_step_m: 50e-3,
            tolerance_per_m: 1e-10,
            max_iterations: 40,
        }
    }
}

/// A converged configuration.
#[derive(Debug, Clone)]
pub struct FkSolution {
    /// Tip position (m, base frame).
    pub tip_m: Vector3<f64>,
    /// Tip frame of tube 1 (columns: x, y, z = tangent).
    pub frame: Matrix3<f64>,
    /// Torsional curvature at the base plate u_iz(0) (1/m), innermost first.
    pub uz0_per_m: Vec<f64>,
    /// Newton iterations used.
    pub iterations: usize,
    /// Final max |u_iz(end_i)| (1/m).
    pub residual_per_m: f64,
    /// Shooting Jacobian ∂u_z(ends)/∂u_z(0) (n × n, row-major), the last
    /// one Newton computed: at the solution when it was the start or was
    /// shot with sensitivities, else at the last iterate before it (within
    /// the last step of the solution, where Newton converges quadratically).
    pub jacobian: Vec<Vec<f64>>,
}

impl FkSolution {
    /// Unit tip tangent (the frame's z column).
    pub fn tangent(&self) -> Vector3<f64> {
        self.frame.column(2).into_owned()
    }

    /// Smallest singular value of the shooting Jacobian: it goes to zero at a
    /// bifurcation, where the robot snaps between solution branches.
    pub fn min_singular_value(&self) -> f64 {
        let n = self.jacobian.len();
        let m = nalgebra::DMatrix::from_fn(n, n, |r, c| self.jacobian[r][c]);
        m.singular_values()
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min)
    }

    /// Determinant of the shooting Jacobian (changes sign across a fold).
    pub fn jacobian_determinant(&self) -> f64 {
        let n = self.jacobian.len();
        nalgebra::DMatrix::from_fn(n, n, |r, c| self.jacobian[r][c]).determinant()
    }
}

/// One backbone sample.
#[derive(Debug, Clone, Copy)]
pub struct BackbonePoint {
    /// Arc length from the base plate (m).
    pub s_m: f64,
    /// Position (m).
    pub position_m: Vector3<f64>,
    /// Frame of tube 1.
    pub frame: Matrix3<f64>,
    /// Torsional curvature u_iz (1/m) of each tube (frozen after its end).
    pub uz_per_m: [f64; MAX_TUBES],
    /// Twist θ_i = ψ_i − ψ_1 of each tube relative to tube 1 (rad; θ_1 = 0).
    pub twist_rad: [f64; MAX_TUBES],
}
