//! The checks that must hold for the torsionally compliant model
//! (Rucker, Webster et al. 2010; see docs/architecture.md), and agreement with an independent,
//! adaptive high-accuracy implementation written here from the equations.

mod common;

use common::{fine_solver, random_config, step_study_robots};
use ctcr_model::{FkSolver, Joints, Robot, Tube};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn torque_balance_holds_along_the_whole_backbone() {
    let robot = Robot::paper();
    // The balance is checked to 1e-9 of the torques: integrate far finer
    // than that (the default tolerance is tested on its own below).
    let solver = FkSolver {
        tolerance_mm: 1e-9,
        ..FkSolver::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..20 {
        let q = random_config(&robot, &mut rng);
        let sol = solver.solve(&robot, &q).unwrap();
        let bb = solver.backbone(&robot, &q, &sol, 2e-3).unwrap();
        let k: Vec<f64> = robot
            .tubes
            .iter()
            .map(|t| t.torsional_stiffness())
            .collect();
        let ends: Vec<f64> = (0..3)
            .map(|i| q.beta_m[i] + robot.tubes[i].length_m())
            .collect();
        let scale: f64 = k
            .iter()
            .zip(&sol.uz0_per_m)
            .map(|(k, u)| (k * u).abs())
            .sum::<f64>()
            .max(1e-12);
        for p in &bb {
            let total: f64 = (0..3)
                .filter(|&i| p.s_m < ends[i] - 1e-9)
                .map(|i| k[i] * p.uz_per_m[i])
                .sum();
            // k u_z ~ 1e-3 N m at 1 /m: 1e-15 N m is round-off.
            assert!(
                total.abs() < 1e-15 + 1e-9 * scale,
                "Σ k u_z = {total} at s = {}",
                p.s_m
            );
        }
    }
}

/// Tip of aligned tubes (θ ≡ 0) in closed form: piecewise circular arcs of
/// curvature Σ K_j κ_j / Σ K_j (curved tubes over present tubes) in the y-z plane.
fn aligned_tip(robot: &Robot, q: &Joints) -> Vector3<f64> {
    let n = robot.len();
    let mut cuts = vec![0.0];
    for i in 0..n {
        for c in [
            q.beta_m[i] + robot.tubes[i].straight_m,
            q.beta_m[i] + robot.tubes[i].length_m(),
        ] {
            if c > 0.0 {
                cuts.push(c);
            }
        }
    }
    cuts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let (mut y, mut z, mut ang) = (0.0, 0.0, 0.0f64);
    for w in cuts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b - a < 1e-15 {
            continue;
        }
        let mid = 0.5 * (a + b);
        let (mut kk, mut kb) = (0.0, 0.0);
        for (i, t) in robot.tubes.iter().enumerate() {
            if mid < q.beta_m[i] + t.length_m() {
                kb += t.bending_stiffness();
                if mid > q.beta_m[i] + t.straight_m {
                    kk += t.bending_stiffness() * t.kappa_per_m;
                }
            }
        }
        let kappa = kk / kb;
        let len = b - a;
        // Arc in the local frame: forward sin(κl)/κ, sideways (toward −y) (1 − cos κl)/κ.
        let (fwd, side) = if kappa.abs() < 1e-12 {
            (len, 0.0)
        } else {
            (
                (kappa * len).sin() / kappa,
                (1.0 - (kappa * len).cos()) / kappa,
            )
        };
        z += fwd * ang.cos() - side * ang.sin();
        y -= fwd * ang.sin() + side * ang.cos();
        ang += kappa * len;
    }
    Vector3::new(0.0, y, z)
}

#[test]
fn aligned_tubes_follow_the_closed_form_circular_arcs() {
    let robot = Robot::paper();
    // Checked to 1 nm: integrate to 0.01 nm.
    let solver = FkSolver {
        tolerance_mm: 1e-8,
        ..FkSolver::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..20 {
        let mut q = random_config(&robot, &mut rng);
        let a = rng.gen_range(-3.0..3.0);
        q.alpha_rad = vec![a; 3];
        let sol = solver.solve(&robot, &q).unwrap();
        let (s, c) = f64::sin_cos(a);
        let rz = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let expect = rz * aligned_tip(&robot, &q);
        assert!(
            (sol.tip_m - expect).norm() < 1e-9,
            "{} vs {}",
            sol.tip_m,
            expect
        );
        assert!(
            sol.uz0_per_m.iter().all(|u| u.abs() < 1e-12),
            "aligned tubes do not twist"
        );
    }
}

#[test]
fn two_fully_overlapping_curved_tubes_obey_the_pendulum_equation() {
    // θ'' = c sin θ with c = K1K2κ1κ2/(K1+K2)·(1/k1+1/k2): its first integral
    // ½ θ'² + c cos θ is constant along s.
    let tube = |od: f64, id: f64, kappa: f64| Tube {
        od_m: od,
        id_m: id,
        straight_m: 0.0,
        curved_m: 0.08,
        kappa_per_m: kappa,
        youngs_pa: 50e9,
        poisson: 0.3,
        beta_offset_m: 0.0,
    };
    let robot = Robot {
        name: "two".into(),
        tubes: vec![tube(1.0e-3, 0.8e-3, 12.0), tube(1.4e-3, 1.1e-3, 8.0)],
    };
    let q = Joints {
        alpha_rad: vec![0.0, 2.0],
        beta_m: vec![0.0, 0.0],
    };
    // The first integral is checked to 1e-9 c: integrate far finer.
    let solver = FkSolver {
        tolerance_mm: 1e-9,
        ..FkSolver::default()
    };
    let sol = solver.solve(&robot, &q).unwrap();
    let (t1, t2) = (robot.tubes[0], robot.tubes[1]);
    let (k1, k2) = (t1.bending_stiffness(), t2.bending_stiffness());
    let c = k1 * k2 * t1.kappa_per_m * t2.kappa_per_m / (k1 + k2)
        * (1.0 / t1.torsional_stiffness() + 1.0 / t2.torsional_stiffness());
    let bb = solver.backbone(&robot, &q, &sol, 1e-3).unwrap();
    let energy = |p: &ctcr_model::BackbonePoint| {
        let dtheta = p.uz_per_m[1] - p.uz_per_m[0];
        0.5 * dtheta * dtheta + c * p.twist_rad[1].cos()
    };
    let e0 = energy(&bb[0]);
    let twist_range = bb.iter().map(|p| p.twist_rad[1]).fold(f64::MIN, f64::max)
        - bb.iter().map(|p| p.twist_rad[1]).fold(f64::MAX, f64::min);
    assert!(
        twist_range > 0.05,
        "the tubes must actually twist ({twist_range})"
    );
    for p in &bb {
        assert!(
            (energy(p) - e0).abs() < 1e-9 * c,
            "first integral drifts at s = {}",
            p.s_m
        );
    }
}

#[test]
fn negating_all_rotations_mirrors_the_tip_about_the_yz_plane() {
    let robot = Robot::paper();
    let solver = FkSolver::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..20 {
        let q = random_config(&robot, &mut rng);
        let mut m = q.clone();
        m.alpha_rad.iter_mut().for_each(|a| *a = -*a);
        let (a, b) = (
            solver.solve(&robot, &q).unwrap(),
            solver.solve(&robot, &m).unwrap(),
        );
        assert!((a.tip_m.x + b.tip_m.x).abs() < 1e-12);
        assert!((a.tip_m.y - b.tip_m.y).abs() < 1e-12 && (a.tip_m.z - b.tip_m.z).abs() < 1e-12);
    }
}

#[test]
fn the_tip_stays_within_the_tolerance_the_steps_are_chosen_for() {
    // The step rule's error law (C·L·(λh)⁴) against a 0.25 mm-step
    // solution, for the paper robot and for one three times as curved
    // (larger bending, torsional and twist rates), over four decades of
    // tolerance; both start from the fine solution's u_z(0), so a
    // multistable robot is compared on one branch.
    let fine = fine_solver();
    for (_, robot) in &step_study_robots() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let qs: Vec<Joints> = (0..25).map(|_| random_config(robot, &mut rng)).collect();
        let truth: Vec<_> = qs.iter().map(|q| fine.solve(robot, q).unwrap()).collect();
        for tolerance_mm in [1e-2, 1e-3, 1e-4, 1e-5] {
            let solver = FkSolver {
                tolerance_mm,
                ..FkSolver::default()
            };
            for (q, t) in qs.iter().zip(&truth) {
                let s = solver.solve_from(robot, q, Some(&t.uz0_per_m)).unwrap();
                let err_mm = (s.tip_m - t.tip_m).norm() * 1e3;
                assert!(
                    err_mm <= tolerance_mm,
                    "{}: tolerance {tolerance_mm:e} mm, tip error {err_mm:e} mm",
                    robot.name
                );
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Independent reference: full state (p, R, u_z, θ) with adaptive
// Dormand–Prince 5(4) integration at tight tolerance through every segment,
// and Newton with central-difference Jacobians on the shooting residual.

struct Reference<'a> {
    robot: &'a Robot,
    q: &'a Joints,
}

impl Reference<'_> {
    /// State: p(3), R(9, row-major), u_z(n), θ(n, θ_1 = 0 kept for simplicity).
    /// `s` is a point inside the current segment: which tubes are present
    /// and curved is constant there (stage points may touch its ends).
    fn deriv(&self, s: f64, y: &[f64]) -> Vec<f64> {
        let n = self.robot.len();
        let r = Matrix3::from_row_slice(&y[3..12]);
        let (mut kb, mut ux, mut uy) = (0.0, 0.0, 0.0);
        let present: Vec<bool> = (0..n)
            .map(|i| s < self.q.beta_m[i] + self.robot.tubes[i].length_m())
            .collect();
        let kappa: Vec<f64> = (0..n)
            .map(|i| {
                let t = &self.robot.tubes[i];
                if present[i] && s > self.q.beta_m[i] + t.straight_m {
                    t.kappa_per_m
                } else {
                    0.0
                }
            })
            .collect();
        for i in 0..n {
            if present[i] {
                let k = self.robot.tubes[i].bending_stiffness();
                kb += k;
                let th = y[12 + n + i];
                ux += k * kappa[i] * th.cos();
                uy += k * kappa[i] * th.sin();
            }
        }
        ux /= kb;
        uy /= kb;
        let u1 = Vector3::new(ux, uy, y[12]);
        let mut d = vec![0.0; y.len()];
        let dp = r.column(2);
        d[..3].copy_from_slice(dp.as_slice());
        let uhat = Matrix3::new(0.0, -u1.z, u1.y, u1.z, 0.0, -u1.x, -u1.y, u1.x, 0.0);
        let dr = r * uhat;
        for a in 0..3 {
            for b in 0..3 {
                d[3 + 3 * a + b] = dr[(a, b)];
            }
        }
        for i in 0..n {
            if !present[i] {
                continue;
            }
            let t = &self.robot.tubes[i];
            let th = y[12 + n + i];
            // tube i's curvature in its own frame: R_z(θ)ᵀ u_1xy
            let uiy = -th.sin() * ux + th.cos() * uy;
            d[12 + i] = -(t.bending_stiffness() / t.torsional_stiffness()) * kappa[i] * uiy;
            d[12 + n + i] = y[12 + i] - y[12];
        }
        d
    }

    fn initial(&self, u0: &[f64]) -> Vec<f64> {
        let n = self.robot.len();
        let psi: Vec<f64> = (0..n)
            .map(|i| self.q.alpha_rad[i] - self.q.beta_m[i] * u0[i])
            .collect();
        let (s, c) = psi[0].sin_cos();
        let r = [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0];
        let mut y = vec![0.0; 3];
        y.extend_from_slice(&r);
        y.extend_from_slice(u0);
        y.extend((0..n).map(|i| psi[i] - psi[0]));
        y
    }

    /// Adaptive Dormand–Prince from a to b (one segment).
    fn integrate(&self, y: &mut Vec<f64>, a: f64, b: f64) {
        let mid = 0.5 * (a + b);
        const A: [[f64; 6]; 7] = [
            [0.0; 6],
            [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
            [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
            [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
            [
                19372.0 / 6561.0,
                -25360.0 / 2187.0,
                64448.0 / 6561.0,
                -212.0 / 729.0,
                0.0,
                0.0,
            ],
            [
                9017.0 / 3168.0,
                -355.0 / 33.0,
                46732.0 / 5247.0,
                49.0 / 176.0,
                -5103.0 / 18656.0,
                0.0,
            ],
            [
                35.0 / 384.0,
                0.0,
                500.0 / 1113.0,
                125.0 / 192.0,
                -2187.0 / 6784.0,
                11.0 / 84.0,
            ],
        ];
        const E: [f64; 7] = [
            71.0 / 57600.0,
            0.0,
            -71.0 / 16695.0,
            71.0 / 1920.0,
            -17253.0 / 339200.0,
            22.0 / 525.0,
            -1.0 / 40.0,
        ];
        let mut s = a;
        let mut h = ((b - a) / 50.0).max(1e-9);
        while s < b - 1e-15 {
            h = h.min(b - s);
            let mut k: Vec<Vec<f64>> = Vec::with_capacity(7);
            for st in 0..7 {
                let mut yt = y.clone();
                for (j, kj) in k.iter().enumerate() {
                    for m in 0..y.len() {
                        yt[m] += h * A[st][j] * kj[m];
                    }
                }
                k.push(self.deriv(mid, &yt));
            }
            let mut err: f64 = 0.0;
            let mut ynew = y.clone();
            for m in 0..y.len() {
                let mut e = 0.0;
                for st in 0..7 {
                    ynew[m] += h * A[6].get(st).copied().unwrap_or(0.0) * k[st][m];
                    e += h * E[st] * k[st][m];
                }
                err = err.max(e.abs() / (1e-13 + 1e-12 * y[m].abs()));
            }
            if err <= 1.0 {
                s += h;
                *y = ynew;
            }
            h *= (0.9 * err.max(1e-10).powf(-0.2)).clamp(0.2, 5.0);
        }
    }

    fn run(&self, u0: &[f64]) -> Vec<f64> {
        let n = self.robot.len();
        let mut cuts = vec![0.0];
        for i in 0..n {
            let t = &self.robot.tubes[i];
            for c in [
                self.q.beta_m[i] + t.straight_m,
                self.q.beta_m[i] + t.length_m(),
            ] {
                if c > 0.0 {
                    cuts.push(c);
                }
            }
        }
        cuts.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let mut y = self.initial(u0);
        for w in cuts.windows(2) {
            if w[1] > w[0] {
                self.integrate(&mut y, w[0], w[1]);
            }
        }
        y
    }

    /// Residual: u_iz at each tube's end (frozen afterwards).
    fn residual(&self, u0: &[f64]) -> Vec<f64> {
        let n = self.robot.len();
        let y = self.run(u0);
        (0..n).map(|i| y[12 + i]).collect()
    }

    fn solve(&self) -> (Vector3<f64>, Vector3<f64>) {
        let n = self.robot.len();
        let mut u = vec![0.0; n];
        for _ in 0..30 {
            let r = self.residual(&u);
            if r.iter().all(|v| v.abs() < 1e-11) {
                break;
            }
            let mut j = nalgebra::DMatrix::zeros(n, n);
            for c in 0..n {
                let h = 1e-6;
                let mut up = u.clone();
                up[c] += h;
                let mut dn = u.clone();
                dn[c] -= h;
                let (rp, rm) = (self.residual(&up), self.residual(&dn));
                for rr in 0..n {
                    j[(rr, c)] = (rp[rr] - rm[rr]) / (2.0 * h);
                }
            }
            let d = j.lu().solve(&nalgebra::DVector::from_vec(r)).unwrap();
            for c in 0..n {
                u[c] -= d[c];
            }
        }
        let y = self.run(&u);
        let r = Matrix3::from_row_slice(&y[3..12]);
        (Vector3::new(y[0], y[1], y[2]), r.column(2).normalize())
    }
}

#[test]
fn fast_path_agrees_with_an_adaptive_high_accuracy_reference_to_a_micrometre() {
    let robot = Robot::paper();
    let solver = FkSolver::default();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..12 {
        let q = random_config(&robot, &mut rng);
        let fast = solver.solve(&robot, &q).unwrap();
        let (tip, tangent) = Reference {
            robot: &robot,
            q: &q,
        }
        .solve();
        let dp = (fast.tip_m - tip).norm();
        let dt = (fast.tangent() - tangent).norm();
        assert!(dp < 1e-6, "tip differs by {dp:e} m");
        assert!(dt < 1e-6, "tangent differs by {dt:e}");
    }
}

#[test]
fn joint_constraint_violations_name_the_violated_constraint() {
    let robot = Robot::paper();
    let solver = FkSolver::default();
    let cases = [
        (vec![-0.30, -0.35, -0.10], "β_1 ≤ β_2"),
        (vec![-0.30, -0.15, 0.001], "base plate"),
        (vec![-0.45, -0.05, -0.10], "β_2 + L_2 ≤ β_1 + L_1"),
        (vec![-0.60, -0.50, -0.10], "behind the base plate"),
    ];
    for (beta, needle) in cases {
        let q = Joints {
            alpha_rad: vec![0.0; 3],
            beta_m: beta,
        };
        let e = solver.solve(&robot, &q).unwrap_err().to_string();
        assert!(e.contains(needle), "expected '{needle}' in: {e}");
    }
}

#[test]
fn invalid_robots_are_rejected_with_the_reason() {
    let base = ctcr_model::PAPER_ROBOT_TOML;
    let cases = [
        (base.replacen("od_mm = 1.14", "od_mm = 0.5", 1), "od > id"),
        (
            base.replacen("od_mm = 1.14", "od_mm = 1.5", 1),
            "does not fit inside",
        ),
        (
            base.replacen("poisson = 0.3", "poisson = 0.5", 1),
            "Poisson",
        ),
        (
            base.replacen("youngs_gpa = 50.0", "youngs_gpa = -1.0", 1),
            "Young",
        ),
        (
            base.replacen("curved_mm = 66.0", "curved_mm = -66.0", 1),
            "lengths",
        ),
        ("name = 'x'\n".to_string(), "robot file"),
        (
            base.replacen("straight_mm = 439.0", "straight_mm = 43900000.0", 1),
            "longer than 10 m",
        ),
        (
            base.replacen("kappa_per_m = 9.53", "kappa_per_m = 95300", 1),
            "tighter than",
        ),
    ];
    for (text, needle) in cases {
        let e = Robot::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.contains(needle), "expected '{needle}' in: {e}");
    }
}

#[test]
fn unit_samples_map_to_feasible_configurations_at_the_corners_too() {
    let robot = Robot::paper();
    for corner in 0..64u32 {
        let u: Vec<f64> = (0..6)
            .map(|k| if corner >> k & 1 == 1 { 0.999_999 } else { 0.0 })
            .collect();
        let q = Joints::feasible_from_unit(&robot, &u);
        robot
            .check_joints(&q)
            .unwrap_or_else(|e| panic!("corner {corner}: {e}"));
    }
}
