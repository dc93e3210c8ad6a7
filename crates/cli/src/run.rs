//! `ctcr run` (the whole workflow on the bench of `--bench`, by default the
//! simulated paper bench) and `ctcr plan`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use ctcr_bench::simulated::run_simulated;
use ctcr_bench::{BenchFile, Session};
use ctcr_model::Robot;
use ctcr_sensors::SensorKind;
use ctcr_workflow::{Approach, Plan, SessionResult, Step};

use crate::Failure;

/// Robot, bench and sensor choice shared by `run` and `plan`.
#[derive(clap::Args)]
pub struct BenchChoice {
    /// Robot file (robot.toml); default: the paper's three-tube robot.
    #[arg(long)]
    pub(crate) robot: Option<PathBuf>,
    /// Bench file (bench.toml); default: the paper's bench, simulated.
    #[arg(long)]
    pub(crate) bench: Option<PathBuf>,
    /// Sensor kind (overrides the bench file): inductive, hall or em.
    #[arg(long)]
    pub(crate) sensor: Option<SensorKind>,
}

#[derive(clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    choice: BenchChoice,
    /// Seed of the simulated bench (overrides the bench file).
    #[arg(long)]
    seed: Option<u64>,
    /// Session folder; default: a new folder under ./sessions/. A folder
    /// that is not empty is refused unless --resume or --overwrite.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the interrupted session in DIR (or in --out): robot, bench
    /// and settings must match its session.toml; complete rounds are kept.
    #[arg(long, value_name = "DIR", num_args = 0..=1)]
    resume: Option<Option<PathBuf>>,
    /// Replace the session in --out (its session files only).
    #[arg(long)]
    overwrite: bool,
    /// Do not ask before moving real hardware (unattended runs).
    #[arg(long)]
    yes: bool,
    /// Do not write DIR/report.html at the end.
    #[arg(long)]
    no_report: bool,
    /// Also write every recording's streams as one ROS 2 bag, DIR/session.mcap
    /// (topics /tubeN/roundK/joint_states and /tubeN/roundK/signal; opens in Foxglove).
    #[arg(long)]
    mcap: bool,
    /// Level-2 calibration after the rotational homes: record the tracked
    /// tip (EM sensor) at N designed configurations and identify the
    /// parameters (DIR/level2/: poses.csv, identified.toml, identify.json).
    #[arg(long, value_name = "N")]
    level2: Option<usize>,
    /// Parameters Level 2 designs for and identifies (as `ctcr identify --params`).
    #[arg(long, default_value = ctcr_level2::DEFAULT_PARAMS, requires = "level2")]
    level2_params: String,
    /// Fraction of the Level-2 poses held out of the fit and only scored.
    #[arg(long, default_value_t = 0.0, requires = "level2")]
    level2_holdout: f64,
}

#[derive(clap::Args)]
pub struct PlanArgs {
    #[command(flatten)]
    choice: BenchChoice,
    /// Print the plan as JSON.
    #[arg(long)]
    json: bool,
    /// Level-2 calibration: print N designed configurations (the joint columns of poses.csv) instead.
    #[arg(long, value_name = "N")]
    level2: Option<usize>,
    /// Parameters the Level-2 design is for (as `ctcr identify --params`).
    #[arg(long, default_value = ctcr_level2::DEFAULT_PARAMS, requires = "level2")]
    level2_params: String,
}

/// The bench file (or the default simulated bench) with the command-line
/// overrides, and its text for `session.toml`.
pub(crate) fn bench_file(
    path: Option<&Path>,
    sensor: Option<SensorKind>,
    seed: Option<u64>,
) -> Result<(BenchFile, Option<String>), Failure> {
    let (mut bench, text) = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| Failure::input(format!("cannot read {}: {e}", p.display())))?;
            let bench = BenchFile::from_toml_str(&text).map_err(|e| {
                let hint = match e {
                    ctcr_bench::BenchError::EmulatorAddressMissing => " (printed by ctcr emulate)",
                    _ => "",
                };
                Failure::input(format!("{}: {e}{hint}", p.display()))
            })?;
            (bench, Some(text))
        }
        None => (BenchFile::default(), None),
    };
    if let Some(s) = sensor {
        if bench.is_simulated() {
            bench.sim.sensor = s;
        } else {
            let actual = bench.sensor_kind().map_err(Failure::input)?;
            if actual != s {
                return Err(Failure::input(format!(
                    "--sensor {s} does not match the bench's {actual} sensor driver; drop --sensor or change [sensor]"
                )));
            }
        }
    }
    if let Some(s) = seed {
        bench.sim.seed = s;
    }
    Ok((bench, text))
}

/// The bench's planning settings that are unusable as given (exit 2,
/// with what to change) rather than a plan that fails.
fn check_settings(bench: &BenchFile) -> Result<(), Failure> {
    let settings = ctcr_bench::session::plan_settings(bench).map_err(Failure::input)?;
    ctcr_workflow::plan::check_gap(settings.sensor, settings.gap_mm).map_err(Failure::input)
}

/// Entries a session folder may hold; `--overwrite` removes only these.
fn is_session_entry(name: &str) -> bool {
    let tube = name
        .strip_prefix("tube")
        .is_some_and(|n| !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()));
    tube || matches!(
        name,
        "session.toml"
            | "result.json"
            | "report.html"
            | ".result.json.tmp"
            | ".session.toml.tmp"
            | SESSION_MCAP
            | ctcr_workflow::layout::LEVEL2_DIR
            | ".session.mcap.tmp"
    )
}

/// Decides where the session goes: a new folder, a resumed one, or one
/// cleared by `--overwrite`; never silently into another session.
fn session_dir(a: &RunArgs) -> Result<(PathBuf, bool), Failure> {
    let resume_dir = a.resume.clone().map(|d| d.or_else(|| a.out.clone()));
    if let Some(d) = resume_dir {
        let d = d.ok_or_else(|| {
            Failure::input(
                "--resume needs the session folder: --resume DIR (or --out DIR --resume)",
            )
        })?;
        if a.overwrite {
            return Err(Failure::input(
                "--resume and --overwrite contradict each other; choose one",
            ));
        }
        if !d.join("session.toml").is_file() {
            return Err(Failure::input(format!(
                "{} holds no session.toml: there is no session to resume there",
                d.display()
            )));
        }
        return Ok((d, true));
    }
    let dir = a.out.clone().unwrap_or_else(new_session_dir);
    let entries: Vec<String> = match std::fs::read_dir(&dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect(),
        Err(_) => Vec::new(),
    };
    if entries.is_empty() {
        return Ok((dir, false));
    }
    if !a.overwrite {
        return Err(Failure::input(format!(
            "{} is not empty: give --resume to continue the session in it, --overwrite to replace it, or another --out",
            dir.display()
        )));
    }
    if let Some(other) = entries.iter().find(|n| !is_session_entry(n)) {
        return Err(Failure::input(format!(
            "{} holds '{other}', which is no part of a session: --overwrite only replaces session folders; choose another --out",
            dir.display()
        )));
    }
    for name in &entries {
        let p = dir.join(name);
        let removed = if p.is_dir() {
            std::fs::remove_dir_all(&p)
        } else {
            std::fs::remove_file(&p)
        };
        removed.map_err(|e| Failure::input(format!("cannot clear {}: {e}", p.display())))?;
    }
    Ok((dir, false))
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
        Step::Level2Pose { pose, poses } => {
            format!("Level 2  pose {pose} of {poses}: moving there and recording the tip")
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
    let (robot, robot_text) = Robot::load(a.choice.robot.as_deref())?;
    let (bench, bench_text) = bench_file(a.choice.bench.as_deref(), a.choice.sensor, a.seed)?;
    check_settings(&bench)?;
    // Level 2 is designed (and its flags checked) before --overwrite clears
    // anything or the plan is shown.
    let level2 = match a.level2 {
        Some(count) => Some(design_level2(&robot, &bench, count, &a)?),
        None => None,
    };
    let (dir, resume) = session_dir(&a)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // Ctrl-C and SIGTERM stop the motion at the next poll; a second
        // signal while stopping is left to the default handler.
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let kind = bench.sensor_kind().map_err(Failure::input)?;
    let what = if bench.is_simulated() {
        format!("simulated bench (seed {})", bench.sim.seed)
    } else {
        "real bench".to_string()
    };
    let mut session = Session::new(&robot, &robot_text, bench, &dir);
    session.bench_toml = bench_text;
    session.resume = resume;
    session.command_line = Some(std::env::args().collect::<Vec<_>>().join(" "));
    let the_plan = session.plan().map_err(Failure::failed)?;
    crate::outln!(
        "ctcr run: robot '{}' ({} tubes), {kind} sensor, {what}, session {}{}",
        robot.name,
        robot.len(),
        dir.display(),
        if resume { " (resumed)" } else { "" }
    );
    for note in &the_plan.notes {
        crate::outln!("note: {note}");
    }
    session.plan = Some(the_plan);
    let level2_set = level2.map(|(set, configs)| {
        session.level2 = Some(ctcr_bench::session::Level2Request::new(configs));
        set
    });
    let started = std::time::Instant::now();
    // The step lines are the record (stdout); on a terminal a spinner on
    // stderr shows the step under way and how long it has taken.
    let spinner = crate::progress_bar(0, "{spinner} {msg} ({elapsed})");
    spinner.enable_steady_tick(std::time::Duration::from_millis(200));
    let mut progress = |s: &Step| {
        if let Some(line) = describe(s) {
            spinner.suspend(|| crate::outln!("{line}"));
            spinner.set_message(line.trim().to_string());
            spinner.reset_elapsed();
        }
    };
    let result = if session.bench.is_simulated() {
        run_simulated(&session, &stop, &mut progress)
    } else {
        crate::hardware::run(&session, a.yes, &stop, &mut progress)?
    };
    spinner.finish_and_clear();
    // Level 2 is identified before the report, which shows it.
    let level2_failed = match (&result, &level2_set) {
        (Ok(_), Some(set)) => identify_level2(&robot, set, &dir, &a).err(),
        _ => None,
    };
    // Whatever was recorded, also as a bag (an incomplete session too).
    if a.mcap && dir.join("session.toml").is_file() {
        match write_session_mcap(&dir, robot.len(), kind) {
            Ok((p, n)) => crate::outln!("{n} recordings written to {} (ROS 2 bag)", p.display()),
            Err(e) => crate::warn(format!("no {SESSION_MCAP}: {e}")),
        }
    }
    // The report covers an incomplete session too: what was kept and why.
    if !a.no_report && dir.join("session.toml").is_file() {
        match ctcr_report::html::write_session_report(&dir) {
            Ok(p) => crate::outln!("report written to {}", p.display()),
            Err(e) => crate::warn(format!("no report: {e}")),
        }
    }
    match result {
        Ok(r) => {
            print_table(&r);
            for n in &r.notes {
                crate::outln!("note: {n}");
            }
            for t in &r.tubes {
                for rec in &t.recordings {
                    for w in &rec.warnings {
                        let at = if rec.folder.is_empty() {
                            "final"
                        } else {
                            &rec.folder
                        };
                        crate::outln!("warning: tube {} ({at}): {w}", t.tube);
                    }
                }
            }
            crate::outln!(
                "session written to {} in {:.1} s (result.json, session.toml, tubeN/joint.csv, tubeN/signal.csv{})",
                dir.display(),
                started.elapsed().as_secs_f64(),
                if level2_set.is_some() { ", level2/" } else { "" }
            );
            match level2_failed {
                Some(f) => Err(f),
                None => Ok(()),
            }
        }
        // A session that cannot be resumed as asked: nothing moved.
        Err(
            e @ ctcr_workflow::WorkflowError::Resume {
                problem: ctcr_workflow::ResumeError::Complete,
                ..
            },
        ) => Err(Failure::input(format!(
            "{e} (`ctcr calibrate --session` reprocesses it)"
        ))),
        Err(e @ ctcr_workflow::WorkflowError::Resume { .. }) => Err(Failure::input(format!(
            "{e}{}",
            e.not_a_session_hint()
        ))),
        // The homes are complete and written; only Level 2 is missing.
        Err(e @ ctcr_workflow::WorkflowError::Level2(_)) => Err(Failure::failed(format!(
            "{e}{} (the rotational homes are complete in {}; the poses recorded so far are in {}; run ctcr identify on them or record Level 2 again)",
            crate::failure::design_hint(&e),
            dir.join("result.json").display(),
            ctcr_workflow::layout::SessionLayout::new(&dir, robot.len())
                .level2_poses()
                .display()
        ))),
        Err(e) => {
            let kept = ctcr_workflow::session::read_result(&dir)
                .map(|r| crate::calibrate::kept(&r))
                .unwrap_or_else(|_| "nothing calibrated".into());
            Err(Failure::failed(format!(
                "{e}{} ({kept}; recorded data kept in {}; continue with ctcr run --resume {}{})",
                e.not_a_session_hint(),
                dir.display(),
                dir.display(),
                crate::failure::device_hint(&e)
            )))
        }
    }
}

/// `--level2 N`: checks that the bench tracks the tip in 3D and designs N
/// configurations for the parameters, within the rotation limit less the
/// homes' uncertainty (the rotations are commanded relative to the homes).
fn design_level2(
    robot: &Robot,
    bench: &BenchFile,
    count: usize,
    a: &RunArgs,
) -> Result<(ctcr_level2::ParamSet, Vec<ctcr_model::Joints>), Failure> {
    let kind = bench.sensor_kind().map_err(Failure::input)?;
    if kind != SensorKind::Em {
        return Err(Failure::input(format!(
            "--level2 needs the tip tracked in 3D by an EM tracker, and this bench has a {kind} sensor; add --sensor em or use a bench with an Aurora"
        )));
    }
    crate::identify::check_holdout("--level2-holdout", a.level2_holdout)?;
    let set = ctcr_level2::ParamSet::parse(&a.level2_params, robot)
        .map_err(|e| Failure::input(format!("--level2-params: {e}")))?;
    // Found out now, not after an hour of motion: the fit needs a pose per
    // parameter at the least, after the hold-out.
    let fitted = count - crate::identify::held_out_count(count, a.level2_holdout);
    if fitted < set.len() {
        return Err(Failure::input(format!(
            "--level2 {count}: {fitted} poses would be fitted for {} parameters; ask for at least {} poses (3 per parameter is better) or fewer parameters",
            set.len(),
            (set.len() as f64 / (1.0 - a.level2_holdout)).ceil() as usize
        )));
    }
    if let ctcr_bench::SensorChoice::Aurora(table) = &bench.sensor {
        if !table.contains_key("reference_to_base") && !set.has_registration() {
            crate::warn(
                "the Aurora has no reference_to_base, so its tips are in the reference tool's frame, not the base frame: set reference_to_base in the bench file or add registration to --level2-params",
            );
        }
    }
    let options = ctcr_bench::session::level2_design_options(bench);
    if options.alpha_limit_deg <= 0.0 {
        return Err(Failure::input(format!(
            "--level2: the rotation limit ±{}° leaves no room beyond the homes' uncertainty ±{}° and the ±{}° approach",
            bench.sim.alpha_limit_deg,
            bench.sim.home_spread_deg,
            ctcr_workflow::APPROACH_OVERSHOOT_DEG
        )));
    }
    let spinner = crate::progress_bar(0, "{spinner} {msg} ({elapsed})");
    spinner.enable_steady_tick(std::time::Duration::from_millis(200));
    spinner.set_message(format!("designing {count} Level-2 configurations"));
    let d = ctcr_level2::design(robot, &set, count, &options);
    spinner.finish_and_clear();
    let d = d.map_err(|e| crate::identify::design_failure(e, "--level2: "))?;
    crate::outln!(
        "Level 2: {count} configurations designed for {} ({} usable candidates)",
        set.names().join(", "),
        d.usable_candidates
    );
    Ok((set, d.configs))
}

/// Identifies Level 2 from the session's `level2/poses.csv` into `level2/`.
fn identify_level2(
    robot: &Robot,
    set: &ctcr_level2::ParamSet,
    dir: &Path,
    a: &RunArgs,
) -> Result<(), Failure> {
    let layout = ctcr_workflow::layout::SessionLayout::new(dir, robot.len());
    let path = layout.level2_poses();
    let poses = crate::identify::load_poses(&path, robot.len()).map_err(Failure::failed)?;
    crate::outln!();
    crate::identify::identify_and_write(&crate::identify::Level2Job {
        label: "Level 2",
        nominal: robot,
        set,
        poses: &poses,
        source: &path,
        holdout: a.level2_holdout,
        seed: 1,
        out: &layout.level2_dir(),
    })
    .map(|_| ())
    // The poses were recorded and read: whatever fails now is no result.
    .map_err(|f| Failure::failed(f.message))
}

/// The bag `ctcr run --mcap` writes beside the session's CSV files.
pub(crate) const SESSION_MCAP: &str = "session.mcap";

/// The ROS topic prefix of a recording folder: `/tube2/round3/from_above`
/// for `tube2/round3/from-above` (ROS names take no `-`).
pub(crate) fn recording_prefix(tube: usize, name: &str) -> String {
    let mut prefix = format!("/tube{tube}");
    for part in name.split('/').filter(|p| !p.is_empty()) {
        prefix.push('/');
        prefix.push_str(&part.replace('-', "_"));
    }
    prefix
}

/// Writes every recording of the session in `dir` (complete or cut) into
/// `DIR/session.mcap`, atomically: per recording `PREFIX/joint_states`
/// (JointState, joint `tubeN`) and `PREFIX/signal` (Float64, MagneticField
/// or PointStamped), channel metadata `folder` and `complete`. Returns the
/// path and the number of recordings.
fn write_session_mcap(
    dir: &Path,
    tubes: usize,
    kind: SensorKind,
) -> Result<(PathBuf, usize), ctcr_bag::BagError> {
    let layout = ctcr_workflow::layout::SessionLayout::new(dir, tubes);
    let tmp = dir.join(".session.mcap.tmp");
    let mut w = ctcr_bag::BagWriter::create(&tmp, ctcr_bag::WriteOptions::default())?;
    let mut n = 0;
    for tube in 1..=tubes {
        for round in layout.rounds_on_disk(tube) {
            for rec in layout.round(tube, round) {
                if !rec.has_streams() {
                    continue;
                }
                let folder = if rec.name.is_empty() {
                    format!("tube{tube}")
                } else {
                    format!("tube{tube}/{}", rec.name)
                };
                let metadata = [
                    ("folder".to_string(), folder),
                    ("complete".to_string(), rec.is_complete().to_string()),
                ]
                .into_iter()
                .collect();
                w.recording(
                    &recording_prefix(tube, &rec.name),
                    &format!("tube{tube}"),
                    &rec.path,
                    kind,
                    &metadata,
                )?;
                n += 1;
            }
        }
    }
    let failed = |path: &Path, e: std::io::Error| ctcr_bag::BagError::Write {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    w.finish()?
        .into_inner()
        .map_err(|e| failed(&tmp, e.into_error()))?;
    let path = dir.join(SESSION_MCAP);
    std::fs::rename(&tmp, &path).map_err(|e| failed(&path, e))?;
    Ok((path, n))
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
    let (robot, robot_text) = Robot::load(a.choice.robot.as_deref())?;
    let (bench, _) = bench_file(a.choice.bench.as_deref(), a.choice.sensor, None)?;
    check_settings(&bench)?;
    if let Some(n) = a.level2 {
        // The configurations `ctcr run --level2` would drive on this bench.
        let options = ctcr_bench::session::level2_design_options(&bench);
        return crate::identify::plan_level2(&robot, n, &a.level2_params, &options, a.json);
    }
    let p = Session::new(&robot, &robot_text, bench, Path::new("."))
        .plan()
        .map_err(Failure::failed)?;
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

pub(crate) fn print_plan(p: &Plan) {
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
