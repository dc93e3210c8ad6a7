//! Accuracy study over seeds: `cargo run --release -p ctcr-level2 --example
//! explore -- PARAMS` (env: CANDS candidates, CRIT=D for D-optimal,
//! STRAIGHT / YOUNGS perturbation half-widths, SEEDS count).
use ctcr_level2::*;
use ctcr_model::Robot;

fn env(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .map(|v| v.parse().unwrap())
        .unwrap_or(default)
}

fn main() {
    let params = std::env::args()
        .nth(1)
        .unwrap_or("offsets,curvatures".into());
    let nominal = Robot::paper();
    let set = ParamSet::parse(&params, &nominal).unwrap();
    let opts = DesignOptions {
        candidates: env("CANDS", 600.0) as usize,
        criterion: if std::env::var("CRIT").as_deref() == Ok("D") {
            DesignCriterion::DOptimal
        } else {
            DesignCriterion::AOptimal
        },
        ..DesignOptions::default()
    };
    let t = std::time::Instant::now();
    let d = design(&nominal, &set, env("POSES", 60.0) as usize, &opts).unwrap();
    println!(
        "design {:?}, predicted std err {:?}",
        t.elapsed(),
        d.predicted_std_err
    );
    for seed in 1..=env("SEEDS", 5.0) as u64 {
        let pert = Perturbation {
            youngs_rel: env("YOUNGS", 0.1),
            straight_mm: env("STRAIGHT", 1.0),
            ..Perturbation::default()
        };
        let truth = perturbed_robot(&nominal, &pert, seed);
        let poses = simulate_poses(&truth, &d.configs, env("NOISE", 0.04), seed).unwrap();
        let t = std::time::Instant::now();
        let fit = identify(&nominal, &set, &poses, &IdentifyOptions::default()).unwrap();
        let eff = effective_offsets_mm(&nominal, &truth);
        println!(
            "seed {seed}: identify {:?} rms {:.3} -> {:.4} outliers {:?}",
            t.elapsed(),
            fit.tip_rms_before_mm(),
            fit.tip_rms_after_mm(),
            fit.outliers
        );
        for p in &fit.params {
            let n = truth.len();
            let tv = match p.kind {
                ParamKind::Kappa(i) => truth.tubes[i].kappa_per_m,
                ParamKind::BetaOffset(i) => eff[i],
                ParamKind::YoungsRatio(i) => {
                    truth.tubes[i].youngs_pa / truth.tubes[n - 1].youngs_pa
                }
                ParamKind::CurvedLength(i) => truth.tubes[i].curved_m * 1e3,
                _ => f64::NAN,
            };
            println!(
                "  {:24} {:>10.4} ± {:.4} true {:.4} err/σ {:+.2} held {:?}",
                p.name,
                p.value,
                p.std_err,
                tv,
                (p.value - tv) / p.std_err,
                p.held_reason
            );
        }
    }
}
