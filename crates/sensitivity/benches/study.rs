//! One configuration of the Fig. 3 study with 1000 base samples (8000 model
//! solves, warm-started from the nominal, in parallel). The paper's study is
//! 100 of these (20 configurations × 5000 samples): target ≤ 60 s in all.

use criterion::{criterion_group, criterion_main, Criterion};
use ctcr_sensitivity::study::{run, StudySettings};

fn bench(c: &mut Criterion) {
    let robot = ctcr_model::Robot::paper();
    let s = StudySettings {
        configs: 1,
        samples: 1000,
        resamples: 100,
        ..StudySettings::default()
    };
    c.bench_function("sensitivity: 1 config x 1000 samples (8000 solves)", |b| {
        b.iter(|| run(&robot, &s, &|_| {}).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
