//! Forward kinematics of the paper robot at random feasible configurations:
//! cold solves (target ≤ 100 µs median) and solves warm-started from a
//! configuration 1° / 1 mm away (target ≤ 30 µs), one core.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use ctcr_model::{FkSolver, Joints, Robot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn configs(robot: &Robot, n: usize) -> Vec<Joints> {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    (0..n)
        .map(|_| {
            let u: Vec<f64> = (0..2 * robot.len()).map(|_| rng.gen()).collect();
            Joints::feasible_from_unit(robot, &u)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let robot = Robot::paper();
    let solver = FkSolver::default();
    let qs = configs(&robot, 256);
    let mut k = 0;
    c.bench_function("fk cold (paper robot, random config)", |b| {
        b.iter(|| {
            k = (k + 1) % qs.len();
            solver.solve(&robot, black_box(&qs[k])).unwrap()
        })
    });
    // Nearby: every α +1°, and β moved 1 mm outward where that stays feasible.
    let near: Vec<(Joints, Vec<f64>)> = qs
        .iter()
        .map(|q| {
            let base = solver.solve(&robot, q).unwrap();
            let mut p = q.clone();
            p.alpha_rad.iter_mut().for_each(|a| *a += 1f64.to_radians());
            p.beta_m[2] -= 1e-3;
            p.beta_m[1] -= 1e-3;
            p.beta_m[0] -= 1e-3;
            (p, base.uz0_per_m)
        })
        .collect();
    c.bench_function("fk warm from 1 deg / 1 mm away", |b| {
        b.iter(|| {
            k = (k + 1) % near.len();
            let (q, g) = &near[k];
            solver.solve_from(&robot, black_box(q), Some(g)).unwrap()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
