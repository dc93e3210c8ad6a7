//! Identification of the paper robot's offsets, curvatures and stiffness
//! ratios from 60 designed poses (0.04 mm tracker noise) on a seeded true
//! robot: target ≤ 5 s per identification, one core.

use criterion::{criterion_group, criterion_main, Criterion};
use ctcr_level2::{
    design, identify, perturbed_robot, simulate_poses, DesignOptions, IdentifyOptions, ParamSet,
    Perturbation,
};
use ctcr_model::Robot;

fn bench(c: &mut Criterion) {
    let nominal = Robot::paper();
    let truth = perturbed_robot(&nominal, &Perturbation::default(), 11);
    let set = ParamSet::parse("offsets,curvatures,stiffness", &nominal).unwrap();
    let d = design(&nominal, &set, 60, &DesignOptions::default()).unwrap();
    let poses = simulate_poses(&truth, &d.configs, 0.04, 111).unwrap();
    let mut group = c.benchmark_group("level2");
    group.sample_size(10);
    group.bench_function("identify 8 parameters from 60 poses (paper robot)", |b| {
        b.iter(|| identify(&nominal, &set, &poses, &IdentifyOptions::default()).unwrap())
    });
    let defaults = ParamSet::parse("offsets,curvatures", &nominal).unwrap();
    group.bench_function("identify 6 parameters (default) from 60 poses", |b| {
        b.iter(|| identify(&nominal, &defaults, &poses, &IdentifyOptions::default()).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
