//! `ctcr identify`: Level-2 geometric calibration from tracked tip
//! positions (`poses.csv`) — the identified robot, the estimates with their
//! uncertainties, and the tip errors before and after.

use std::path::{Path, PathBuf};

use clap::Args as ClapArgs;
use ctcr_level2::{
    identify, read_poses, rms, tip_errors_mm, Identification, IdentifyOptions, Level2Error,
    ParamSet, Pose, Registration, DEFAULT_PARAMS,
};
use ctcr_model::Robot;
use plotters::prelude::*;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use crate::Failure;

/// `ctcr identify` flags.
#[derive(ClapArgs)]
pub struct Args {
    /// Nominal robot file (robot.toml); default: the paper's three-tube robot.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Tracked poses: alpha1_deg..alphan_deg (relative to the calibrated homes),beta1_mm..betan_mm,x_mm,y_mm,z_mm[,qw,qx,qy,qz].
    #[arg(long)]
    poses: PathBuf,
    /// Output folder: identified.toml, identify.json, tip_errors.svg.
    #[arg(long)]
    out: PathBuf,
    /// Parameters to identify: offsets, curvatures, stiffness, curved, registration, or names such as tube1.kappa_per_m.
    #[arg(long, default_value = DEFAULT_PARAMS)]
    params: String,
    /// Fraction of the poses held out of the fit and used only to score it.
    #[arg(long, default_value_t = 0.0)]
    holdout: f64,
    /// Seed of the hold-out draw.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Library errors as exit codes: unusable input 2, no result 1.
fn failure(e: Level2Error) -> Failure {
    match e {
        Level2Error::NothingIdentifiable(_) => {
            Failure::failed(format!("{e} (ctcr plan --level2 N designs them)"))
        }
        Level2Error::Lsq(_) => Failure::failed(e),
        other => Failure::input(other),
    }
}

/// Splits the poses into (fit, held out) by a seeded draw of
/// round(fraction × N) poses, keeping file order within each; returns the
/// 1-based numbers of the held-out ones too.
fn split(poses: &[Pose], fraction: f64, seed: u64) -> (Vec<Pose>, Vec<Pose>, Vec<usize>) {
    let k = (fraction * poses.len() as f64).round() as usize;
    let mut idx: Vec<usize> = (0..poses.len()).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut held: Vec<usize> = idx[..k].to_vec();
    held.sort_unstable();
    let fit = (0..poses.len())
        .filter(|i| held.binary_search(i).is_err())
        .map(|i| poses[i].clone())
        .collect();
    let out = held.iter().map(|&i| poses[i].clone()).collect();
    (fit, out, held.iter().map(|i| i + 1).collect())
}

/// `ctcr identify`: reads the robot and poses, holds out `--holdout` of
/// them, identifies `--params`, writes the three output files and prints
/// the estimates and tip errors.
pub fn run(a: Args) -> Result<(), Failure> {
    if !(0.0..0.9).contains(&a.holdout) {
        return Err(Failure::input(format!(
            "--holdout {} must be a fraction in [0, 0.9): the share of poses kept out of the fit",
            a.holdout
        )));
    }
    if crate::failure::is_stdout(&a.out) {
        return Err(Failure::input(
            "--out must be a folder (it receives identified.toml, identify.json and tip_errors.svg), not -",
        ));
    }
    let (nominal, _) = ctcr_model::Robot::load(a.robot.as_deref())?;
    let set = ParamSet::parse(&a.params, &nominal)
        .map_err(|e| Failure::input(format!("--params: {e}")))?;
    let file = std::fs::File::open(&a.poses)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", a.poses.display())))?;
    let poses = read_poses(std::io::BufReader::new(file), nominal.len())
        .map_err(|e| Failure::input(format!("{}: {e}", a.poses.display())))?;
    let (fit_poses, held_poses, held_numbers) = split(&poses, a.holdout, a.seed);
    // Pose numbers in messages are those of the file, not of the fit set.
    let fit_numbers: Vec<usize> = (1..=poses.len())
        .filter(|p| held_numbers.binary_search(p).is_err())
        .collect();
    let renumber = |e: Level2Error| match e {
        Level2Error::Pose { pose, message } => Level2Error::Pose {
            pose: fit_numbers.get(pose - 1).copied().unwrap_or(pose),
            message,
        },
        other => other,
    };
    let id = identify(&nominal, &set, &fit_poses, &IdentifyOptions::default())
        .map_err(|e| failure(renumber(e)))
        .map_err(|f| Failure {
            message: format!("{}: {}", a.poses.display(), f.message),
            ..f
        })?;
    for d in &id.dropped {
        crate::warn(format!(
            "pose {} dropped: {}",
            fit_numbers[d.pose - 1],
            d.reason
        ));
    }
    for p in id.params.iter().filter(|p| p.held) {
        crate::warn(format!(
            "{} held at nominal {}: {}",
            p.name,
            p.nominal,
            p.held_reason.as_deref().unwrap_or("")
        ));
    }
    let used: Vec<usize> = id.used_poses.iter().map(|&p| fit_numbers[p - 1]).collect();
    let outliers: Vec<usize> = id.outliers.iter().map(|&p| fit_numbers[p - 1]).collect();
    let solver = ctcr_level2::model_solver();
    let holdout = if held_poses.is_empty() {
        None
    } else {
        let score = |r: &Robot, reg: &Registration| -> Result<Vec<f64>, Failure> {
            tip_errors_mm(&solver, r, reg, &held_poses)
                .into_iter()
                .zip(&held_numbers)
                .map(|(e, n)| {
                    e.ok_or_else(|| {
                        Failure::failed(format!(
                            "held-out pose {n}: the model does not converge there"
                        ))
                    })
                })
                .collect()
        };
        Some((
            score(&nominal, &Registration::default())?,
            score(&id.robot, &id.registration)?,
        ))
    };

    std::fs::create_dir_all(&a.out)
        .map_err(|e| Failure::input(format!("cannot create {}: {e}", a.out.display())))?;
    let toml_path = a.out.join("identified.toml");
    let mut robot = id.robot.clone();
    robot.name = format!("{}-identified", nominal.name);
    let header = format!(
        "# Identified by ctcr identify from {} ({} poses, parameters {}).\n",
        a.poses.display(),
        used.len(),
        set.names().join(", ")
    );
    crate::write_output(
        &toml_path,
        format!("{header}{}", robot.to_toml_string()).as_bytes(),
    )?;
    let doc = report_json(&id, &used, &outliers, &held_numbers, holdout.as_ref());
    let json_path = a.out.join("identify.json");
    let text = serde_json::to_string_pretty(&doc).map_err(Failure::failed)?;
    crate::write_output(&json_path, text.as_bytes())?;
    let svg_path = a.out.join("tip_errors.svg");
    tip_error_figure(&svg_path, &id, &used, &held_numbers, holdout.as_ref())
        .map_err(|e| Failure::failed(format!("cannot draw {}: {e}", svg_path.display())))?;

    outln!(
        "ctcr identify: {} poses fitted, {} held out, {} dropped; robot '{}'",
        used.len(),
        held_numbers.len(),
        id.dropped.len(),
        nominal.name
    );
    outln!(
        "{:<24} {:>12} {:>10} {:>12}",
        "parameter",
        "value",
        "std err",
        "nominal"
    );
    for p in &id.params {
        outln!(
            "{:<24} {:>12.5} {:>10.5} {:>12.5}{}",
            p.name,
            p.value,
            p.std_err,
            p.nominal,
            if p.held { "  (held)" } else { "" }
        );
    }
    outln!(
        "tip RMS error on the fitted poses: {:.4} mm before, {:.4} mm after",
        id.tip_rms_before_mm(),
        id.tip_rms_after_mm()
    );
    if let Some((before, after)) = &holdout {
        outln!(
            "tip RMS error on {} held-out poses: {:.4} mm before, {:.4} mm after",
            before.len(),
            rms(before),
            rms(after)
        );
    }
    if !outliers.is_empty() {
        outln!("outliers (down-weighted by the robust loss): poses {outliers:?}");
    }
    outln!(
        "wrote {}, {}, {}",
        toml_path.display(),
        json_path.display(),
        svg_path.display()
    );
    Ok(())
}

/// `identify.json`.
fn report_json(
    id: &Identification,
    used: &[usize],
    outliers: &[usize],
    held_numbers: &[usize],
    holdout: Option<&(Vec<f64>, Vec<f64>)>,
) -> serde_json::Value {
    let params: Vec<serde_json::Value> = id
        .params
        .iter()
        .map(|p| {
            json!({
                "name": p.name,
                "value": p.value,
                "std_err": p.std_err,
                "nominal": p.nominal,
                "held": p.held,
                "held_reason": p.held_reason,
            })
        })
        .collect();
    let mut tip_errors: Vec<serde_json::Value> = used
        .iter()
        .zip(id.tip_errors_before_mm.iter().zip(&id.tip_errors_after_mm))
        .map(|(p, (b, a))| json!({"pose": p, "before_mm": b, "after_mm": a, "held_out": false}))
        .collect();
    if let Some((before, after)) = holdout {
        for (p, (b, a)) in held_numbers.iter().zip(before.iter().zip(after)) {
            tip_errors.push(json!({"pose": p, "before_mm": b, "after_mm": a, "held_out": true}));
        }
        tip_errors.sort_by_key(|v| v["pose"].as_u64());
    }
    let mut doc = json!({
        "params": params,
        "correlation": id.correlation,
        "singular_values": id.singular_values,
        "singular_values_fitted": id.singular_values_fitted,
        "tip_rms_before_mm": id.tip_rms_before_mm(),
        "tip_rms_after_mm": id.tip_rms_after_mm(),
        "poses_fitted": used.len(),
        "dropped": id.dropped.iter().map(|d| json!({"pose": d.pose, "reason": d.reason})).collect::<Vec<_>>(),
        "outliers": outliers,
        "noise_sigma_mm": id.noise_sigma_mm,
        "termination": id.termination.as_str(),
        "evaluations": id.evaluations,
        "tip_errors": tip_errors,
    });
    if let Some((before, after)) = holdout {
        doc["holdout_poses"] = json!(held_numbers);
        doc["holdout_tip_rms_before_mm"] = json!(rms(before));
        doc["holdout_tip_rms_after_mm"] = json!(rms(after));
    }
    doc
}

/// Tip error per pose before (nominal robot) and after identification, on
/// a log scale; held-out poses as triangles.
fn tip_error_figure(
    path: &Path,
    id: &Identification,
    used: &[usize],
    held_numbers: &[usize],
    holdout: Option<&(Vec<f64>, Vec<f64>)>,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut fitted: Vec<(f64, f64, f64)> = used
        .iter()
        .zip(id.tip_errors_before_mm.iter().zip(&id.tip_errors_after_mm))
        .map(|(&p, (&b, &a))| (p as f64, b, a))
        .collect();
    let held: Vec<(f64, f64, f64)> = match holdout {
        Some((before, after)) => held_numbers
            .iter()
            .zip(before.iter().zip(after))
            .map(|(&p, (&b, &a))| (p as f64, b, a))
            .collect(),
        None => Vec::new(),
    };
    fitted.retain(|v| v.1.is_finite() && v.2.is_finite());
    let all = fitted.iter().chain(&held);
    let floor = 1e-4;
    let lo = all
        .clone()
        .flat_map(|v| [v.1, v.2])
        .fold(f64::INFINITY, f64::min)
        .max(floor)
        / 2.0;
    let hi = all
        .clone()
        .flat_map(|v| [v.1, v.2])
        .fold(0.0, f64::max)
        .max(lo * 4.0)
        * 2.0;
    let xmax = all.map(|v| v.0).fold(1.0, f64::max) + 1.0;
    let root = SVGBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Tip error per pose: nominal robot (red) and identified (blue); triangles held out",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(64)
        .build_cartesian_2d(0f64..xmax, (lo..hi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("pose")
        .y_desc("tip error (mm)")
        .draw()?;
    let before = RGBColor(200, 40, 40);
    let after = RGBColor(30, 90, 200);
    chart
        .draw_series(
            fitted
                .iter()
                .map(|v| Circle::new((v.0, v.1.max(lo)), 4, before.filled())),
        )?
        .label(format!("before (RMS {:.3} mm)", id.tip_rms_before_mm()))
        .legend(move |(x, y)| Circle::new((x, y), 4, before.filled()));
    chart
        .draw_series(
            fitted
                .iter()
                .map(|v| Circle::new((v.0, v.2.max(lo)), 4, after.filled())),
        )?
        .label(format!("after (RMS {:.3} mm)", id.tip_rms_after_mm()))
        .legend(move |(x, y)| Circle::new((x, y), 4, after.filled()));
    if !held.is_empty() {
        chart.draw_series(
            held.iter()
                .map(|v| TriangleMarker::new((v.0, v.1.max(lo)), 6, before.filled())),
        )?;
        chart.draw_series(
            held.iter()
                .map(|v| TriangleMarker::new((v.0, v.2.max(lo)), 6, after.filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// `ctcr plan --level2 N`: N feasible, snapping-free configurations designed
/// for identifying `params`, as the joint columns of poses.csv on standard
/// output (the predicted standard errors as `#` comment lines), or JSON.
pub fn plan_level2(
    robot: &Robot,
    count: usize,
    params: &str,
    alpha_limit_deg: f64,
    json: bool,
) -> Result<(), Failure> {
    let set = ParamSet::parse(params, robot)
        .map_err(|e| Failure::input(format!("--level2-params: {e}")))?;
    let options = ctcr_level2::DesignOptions {
        alpha_limit_deg,
        ..ctcr_level2::DesignOptions::default()
    };
    let d = ctcr_level2::design(robot, &set, count, &options).map_err(|e| match e {
        Level2Error::TooFewCandidates { .. } => Failure::failed(e),
        other => Failure::input(other),
    })?;
    let names = set.names();
    let configs: Vec<(Vec<f64>, Vec<f64>)> = d
        .configs
        .iter()
        .map(|q| {
            (
                q.alpha_rad.iter().map(|a| a.to_degrees()).collect(),
                q.beta_m.iter().map(|b| b * 1e3).collect(),
            )
        })
        .collect();
    let text = if json {
        let doc = json!({
            "configs": configs.iter().map(|(a, b)| json!({"alpha_deg": a, "beta_mm": b})).collect::<Vec<_>>(),
            "params": names.iter().zip(&d.predicted_std_err).map(|(n, s)| json!({"name": n, "predicted_std_err": s})).collect::<Vec<_>>(),
            "usable_candidates": d.usable_candidates,
        });
        serde_json::to_string_pretty(&doc).map_err(Failure::failed)? + "\n"
    } else {
        let mut t = format!(
            "# Level-2 design: {count} configurations of {} usable candidates for {}; record the tip (x_mm,y_mm,z_mm) at each and run ctcr identify.\n",
            d.usable_candidates,
            names.join(", ")
        );
        for (n, s) in names.iter().zip(&d.predicted_std_err) {
            t.push_str(&format!(
                "# predicted std err at 0.04 mm tracker noise: {n} {s:.3e}\n"
            ));
        }
        let n = robot.len();
        let head = ctcr_level2::header(n, false);
        t.push_str(&head[..2 * n].join(","));
        t.push('\n');
        for (a, b) in &configs {
            let row: Vec<String> = a.iter().chain(b).map(|v| format!("{v:.6}")).collect();
            t.push_str(&row.join(","));
            t.push('\n');
        }
        t
    };
    crate::write_output(Path::new("-"), text.as_bytes())
}

/// `ctcr simulate-poses` flags.
#[derive(ClapArgs)]
pub struct SimulateArgs {
    /// Nominal robot file (robot.toml); default: the paper's three-tube robot.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Configurations to visit: the joint columns of poses.csv (e.g. the output of `ctcr plan --level2 N`).
    #[arg(long)]
    configs: PathBuf,
    /// poses.csv to write (`-`: standard output).
    #[arg(long)]
    out: PathBuf,
    /// Seed of the true robot (the noise uses seed + 1).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Tracker noise per axis (mm).
    #[arg(long, default_value_t = 0.04)]
    noise_mm: f64,
    /// Also write the true robot here (robot.toml; offsets as beta_offset_mm).
    #[arg(long)]
    truth: Option<PathBuf>,
}

/// `ctcr simulate-poses`: the tip tracked at each configuration on a true
/// robot drawn from the nominal one (κ ±5 %, E ±10 %, β offsets ±2 mm,
/// straight lengths ±1 mm, seeded), with Gaussian tracker noise.
pub fn simulate_poses(a: SimulateArgs) -> Result<(), Failure> {
    let (nominal, _) = ctcr_model::Robot::load(a.robot.as_deref())?;
    let file = std::fs::File::open(&a.configs)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", a.configs.display())))?;
    let configs = ctcr_level2::read_configs(std::io::BufReader::new(file), nominal.len())
        .map_err(|e| Failure::input(format!("{}: {e}", a.configs.display())))?;
    let truth =
        ctcr_level2::perturbed_robot(&nominal, &ctcr_level2::Perturbation::default(), a.seed);
    let poses = ctcr_level2::simulate_poses(&truth, &configs, a.noise_mm, a.seed + 1)
        .map_err(|e| Failure::input(format!("{}: {e}", a.configs.display())))?;
    let mut csv = Vec::new();
    ctcr_level2::write_poses(&mut csv, &poses).map_err(Failure::failed)?;
    crate::write_output(&a.out, &csv)?;
    if let Some(t) = &a.truth {
        crate::write_output(t, truth.to_toml_string().as_bytes())?;
    }
    Ok(())
}
