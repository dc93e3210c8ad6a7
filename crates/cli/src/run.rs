//! `ctcr run` (the whole workflow on the simulated bench) and `ctcr plan`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use ctcr_bench::simulated::{plan_settings, run_simulated};
use ctcr_model::{Robot, PAPER_ROBOT_TOML};
use ctcr_sensors::SensorKind;
use ctcr_sim::bench::BenchConfig;
use ctcr_workflow::{plan, Approach, Plan, SessionResult, Step};

use crate::Failure;

/// Robot, bench and sensor choice shared by `run` and `plan`.
#[derive(clap::Args)]
pub struct BenchChoice {
    /// Robot file (robot.toml); default: the paper's three-tube robot.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Bench file (bench.toml); default: the paper's bench, simulated.
    #[arg(long)]
    bench: Option<PathBuf>,
    /// Sensor kind (overrides the bench file): inductive, hall or em.
    #[arg(long)]
    sensor: Option<SensorKind>,
}

#[derive(clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    choice: BenchChoice,
    /// Seed of the simulated bench (overrides the bench file).
    #[arg(long)]
    seed: Option<u64>,
    /// Session folder; default: a new folder under ./sessions/.
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct PlanArgs {
    #[command(flatten)]
    choice: BenchChoice,
    /// Print the plan as JSON.
    #[arg(long)]
    json: bool,
}

/// Robot and its file text (recorded in session.toml).
pub(crate) fn robot_and_text(path: Option<&Path>) -> Result<(Robot, String), Failure> {
    match path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| Failure::input(format!("cannot read {}: {e}", p.display())))?;
            let robot = Robot::from_toml_str(&text)
                .map_err(|e| Failure::input(format!("{}: {e}", p.display())))?;
            Ok((robot, text))
        }
        None => Ok((Robot::paper(), PAPER_ROBOT_TOML.to_string())),
    }
}

fn bench_config(
    path: Option<&Path>,
    sensor: Option<SensorKind>,
    seed: Option<u64>,
) -> Result<(BenchConfig, Option<String>), Failure> {
    let (mut cfg, text) = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| Failure::input(format!("cannot read {}: {e}", p.display())))?;
            let cfg = BenchConfig::from_toml_str(&text)
                .map_err(|e| Failure::input(format!("{}: {e}", p.display())))?;
            (cfg, Some(text))
        }
        None => (BenchConfig::default(), None),
    };
    if let Some(s) = sensor {
        cfg.sensor = s;
    }
    if let Some(s) = seed {
        cfg.seed = s;
    }
    Ok((cfg, text))
}

fn new_session_dir() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let base = PathBuf::from("sessions");
    let mut k = 0;
    loop {
        let name = if k == 0 {
            format!("session-{secs}")
        } else {
            format!("session-{secs}-{k}")
        };
        let dir = base.join(name);
        if !dir.exists() {
            return dir;
        }
        k += 1;
    }
}

fn describe(step: &Step) -> Option<String> {
    let side = |a: &Approach| match a {
        Approach::Preliminary => "",
        Approach::FromBelow => ", others from below",
        Approach::FromAbove => ", others from above",
    };
    Some(match step {
        Step::Retract => {
            "S-4/S-5  preliminary home = current zero; retracting all tubes".to_string()
        }
        Step::PlaceSensor { .. } => return None,
        Step::Extend {
            round,
            tube,
            approach,
        } => format!(
            "S-6      round {round}: tube {tube} out to its pose{}",
            side(approach)
        ),
        Step::Sweep {
            round, tube, pass, ..
        } => format!("S-7      round {round}: tube {tube} sweep, pass {pass}"),
        Step::Process { .. } => return None,
        Step::Home {
            round,
            tube,
            alpha_c_deg,
            std_err_deg,
        } => {
            format!(
                "S-8..11  round {round}: tube {tube} home {alpha_c_deg:+.5}° ± {std_err_deg:.5}°"
            )
        }
        Step::RoundDone {
            round,
            largest_change_sigma,
            converged,
        } => {
            if largest_change_sigma.is_finite() {
                format!(
                    "         round {round} done: largest change {largest_change_sigma:.1} σ{}",
                    if *converged { " (settled)" } else { "" }
                )
            } else {
                format!("         round {round} done")
            }
        }
    })
}

pub fn run(a: RunArgs) -> Result<(), Failure> {
    let (robot, robot_text) = robot_and_text(a.choice.robot.as_deref())?;
    let (cfg, bench_text) = bench_config(a.choice.bench.as_deref(), a.choice.sensor, a.seed)?;
    let dir = a.out.unwrap_or_else(new_session_dir);
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second Ctrl-C while stopping is left to the default handler.
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    crate::outln!(
        "ctcr run: robot '{}' ({} tubes), {} sensor, simulated bench (seed {}), session {}",
        robot.name,
        robot.len(),
        cfg.sensor,
        cfg.seed,
        dir.display()
    );
    let the_plan = plan(&robot, &plan_settings(&cfg)).map_err(Failure::failed)?;
    for note in &the_plan.notes {
        crate::outln!("note: {note}");
    }
    let started = std::time::Instant::now();
    let result = run_simulated(
        &robot,
        &robot_text,
        &cfg,
        bench_text,
        Some(the_plan),
        &dir,
        &stop,
        &mut |s| {
            if let Some(line) = describe(s) {
                crate::outln!("{line}");
            }
        },
    );
    match result {
        Ok(r) => {
            print_table(&r);
            crate::outln!(
                "session written to {} in {:.1} s (result.json, session.toml, tubeN/joint.csv, tubeN/signal.csv)",
                dir.display(),
                started.elapsed().as_secs_f64()
            );
            Ok(())
        }
        Err(e) => Err(Failure::failed(format!(
            "{e} (recorded data kept in {})",
            dir.display()
        ))),
    }
}

fn print_table(r: &SessionResult) {
    crate::outln!();
    crate::outln!("tube  alpha_c (deg)   std err (deg)   true home (deg)   error (deg)");
    for t in &r.tubes {
        let truth = t
            .true_home_deg
            .map(|v| format!("{v:+.5}"))
            .unwrap_or_else(|| "-".into());
        let err = t
            .error_deg
            .map(|v| format!("{v:+.5}"))
            .unwrap_or_else(|| "-".into());
        crate::outln!(
            "{:>4}  {:>+13.5}   {:>13.5}   {:>15}   {:>11}",
            t.tube,
            t.alpha_c_deg,
            t.alpha_c_std_err_deg,
            truth,
            err
        );
    }
}

pub fn plan_cmd(a: PlanArgs) -> Result<(), Failure> {
    let (robot, _) = robot_and_text(a.choice.robot.as_deref())?;
    let (cfg, _) = bench_config(a.choice.bench.as_deref(), a.choice.sensor, None)?;
    let p = plan(&robot, &plan_settings(&cfg)).map_err(Failure::failed)?;
    if a.json {
        crate::outln!(
            "{}",
            serde_json::to_string_pretty(&p).expect("plan serialises")
        );
    } else {
        print_plan(&p);
    }
    Ok(())
}

fn print_plan(p: &Plan) {
    crate::outln!(
        "{} sensor; {}",
        p.sensor,
        if p.common_sensor_pose {
            "one sensor pose serves every tube"
        } else {
            "the sensor is re-placed before each tube"
        }
    );
    crate::outln!(
        "S-5 retract: beta = {:?} mm",
        p.retract_beta_mm
            .iter()
            .map(|b| (b * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
    for t in &p.tubes {
        crate::outln!(
            "tube {}: S-6 beta = {:?} mm; S-7 sweep {:+.0}..{:+.0} deg; sensor at [{:.2}, {:.2}, {:.2}] mm; tip at home [{:.2}, {:.2}, {:.2}] mm, path radius {:.1} mm, gap {:.2} mm, stability sigma_min {:.3}",
            t.tube,
            t.beta_mm.iter().map(|b| (b * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
            t.alpha_start_deg,
            t.alpha_end_deg,
            t.sensor_pose.position_mm[0],
            t.sensor_pose.position_mm[1],
            t.sensor_pose.position_mm[2],
            t.tip_home_mm[0],
            t.tip_home_mm[1],
            t.tip_home_mm[2],
            t.tip_radius_mm,
            t.gap_mm,
            t.min_singular_value
        );
    }
    for n in &p.notes {
        crate::outln!("note: {n}");
    }
}
