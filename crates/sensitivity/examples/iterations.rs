//! Newton iterations of the Fig. 3 study's perturbed solves, started from
//! the nominal solution's u_z(0) and from its linearization
//! (`FkSolver::linearize`), over the study's first configurations.
//!
//! `cargo run --release -p ctcr-sensitivity --example iterations [CONFIGS [SAMPLES]]`
//! (defaults 4 and 1000: 32,000 solves each way).

use ctcr_model::Robot;
use ctcr_sensitivity::study;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let configs: usize = args.next().map_or(Ok(4), |a| a.parse())?;
    let samples: usize = args.next().map_or(Ok(1000), |a| a.parse())?;
    let robot = Robot::paper();
    let s = study::StudySettings {
        samples,
        ..study::StudySettings::default()
    };
    let solver = study::solver();
    let n = robot.len();
    // Iterations → solves, from the nominal start and from the predicted one.
    let mut histogram = [[0usize; 2]; 41];
    // Warm solves that did not converge, per start.
    let mut failed = [0usize; 2];
    for (c, q) in study::configurations(&robot, configs, s.beta_range_mm, s.seed)?
        .iter()
        .enumerate()
    {
        let nominal = solver.solve(&robot, q)?;
        let warm = solver.linearize(&robot, q, &nominal)?;
        // The study's own design and perturbations for this configuration.
        for u in s.design(c, 2 * n)?.points() {
            let p = s.perturbed(q, &u);
            let starts = [nominal.uz0_per_m.clone(), warm.uz0_guess(&p)];
            for (k, start) in starts.iter().enumerate() {
                match solver.solve_from(&robot, &p, Some(start)) {
                    Ok(s) => histogram[s.iterations.min(40)][k] += 1,
                    // The study then solves cold (with its continuation).
                    Err(_) => failed[k] += 1,
                }
            }
        }
    }
    println!("iterations  from nominal  from linearization");
    let (mut sums, mut converged) = ([0usize; 2], [0usize; 2]);
    for (it, counts) in histogram.iter().enumerate() {
        if counts.iter().any(|&c| c > 0) {
            println!("{it:>10}  {:>12}  {:>18}", counts[0], counts[1]);
        }
        for k in 0..2 {
            sums[k] += it * counts[k];
            converged[k] += counts[k];
        }
    }
    let mean = |k: usize| sums[k] as f64 / converged[k] as f64;
    println!(
        "mean        {:>12.2}  {:>18.2}  (of the converged)",
        mean(0),
        mean(1)
    );
    println!(
        "failed      {:>12}  {:>18}  (of {} solves each; the study then solves cold)",
        failed[0],
        failed[1],
        converged[0] + failed[0]
    );
    Ok(())
}
