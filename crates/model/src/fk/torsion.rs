//! Integration along s: the torsion states with their variational
//! sensitivities (for Newton), and torsion, frame and position together for
//! the converged solution and its backbone samples.

use nalgebra::{Matrix3, Vector3};

use super::segments::{Segment, Setup};
use super::{BackbonePoint, Sens, State, MAXD};
use crate::robot::MAX_TUBES;

/// Bending of tube 1 in its frame and the per-tube sin θ_j and cos θ_j it
/// was built from ([`Setup::bending`]).
type Bending = (f64, f64, [f64; MAX_TUBES], [f64; MAX_TUBES]);

impl Setup {
    /// Bending of tube 1 in its frame, (Σ w_j cos θ_j, Σ w_j sin θ_j)/ΣK over
    /// curved tubes, and the per-tube sin/cos it was built from.
    #[inline]
    pub(super) fn bending(&self, seg: &Segment, inv_ksum: f64, x: &State) -> Bending {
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
    pub(super) fn rhs(
        &self,
        seg: &Segment,
        inv_ksum: f64,
        x: &State,
        sens: Option<(&Sens, &mut Sens)>,
    ) -> State {
        self.rhs_bent(seg, inv_ksum, x, sens, &self.bending(seg, inv_ksum, x))
    }

    /// [`Setup::rhs`] from the bending at `x`, for a caller that needs the
    /// bending too (the full integration: its frame turns with it), so that
    /// the tubes' sines and cosines, most of the cost, are taken once.
    #[inline]
    pub(super) fn rhs_bent(
        &self,
        seg: &Segment,
        inv_ksum: f64,
        x: &State,
        sens: Option<(&Sens, &mut Sens)>,
        bending: &Bending,
    ) -> State {
        let n = self.n;
        let mut dx = [0.0; MAXD];
        let (ux, uy, sn, cs) = *bending;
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
            // Rows and columns over the whole fixed-size arrays, as in
            // `axpy`: past the state dimension and tube count all are zero.
            *ds = [[0.0; MAX_TUBES]; MAXD];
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
                    for (d, s) in ds[i].iter_mut().zip(&s[n + j - 1]) {
                        *d += a * s;
                    }
                }
            }
            for i in 1..n {
                if seg.present[i] {
                    for c in 0..MAX_TUBES {
                        ds[n + i - 1][c] = s[i][c] - s[0][c];
                    }
                }
            }
        }
        dx
    }

    /// Integrates the torsion states and their sensitivities to u0 over all
    /// segments (the no-sensitivity pass is part of `integrate_full`).
    pub(super) fn shoot(&self, u0: &[f64; MAX_TUBES]) -> (State, Sens) {
        let (mut x, mut s) = self.initial(u0);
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
                let (x2, s2) = axpy(&x, &s, &k1, &k1s, 0.5 * h);
                let k2 = self.rhs(seg, iks, &x2, Some((&s2, &mut k2s)));
                let (x3, s3) = axpy(&x, &s, &k2, &k2s, 0.5 * h);
                let k3 = self.rhs(seg, iks, &x3, Some((&s3, &mut k3s)));
                let (x4, s4) = axpy(&x, &s, &k3, &k3s, h);
                let k4 = self.rhs(seg, iks, &x4, Some((&s4, &mut k4s)));
                // Over the whole arrays, as in `axpy`.
                for r in 0..MAXD {
                    x[r] += h / 6.0 * (k1[r] + 2.0 * k2[r] + 2.0 * k3[r] + k4[r]);
                    for c in 0..MAX_TUBES {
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
    pub(super) fn integrate_full(
        &self,
        u0: &[f64; MAX_TUBES],
        spacing: Option<f64>,
        out: &mut Vec<BackbonePoint>,
    ) -> (Vector3<f64>, Matrix3<f64>, State) {
        let (x, _) = self.initial(u0);
        let psi0 = self.alpha[0] - self.beta[0] * u0[0];
        let mut body = Body {
            x,
            r: rot_z(psi0),
            p: Vector3::zeros(),
        };
        let mut s_now = 0.0;
        let sample = |s_m: f64, b: &Body| {
            let mut uz = [0.0; MAX_TUBES];
            let mut tw = [0.0; MAX_TUBES];
            for i in 0..self.n {
                uz[i] = b.x[i];
                tw[i] = self.theta(&b.x, i);
            }
            BackbonePoint {
                s_m,
                position_m: b.p,
                frame: b.r,
                uz_per_m: uz,
                twist_rad: tw,
            }
        };
        if spacing.is_some() {
            out.push(sample(0.0, &body));
        }
        let mut next_sample = spacing.unwrap_or(f64::INFINITY);
        let n = self.n;
        for k in 0..self.nseg {
            let seg = self.segs[k];
            let iks = self.inv_ksum[k];
            let seg_end = seg.start + seg.len;
            if seg.any_curved {
                // The steps of the shooting integration, so that the tip
                // (and its error) is the same with and without backbone
                // samples; a sample between two steps is a side step from
                // the last one.
                let h = seg.len / seg.steps as f64;
                for step in 0..seg.steps {
                    let step_end = if step + 1 == seg.steps {
                        seg_end
                    } else {
                        seg.start + (step + 1) as f64 * h
                    };
                    while next_sample < step_end - 1e-12 {
                        let mut side = body;
                        let hs = next_sample - s_now;
                        if hs > 0.0 {
                            full_rk4_step(self, &seg, iks, &mut side, hs);
                        }
                        out.push(sample(next_sample, &side));
                        next_sample += spacing.unwrap_or(f64::INFINITY);
                    }
                    full_rk4_step(self, &seg, iks, &mut body, step_end - s_now);
                    s_now = step_end;
                }
            } else {
                // Straight: rotate about the tangent, advance along it
                // (closed form, so pieces may end at the samples).
                while s_now < seg_end - 1e-15 {
                    let at_sample = next_sample < seg_end - 1e-12;
                    let piece_end = if at_sample { next_sample } else { seg_end };
                    let len = piece_end - s_now;
                    let Body { x, r, p } = &mut body;
                    *p += r.column(2) * len;
                    *r *= rot_z(x[0] * len);
                    for i in 1..n {
                        if seg.present[i] {
                            x[n + i - 1] += len * (x[i] - x[0]);
                        }
                    }
                    s_now = piece_end;
                    if at_sample {
                        out.push(sample(s_now, &body));
                        next_sample += spacing.unwrap_or(f64::INFINITY);
                    }
                }
            }
            // A sample at the segment's end.
            if (next_sample - s_now).abs() <= 1e-12 {
                out.push(sample(s_now, &body));
                next_sample += spacing.unwrap_or(f64::INFINITY);
            }
        }
        let Body { x, r, p } = body;
        if spacing.is_some() && out.last().is_some_and(|b| b.s_m < s_now - 1e-12) {
            let end = Body {
                x,
                r: orthonormalize(&r),
                p,
            };
            out.push(sample(s_now, &end));
        }
        (p, orthonormalize(&r), x)
    }
}

/// x + a·k (torsion state) and S + a·kS (sensitivities), over the whole
/// fixed-size arrays: the entries past the robot's state dimension and tube
/// count are zero in all of them (and stay so), and loops of a size known
/// at compile time unroll and vectorise where loops to d and n did not.
#[inline]
fn axpy(x: &State, s: &Sens, k: &State, ks: &Sens, a: f64) -> (State, Sens) {
    let mut so = *s;
    for (row, krow) in so.iter_mut().zip(ks) {
        for (v, kv) in row.iter_mut().zip(krow) {
            *v += a * kv;
        }
    }
    (add(x, k, a), so)
}

/// x + a·k (torsion state), over the whole array as [`axpy`].
#[inline]
fn add(x: &State, k: &State, a: f64) -> State {
    let mut xo = *x;
    for (xo, k) in xo.iter_mut().zip(k) {
        *xo += a * k;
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

/// What the full integration carries along the backbone: the torsion
/// state, the material frame and the position.
#[derive(Clone, Copy)]
struct Body {
    /// Torsion state (u_z and twist angles).
    x: State,
    /// Frame R(s).
    r: Matrix3<f64>,
    /// Position p(s) (m).
    p: Vector3<f64>,
}

/// One RK4 step of length `h` of torsion + frame + position of `body`, in
/// segment `seg` (1 / Σ stiffness `iks`).
#[inline]
fn full_rk4_step(st: &Setup, seg: &Segment, iks: f64, body: &mut Body, h: f64) {
    let Body { x, r, p } = body;
    let deriv = |x: &State, r: &Matrix3<f64>| {
        let bending = st.bending(seg, iks, x);
        let dx = st.rhs_bent(seg, iks, x, None, &bending);
        let u = Vector3::new(bending.0, bending.1, x[0]);
        (dx, r * hat(&u), r.column(2).into_owned())
    };
    let (k1, r1, p1) = deriv(x, r);
    let x2 = add(x, &k1, 0.5 * h);
    let (k2, r2, p2) = deriv(&x2, &(*r + r1 * (0.5 * h)));
    let x3 = add(x, &k2, 0.5 * h);
    let (k3, r3, p3) = deriv(&x3, &(*r + r2 * (0.5 * h)));
    let x4 = add(x, &k3, h);
    let (k4, r4, p4) = deriv(&x4, &(*r + r3 * h));
    for i in 0..MAXD {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    *r += (r1 + r2 * 2.0 + r3 * 2.0 + r4) * (h / 6.0);
    *p += (p1 + p2 * 2.0 + p3 * 2.0 + p4) * (h / 6.0);
}
