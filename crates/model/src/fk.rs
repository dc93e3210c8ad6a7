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
//! Model and boundary conditions: `shared/reference/ctcr-model.md`.

use nalgebra::{Matrix3, Vector3};

use crate::robot::{Joints, Robot, MAX_TUBES};
use crate::ModelError;

/// Torsion state dimension bound: n u_z plus n − 1 twists.
const MAXD: usize = 2 * MAX_TUBES - 1;
/// At most one segment per breakpoint (2 per tube) plus one.
const MAXSEG: usize = 2 * MAX_TUBES + 1;

type State = [f64; MAXD];
type Sens = [[f64; MAX_TUBES]; MAXD];

/// Solver settings.
#[derive(Debug, Clone, Copy)]
pub struct FkSolver {
    /// Largest RK4 step along s in curved segments (m).
    pub max_step_m: f64,
    /// Convergence: max |u_iz(end_i)| (1/m).
    pub tolerance_per_m: f64,
    /// Newton iterations before giving up.
    pub max_iterations: usize,
}

impl Default for FkSolver {
    /// 2 mm steps: halving them moves the paper robot's tip by at most
    /// 0.07 nm over 200 random configurations (RK4's error scales as h⁴:
    /// 1 mm 0.004 nm, 3 mm 0.35 nm, 5 mm 2.6 nm); residual below 1e-10 /m;
    /// 40 Newton iterations.
    fn default() -> Self {
        Self {
            max_step_m: 2e-3,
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
    /// Shooting Jacobian ∂u_z(ends)/∂u_z(0) at the solution (n × n, row-major).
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

#[derive(Debug, Clone, Copy, Default)]
struct Segment {
    start: f64,
    len: f64,
    present: [bool; MAX_TUBES],
    curved: [bool; MAX_TUBES],
    any_curved: bool,
    steps: usize,
}

/// Per-configuration constants: stiffnesses, segments, boundary values.
#[derive(Debug, Clone)]
struct Setup {
    n: usize,
    bend: [f64; MAX_TUBES],
    /// K_i κ_i.
    w: [f64; MAX_TUBES],
    /// K_i / k_i · κ_i (torsion gain; divided by ΣK per segment).
    gain: [f64; MAX_TUBES],
    alpha: [f64; MAX_TUBES],
    beta: [f64; MAX_TUBES],
    segs: [Segment; MAXSEG],
    nseg: usize,
    /// 1/ΣK over present tubes, per segment.
    inv_ksum: [f64; MAXSEG],
}

impl Setup {
    fn new(robot: &Robot, q: &Joints, max_step: f64) -> Result<Self, ModelError> {
        robot.check_joints(q)?;
        let n = robot.len();
        let mut s = Setup {
            n,
            bend: [0.0; MAX_TUBES],
            w: [0.0; MAX_TUBES],
            gain: [0.0; MAX_TUBES],
            alpha: [0.0; MAX_TUBES],
            beta: [0.0; MAX_TUBES],
            segs: [Segment::default(); MAXSEG],
            nseg: 0,
            inv_ksum: [0.0; MAXSEG],
        };
        let mut ends = [0.0; MAX_TUBES];
        let mut curve_start = [0.0; MAX_TUBES];
        let mut cuts = [0.0; 2 * MAX_TUBES + 1];
        let mut nc = 1; // cuts[0] = 0
        for (i, t) in robot.tubes.iter().enumerate() {
            let kb = t.bending_stiffness();
            s.bend[i] = kb;
            s.w[i] = kb * t.kappa_per_m;
            s.gain[i] = kb / t.torsional_stiffness() * t.kappa_per_m;
            s.alpha[i] = q.alpha_rad[i];
            s.beta[i] = q.beta_m[i];
            ends[i] = q.beta_m[i] + t.length_m();
            curve_start[i] = q.beta_m[i] + t.straight_m;
            for c in [curve_start[i], ends[i]] {
                if c > 0.0 {
                    cuts[nc] = c;
                    nc += 1;
                }
            }
        }
        let cuts = &mut cuts[..nc];
        cuts.sort_by(|a, b| a.total_cmp(b));
        let mut k = 0;
        for w in 1..nc {
            let (a, b) = (cuts[w - 1], cuts[w]);
            // Zero-length pieces (coincident ends) carry no state change.
            if b - a <= 1e-15 {
                continue;
            }
            let mid = 0.5 * (a + b);
            let mut seg = Segment {
                start: a,
                len: b - a,
                ..Segment::default()
            };
            let mut ksum = 0.0;
            for i in 0..n {
                seg.present[i] = mid < ends[i];
                seg.curved[i] = seg.present[i] && mid > curve_start[i] && s.w[i] != 0.0;
                if seg.present[i] {
                    ksum += s.bend[i];
                }
                seg.any_curved |= seg.curved[i];
            }
            seg.steps = if seg.any_curved {
                ((seg.len / max_step).ceil() as usize).max(1)
            } else {
                1
            };
            s.segs[k] = seg;
            s.inv_ksum[k] = 1.0 / ksum;
            k += 1;
        }
        s.nseg = k;
        Ok(s)
    }

    fn dim(&self) -> usize {
        2 * self.n - 1
    }

    /// Twist of tube j relative to tube 1.
    #[inline]
    fn theta(&self, x: &State, j: usize) -> f64 {
        if j == 0 {
            0.0
        } else {
            x[self.n + j - 1]
        }
    }

    /// Initial torsion state and sensitivities for unknowns u0.
    fn initial(&self, u0: &[f64; MAX_TUBES]) -> (State, Sens) {
        let n = self.n;
        let mut x = [0.0; MAXD];
        let mut sens = [[0.0; MAX_TUBES]; MAXD];
        let psi0 = self.alpha[0] - self.beta[0] * u0[0];
        for i in 0..n {
            x[i] = u0[i];
            sens[i][i] = 1.0;
        }
        for i in 1..n {
            let psi = self.alpha[i] - self.beta[i] * u0[i];
            x[n + i - 1] = psi - psi0;
            sens[n + i - 1][i] = -self.beta[i];
            sens[n + i - 1][0] += self.beta[0];
        }
        (x, sens)
    }

    /// Bending of tube 1 in its frame, (Σ w_j cos θ_j, Σ w_j sin θ_j)/ΣK over
    /// curved tubes, and the per-tube sin/cos it was built from.
    #[inline]
    fn bending(
        &self,
        seg: &Segment,
        inv_ksum: f64,
        x: &State,
    ) -> (f64, f64, [f64; MAX_TUBES], [f64; MAX_TUBES]) {
        let mut sn = [0.0; MAX_TUBES];
        let mut cs = [1.0; MAX_TUBES];
        let (mut wc, mut ws) = (0.0, 0.0);
        for j in 0..self.n {
            if seg.curved[j] {
                let (s, c) = self.theta(x, j).sin_cos();
                sn[j] = s;
                cs[j] = c;
                wc += self.w[j] * c;
                ws += self.w[j] * s;
            }
        }
        (wc * inv_ksum, ws * inv_ksum, sn, cs)
    }

    /// Torsion right-hand side, and with `sens` its action on the sensitivities.
    #[inline]
    fn rhs(
        &self,
        seg: &Segment,
        inv_ksum: f64,
        x: &State,
        sens: Option<(&Sens, &mut Sens)>,
    ) -> State {
        let n = self.n;
        let mut dx = [0.0; MAXD];
        let (ux, uy, sn, cs) = self.bending(seg, inv_ksum, x);
        // u_iz' = (K_i κ_i/(k_i ΣK)) Σ_j K_j κ_j sin(θ_i − θ_j) = gain_i (s_i·Wc − c_i·Ws).
        let (wc, ws) = (ux, uy); // already divided by ΣK
        let mut coef = [0.0; MAX_TUBES];
        for i in 0..n {
            if seg.curved[i] {
                coef[i] = self.gain[i];
                dx[i] = coef[i] * (sn[i] * wc - cs[i] * ws);
            }
        }
        for i in 1..n {
            if seg.present[i] {
                dx[n + i - 1] = x[i] - x[0];
            }
        }
        if let Some((s, ds)) = sens {
            let m = n; // columns
            for row in ds.iter_mut().take(self.dim()) {
                *row = [0.0; MAX_TUBES];
            }
            for i in 0..n {
                if !seg.curved[i] {
                    continue;
                }
                // ∂u_iz'/∂θ_j, j ≥ 1 curved.
                for j in 1..n {
                    if !seg.curved[j] {
                        continue;
                    }
                    let a = if j == i {
                        coef[i] * (cs[i] * wc + sn[i] * ws - self.w[i] * inv_ksum)
                    } else {
                        -coef[i] * self.w[j] * inv_ksum * (sn[i] * sn[j] + cs[i] * cs[j])
                    };
                    let srow = &s[n + j - 1];
                    for c in 0..m {
                        ds[i][c] += a * srow[c];
                    }
                }
            }
            for i in 1..n {
                if seg.present[i] {
                    for c in 0..m {
                        ds[n + i - 1][c] = s[i][c] - s[0][c];
                    }
                }
            }
        }
        dx
    }

    /// Integrates the torsion states and their sensitivities to u0 over all
    /// segments (the no-sensitivity pass is part of `integrate_full`).
    fn shoot(&self, u0: &[f64; MAX_TUBES]) -> (State, Sens) {
        let (mut x, mut s) = self.initial(u0);
        let d = self.dim();
        let n = self.n;
        for k in 0..self.nseg {
            let seg = &self.segs[k];
            let iks = self.inv_ksum[k];
            if !seg.any_curved {
                // u_z constant, θ linear: exact.
                for i in 1..n {
                    if seg.present[i] {
                        x[n + i - 1] += seg.len * (x[i] - x[0]);
                        for c in 0..n {
                            s[n + i - 1][c] += seg.len * (s[i][c] - s[0][c]);
                        }
                    }
                }
                continue;
            }
            let h = seg.len / seg.steps as f64;
            let mut k1s = [[0.0; MAX_TUBES]; MAXD];
            let mut k2s = k1s;
            let mut k3s = k1s;
            let mut k4s = k1s;
            for _ in 0..seg.steps {
                let k1 = self.rhs(seg, iks, &x, Some((&s, &mut k1s)));
                let (x2, s2) = axpy(&x, &s, &k1, &k1s, 0.5 * h, d, n);
                let k2 = self.rhs(seg, iks, &x2, Some((&s2, &mut k2s)));
                let (x3, s3) = axpy(&x, &s, &k2, &k2s, 0.5 * h, d, n);
                let k3 = self.rhs(seg, iks, &x3, Some((&s3, &mut k3s)));
                let (x4, s4) = axpy(&x, &s, &k3, &k3s, h, d, n);
                let k4 = self.rhs(seg, iks, &x4, Some((&s4, &mut k4s)));
                for r in 0..d {
                    x[r] += h / 6.0 * (k1[r] + 2.0 * k2[r] + 2.0 * k3[r] + k4[r]);
                    for c in 0..n {
                        s[r][c] +=
                            h / 6.0 * (k1s[r][c] + 2.0 * k2s[r][c] + 2.0 * k3s[r][c] + k4s[r][c]);
                    }
                }
            }
        }
        (x, s)
    }

    /// Integrates torsion, frame and position from the converged u0,
    /// optionally recording backbone samples every `spacing` metres.
    fn integrate_full(
        &self,
        u0: &[f64; MAX_TUBES],
        max_step: f64,
        spacing: Option<f64>,
        out: &mut Vec<BackbonePoint>,
    ) -> (Vector3<f64>, Matrix3<f64>, State) {
        let (mut x, _) = self.initial(u0);
        let d = self.dim();
        let psi0 = self.alpha[0] - self.beta[0] * u0[0];
        let mut r = rot_z(psi0);
        let mut p = Vector3::zeros();
        let mut s_now = 0.0;
        let sample = |s_m: f64, x: &State, p: Vector3<f64>, r: Matrix3<f64>| {
            let mut uz = [0.0; MAX_TUBES];
            let mut tw = [0.0; MAX_TUBES];
            for i in 0..self.n {
                uz[i] = x[i];
                tw[i] = self.theta(x, i);
            }
            BackbonePoint {
                s_m,
                position_m: p,
                frame: r,
                uz_per_m: uz,
                twist_rad: tw,
            }
        };
        if spacing.is_some() {
            out.push(sample(0.0, &x, p, r));
        }
        let mut next_sample = spacing.unwrap_or(f64::INFINITY);
        for k in 0..self.nseg {
            let seg = self.segs[k];
            let iks = self.inv_ksum[k];
            let seg_end = seg.start + seg.len;
            // Pieces end at each sample point inside the segment and at its end.
            while s_now < seg_end - 1e-15 {
                let at_sample = next_sample < seg_end - 1e-12;
                let piece_end = if at_sample { next_sample } else { seg_end };
                let len = piece_end - s_now;
                if seg.any_curved {
                    let steps = ((len / max_step).ceil() as usize).max(1);
                    let h = len / steps as f64;
                    for _ in 0..steps {
                        full_rk4_step(self, &seg, iks, &mut x, &mut r, &mut p, h, d);
                    }
                } else {
                    // Straight: rotate about the tangent, advance along it.
                    let n = self.n;
                    p += r.column(2) * len;
                    r *= rot_z(x[0] * len);
                    for i in 1..n {
                        if seg.present[i] {
                            x[n + i - 1] += len * (x[i] - x[0]);
                        }
                    }
                }
                s_now = piece_end;
                if at_sample {
                    out.push(sample(s_now, &x, p, r));
                    next_sample += spacing.unwrap_or(f64::INFINITY);
                }
            }
        }
        if spacing.is_some() && out.last().is_some_and(|b| b.s_m < s_now - 1e-12) {
            out.push(sample(s_now, &x, p, orthonormalize(&r)));
        }
        (p, orthonormalize(&r), x)
    }
}

/// x + a·k (torsion state) and S + a·kS (sensitivities).
#[inline]
fn axpy(x: &State, s: &Sens, k: &State, ks: &Sens, a: f64, d: usize, n: usize) -> (State, Sens) {
    let mut xo = *x;
    let mut so = *s;
    for r in 0..d {
        xo[r] += a * k[r];
        for c in 0..n {
            so[r][c] += a * ks[r][c];
        }
    }
    (xo, so)
}

#[inline]
fn add(x: &State, k: &State, a: f64, d: usize) -> State {
    let mut xo = *x;
    for r in 0..d {
        xo[r] += a * k[r];
    }
    xo
}

fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

fn hat(u: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -u.z, u.y, u.z, 0.0, -u.x, -u.y, u.x, 0.0)
}

/// Nearest rotation (removes the O(h⁴) drift of RK4 on SO(3)).
fn orthonormalize(r: &Matrix3<f64>) -> Matrix3<f64> {
    let x = r.column(0).normalize();
    let z0 = r.column(2);
    let y = z0.cross(&x).normalize();
    let z = x.cross(&y);
    Matrix3::from_columns(&[x, y, z])
}

/// One RK4 step of torsion + frame + position.
#[allow(clippy::too_many_arguments)]
#[inline]
fn full_rk4_step(
    st: &Setup,
    seg: &Segment,
    iks: f64,
    x: &mut State,
    r: &mut Matrix3<f64>,
    p: &mut Vector3<f64>,
    h: f64,
    d: usize,
) {
    let deriv = |x: &State, r: &Matrix3<f64>| {
        let dx = st.rhs(seg, iks, x, None);
        let (ux, uy, _, _) = st.bending(seg, iks, x);
        let u = Vector3::new(ux, uy, x[0]);
        (dx, r * hat(&u), r.column(2).into_owned())
    };
    let (k1, r1, p1) = deriv(x, r);
    let x2 = add(x, &k1, 0.5 * h, d);
    let (k2, r2, p2) = deriv(&x2, &(*r + r1 * (0.5 * h)));
    let x3 = add(x, &k2, 0.5 * h, d);
    let (k3, r3, p3) = deriv(&x3, &(*r + r2 * (0.5 * h)));
    let x4 = add(x, &k3, h, d);
    let (k4, r4, p4) = deriv(&x4, &(*r + r3 * h));
    for i in 0..d {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    *r += (r1 + r2 * 2.0 + r3 * 2.0 + r4) * (h / 6.0);
    *p += (p1 + p2 * 2.0 + p3 * 2.0 + p4) * (h / 6.0);
}

/// Solves J Δ = b for n ≤ 4 by Gaussian elimination with partial pivoting.
fn solve_small(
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

fn max_abs(r: &[f64; MAX_TUBES], n: usize) -> f64 {
    r[..n].iter().fold(0.0, |m, v| m.max(v.abs()))
}

impl FkSolver {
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
    /// Damped Newton on the shooting residual u_iz(end_i). Each trial point
    /// is integrated once with frame and position but without
    /// sensitivities; only if it is not yet converged are the sensitivities
    /// (the exact Jacobian) computed there for the next step. The reported
    /// Jacobian is therefore the one at the last Newton iterate.
    pub fn solve_from(
        &self,
        robot: &Robot,
        q: &Joints,
        uz0_guess: Option<&[f64]>,
    ) -> Result<FkSolution, ModelError> {
        if !(self.max_step_m > 0.0 && self.tolerance_per_m > 0.0) {
            return Err(ModelError::Joints(
                "solver step and tolerance must be positive".into(),
            ));
        }
        let setup = Setup::new(robot, q, self.max_step_m)?;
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
        let (x, mut j) = sens_jacobian(&u);
        let mut r = residual(&x);
        let mut norm = max_abs(&r, n);
        let (mut tip, mut frame) = (Vector3::zeros(), Matrix3::identity());
        if norm <= self.tolerance_per_m {
            (tip, frame, _) = setup.integrate_full(&u, self.max_step_m, None, &mut none);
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
            // Backtracking: accept the first step length that reduces the residual.
            let mut t = 1.0;
            loop {
                let mut trial = u;
                for i in 0..n {
                    trial[i] += t * delta[i];
                }
                let (tp, tf, tx) = setup.integrate_full(&trial, self.max_step_m, None, &mut none);
                let rt = residual(&tx);
                let nt = max_abs(&rt, n);
                if nt.is_finite() && (nt < norm || t < 1e-3) {
                    u = trial;
                    r = rt;
                    norm = nt;
                    tip = tp;
                    frame = tf;
                    break;
                }
                t *= 0.5;
            }
            if norm > self.tolerance_per_m {
                j = sens_jacobian(&u).1;
            }
        }
        Ok(FkSolution {
            tip_m: tip,
            frame,
            uz0_per_m: u[..n].to_vec(),
            iterations: it,
            residual_per_m: norm,
            jacobian: (0..n).map(|r| j[r][..n].to_vec()).collect(),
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
        let setup = Setup::new(robot, q, self.max_step_m)?;
        let mut u = [0.0; MAX_TUBES];
        u[..setup.n].copy_from_slice(&solution.uz0_per_m);
        let mut out = Vec::new();
        setup.integrate_full(&u, self.max_step_m, Some(spacing_m), &mut out);
        Ok(out)
    }
}
