//! `ctcr identify`: Level-2 geometric calibration from tracked tip
//! positions (`poses.csv`) — the identified robot, the estimates with their
//! uncertainties, and the tip errors before and after.

use std::path::{Path, PathBuf};

use clap::Args as ClapArgs;
use ctcr_level2::{
    identify, read_poses, rms, tip_errors_mm, HoldoutScores, IdentifyOptions, IdentifyReport,
    Level2Error, ParamSet, Pose, Registration, DEFAULT_PARAMS,
};
use ctcr_model::Robot;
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

/// How many of `n` poses a hold-out `fraction` keeps out of the fit.
pub(crate) fn held_out_count(n: usize, fraction: f64) -> usize {
    (fraction * n as f64).round() as usize
}

/// Refuses a hold-out fraction (given by `flag`) outside [0, 0.9).
pub(crate) fn check_holdout(flag: &str, fraction: f64) -> Result<(), Failure> {
    if (0.0..0.9).contains(&fraction) {
        return Ok(());
    }
    Err(Failure::input(format!(
        "{flag} {fraction} must be a fraction in [0, 0.9): the share of poses kept out of the fit"
    )))
}

/// A failed experiment design: too few usable candidates is no result
/// (exit 1), anything else unusable settings (exit 2, after `context`).
pub(crate) fn design_failure(e: Level2Error, context: &str) -> Failure {
    match e {
        Level2Error::TooFewCandidates { .. } => Failure::failed(e),
        other => Failure::input(format!("{context}{other}")),
    }
}

/// Reads a poses file for an n-tube robot; the message names the file.
pub(crate) fn load_poses(path: &Path, n: usize) -> Result<Vec<Pose>, String> {
    let file =
        std::fs::File::open(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    read_poses(std::io::BufReader::new(file), n).map_err(|e| format!("{}: {e}", path.display()))
}

/// Splits the poses into (fit, held out) by a seeded draw of
/// round(fraction × N) poses, keeping file order within each; returns the
/// 1-based numbers of the held-out ones too.
fn split(poses: &[Pose], fraction: f64, seed: u64) -> (Vec<Pose>, Vec<Pose>, Vec<usize>) {
    let k = held_out_count(poses.len(), fraction);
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

/// `ctcr identify`: reads the robot and poses, then [`identify_and_write`].
pub fn run(a: Args) -> Result<(), Failure> {
    check_holdout("--holdout", a.holdout)?;
    if crate::failure::is_stdout(&a.out) {
        return Err(Failure::input(
            "--out must be a folder (it receives identified.toml, identify.json and tip_errors.svg), not -",
        ));
    }
    let (nominal, _) = ctcr_model::Robot::load(a.robot.as_deref())?;
    let set = ParamSet::parse(&a.params, &nominal)
        .map_err(|e| Failure::input(format!("--params: {e}")))?;
    let poses = load_poses(&a.poses, nominal.len()).map_err(Failure::input)?;
    identify_and_write(&Level2Job {
        label: "ctcr identify",
        nominal: &nominal,
        set: &set,
        poses: &poses,
        source: &a.poses,
        holdout: a.holdout,
        seed: a.seed,
        out: &a.out,
    })
    .map(|_| ())
}

/// What [`identify_and_write`] identifies, from what, and where it writes.
pub(crate) struct Level2Job<'a> {
    /// What the summary line starts with (the command).
    pub label: &'a str,
    /// The nominal robot.
    pub nominal: &'a Robot,
    /// The parameters to identify.
    pub set: &'a ParamSet,
    /// Every recorded pose.
    pub poses: &'a [Pose],
    /// The poses file (named in messages and in identified.toml).
    pub source: &'a Path,
    /// Fraction of the poses held out of the fit and only scored.
    pub holdout: f64,
    /// Seed of the hold-out draw.
    pub seed: u64,
    /// Output folder.
    pub out: &'a Path,
}

/// Holds out a fraction of the poses, identifies the parameters on the
/// rest, writes `identified.toml`, `identify.json` and `tip_errors.svg`
/// into the output folder and prints the estimates and tip errors.
pub(crate) fn identify_and_write(job: &Level2Job<'_>) -> Result<IdentifyReport, Failure> {
    let (nominal, set) = (job.nominal, job.set);
    let (fit_poses, held_poses, held_numbers) = split(job.poses, job.holdout, job.seed);
    // Pose numbers in messages are those of the file, not of the fit set.
    let fit_numbers: Vec<usize> = (1..=job.poses.len())
        .filter(|p| held_numbers.binary_search(p).is_err())
        .collect();
    let renumber = |e: Level2Error| match e {
        Level2Error::Pose { pose, message } => Level2Error::Pose {
            pose: fit_numbers.get(pose - 1).copied().unwrap_or(pose),
            message,
        },
        other => other,
    };
    let id = identify(nominal, set, &fit_poses, &IdentifyOptions::default())
        .map_err(|e| failure(renumber(e)))
        .map_err(|f| Failure {
            message: format!("{}: {}", job.source.display(), f.message),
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
        Some(HoldoutScores {
            poses: held_numbers.clone(),
            before_mm: score(nominal, &Registration::default())?,
            after_mm: score(&id.robot, &id.registration)?,
        })
    };

    std::fs::create_dir_all(job.out)
        .map_err(|e| Failure::input(format!("cannot create {}: {e}", job.out.display())))?;
    let toml_path = job.out.join("identified.toml");
    let mut robot = id.robot.clone();
    robot.name = format!("{}-identified", nominal.name);
    let header = format!(
        "# Identified by {} from {} ({} poses, parameters {}).\n",
        job.label,
        job.source.display(),
        used.len(),
        set.names().join(", ")
    );
    crate::write_output(
        &toml_path,
        format!("{header}{}", robot.to_toml_string()).as_bytes(),
    )?;
    let report = IdentifyReport::new(&id, &used, &outliers, holdout.as_ref());
    let json_path = job.out.join("identify.json");
    let text = serde_json::to_string_pretty(&report).map_err(Failure::failed)?;
    crate::write_output(&json_path, text.as_bytes())?;
    let svg_path = job.out.join("tip_errors.svg");
    ctcr_report::tip_error_figure(&svg_path, &report).map_err(Failure::failed)?;

    outln!(
        "{}: {} poses fitted, {} held out, {} dropped; robot '{}'",
        job.label,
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
    if let Some(h) = &holdout {
        outln!(
            "tip RMS error on {} held-out poses: {:.4} mm before, {:.4} mm after",
            h.poses.len(),
            rms(&h.before_mm),
            rms(&h.after_mm)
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
    Ok(report)
}

/// `ctcr plan --level2 N`: N feasible, snapping-free configurations designed
/// for identifying `params`, as the joint columns of poses.csv on standard
/// output (the predicted standard errors as `#` comment lines), or JSON.
pub fn plan_level2(
    robot: &Robot,
    count: usize,
    params: &str,
    options: &ctcr_level2::DesignOptions,
    json: bool,
) -> Result<(), Failure> {
    let set = ParamSet::parse(params, robot)
        .map_err(|e| Failure::input(format!("--level2-params: {e}")))?;
    let d = ctcr_level2::design(robot, &set, count, options).map_err(|e| design_failure(e, ""))?;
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
