//! Writes a poses.csv tracked on a seeded true robot (the paper robot with
//! κ ±5 %, E ±10 %, β offsets ±2 mm, straight lengths ±1 mm) at a design of
//! N configurations, and the true robot next to it:
//! `cargo run --release -p ctcr-level2 --example simulate_poses -- OUT.csv [N] [SEED] [NOISE_MM]`
//! writes OUT.csv and OUT.csv.truth.toml.
use ctcr_level2::*;
use ctcr_model::Robot;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .expect("usage: simulate_poses OUT.csv [N] [SEED] [NOISE_MM]");
    let count: usize = args.get(2).map_or(60, |v| v.parse().expect("N"));
    let seed: u64 = args.get(3).map_or(1, |v| v.parse().expect("SEED"));
    let noise: f64 = args.get(4).map_or(0.04, |v| v.parse().expect("NOISE_MM"));
    let nominal = Robot::paper();
    let truth = perturbed_robot(&nominal, &Perturbation::default(), seed);
    let set = ParamSet::parse("offsets,curvatures,stiffness", &nominal).unwrap();
    let d = design(&nominal, &set, count, &DesignOptions::default()).unwrap();
    let poses = simulate_poses(&truth, &d.configs, noise, seed + 1).unwrap();
    write_poses(std::fs::File::create(out).unwrap(), &poses).unwrap();
    std::fs::write(format!("{out}.truth.toml"), truth.to_toml_string()).unwrap();
}
