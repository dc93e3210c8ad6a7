//! Per-tube statistics of `ctcr run` on the simulated bench over seeds:
//! `cargo run --release -p ctcr-bench --example seeds -- inductive 20`.
use rayon::prelude::*;
use std::sync::atomic::AtomicBool;

fn main() {
    let kind: ctcr_sensors::SensorKind = std::env::args()
        .nth(1)
        .unwrap_or("inductive".into())
        .parse()
        .unwrap();
    let n: u64 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let robot = ctcr_model::Robot::paper();
    let t = std::time::Instant::now();
    let runs: Vec<Vec<(f64, f64, f64)>> = (0..n)
        .into_par_iter()
        .map(|seed| {
            let cfg = ctcr_sim::bench::BenchConfig {
                sensor: kind,
                seed,
                ..Default::default()
            };
            let dir = tempdir(kind, seed);
            let session =
                ctcr_bench::Session::simulated(&robot, ctcr_model::PAPER_ROBOT_TOML, &cfg, &dir);
            let r = ctcr_bench::simulated::run_simulated(
                &session,
                &AtomicBool::new(false),
                &mut |_| {},
            )
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            let _ = std::fs::remove_dir_all(&dir);
            r.tubes
                .iter()
                .map(|t| (t.alpha_c_deg, t.alpha_c_std_err_deg, t.error_deg.unwrap()))
                .chain(std::iter::once((r.rounds as f64, 0.0, 0.0)))
                // Round 1 alone is the paper's procedure.
                .chain(r.tubes.iter().map(|t| {
                    let r1 = t
                        .earlier_rounds
                        .first()
                        .map(|x| x.alpha_c_deg)
                        .unwrap_or(t.alpha_c_deg);
                    (r1 - t.true_home_deg.unwrap(), 0.0, 0.0)
                }))
                .collect()
        })
        .collect();
    let rounds: Vec<f64> = runs.iter().map(|r| r[robot.len()].0).collect();
    println!(
        "{kind}: {n} seeds in {:.1} s; rounds: mean {:.2}, max {}",
        t.elapsed().as_secs_f64(),
        rounds.iter().sum::<f64>() / n as f64,
        rounds.iter().cloned().fold(0.0, f64::max)
    );
    println!("tube | mean error (bias) | RMS error | spread σ of α_c − truth | mean std err | RMS(err/std err) | round 1 only (the paper's procedure): mean error | RMS error");
    for i in 0..robot.len() {
        let e: Vec<f64> = runs.iter().map(|r| r[i].2).collect();
        let m = e.len() as f64;
        let mean = e.iter().sum::<f64>() / m;
        let rms = (e.iter().map(|x| x * x).sum::<f64>() / m).sqrt();
        let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (m - 1.0)).sqrt();
        let se = runs.iter().map(|r| r[i].1).sum::<f64>() / m;
        let z = (runs.iter().map(|r| (r[i].2 / r[i].1).powi(2)).sum::<f64>() / m).sqrt();
        let r1: Vec<f64> = runs.iter().map(|r| r[robot.len() + 1 + i].0).collect();
        let r1_mean = r1.iter().sum::<f64>() / m;
        let r1_rms = (r1.iter().map(|x| x * x).sum::<f64>() / m).sqrt();
        println!("{} | {mean:+.5}° | {rms:.5}° | {sd:.5}° | {se:.5}° | {z:.2} | {r1_mean:+.5}° | {r1_rms:.5}°", i + 1);
    }
}

fn tempdir(kind: ctcr_sensors::SensorKind, seed: u64) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("ctcr-seeds-{kind}-{seed}-{}", std::process::id()))
}
