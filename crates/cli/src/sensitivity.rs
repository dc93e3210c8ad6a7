//! `ctcr sensitivity`: the paper's Fig. 3 study.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use ctcr_experiments::sensitivity::{Outputs, SensitivityReport};
use ctcr_sensitivity::study::{self, ConfigResult, StudySettings};
use ctcr_sensitivity::Sampling;

use crate::Failure;

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Output {
    Position,
    Orientation,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Design {
    Random,
    Sobol,
}

#[derive(clap::Args)]
pub struct Args {
    /// Robot file; default: the paper's robot.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Random robot configurations.
    #[arg(long, default_value_t = 20)]
    configs: usize,
    /// Base samples per configuration (N·(2n + 2) model solves each).
    #[arg(long, default_value_t = 5000)]
    samples: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Rotation offsets Δα_i uniform in ±this (deg).
    #[arg(long, default_value_t = 5.0)]
    alpha_range_deg: f64,
    /// Translation offsets Δβ_i uniform in ±this (mm).
    #[arg(long, default_value_t = 3.0)]
    beta_range_mm: f64,
    /// Outputs to report.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "position,orientation"
    )]
    outputs: Vec<Output>,
    /// Sample design.
    #[arg(long, value_enum, default_value_t = Design::Random)]
    design: Design,
    /// Bootstrap resamples for the confidence intervals.
    #[arg(long, default_value_t = 100)]
    resamples: usize,
    /// Output folder (sensitivity.json, sensitivity.csv, fig3-sensitivity.svg).
    #[arg(long, default_value = "sensitivity")]
    out: PathBuf,
    /// Do not write OUT/report.html.
    #[arg(long)]
    no_report: bool,
}

pub fn run(a: Args) -> Result<(), Failure> {
    let (robot, _) = ctcr_model::Robot::load(a.robot.as_deref())?;
    if a.samples < 2 || a.configs == 0 {
        return Err(Failure::input(
            "--samples must be at least 2 and --configs at least 1",
        ));
    }
    if a.alpha_range_deg.is_nan()
        || a.beta_range_mm.is_nan()
        || a.alpha_range_deg < 0.0
        || a.beta_range_mm < 0.0
    {
        return Err(Failure::input(
            "--alpha-range-deg and --beta-range-mm must be non-negative",
        ));
    }
    let settings = StudySettings {
        configs: a.configs,
        samples: a.samples,
        seed: a.seed,
        alpha_range_deg: a.alpha_range_deg,
        beta_range_mm: a.beta_range_mm,
        sampling: match a.design {
            Design::Random => Sampling::Random,
            Design::Sobol => Sampling::Sobol,
        },
        resamples: a.resamples,
    };
    let d = 2 * robot.len();
    let total = (a.configs * a.samples * (d + 2)) as u64;
    let bar = crate::progress_bar(
        total,
        "{bar:40} {pos}/{len} model solves ({per_sec}, {eta} left)",
    );
    let seen = AtomicU64::new(0);
    let started = std::time::Instant::now();
    let results = study::run(&robot, &settings, &|k| {
        seen.fetch_max(k as u64, Ordering::Relaxed);
        bar.set_position(seen.load(Ordering::Relaxed));
    })
    .map_err(|e| match e {
        study::StudyError::Setting(_) => Failure::input(e),
        study::StudyError::NoConfigs { .. } => {
            Failure::input(format!("{e}: reduce --beta-range-mm"))
        }
        other => Failure::failed(other),
    })?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let outputs = Outputs {
        position: a.outputs.contains(&Output::Position),
        orientation: a.outputs.contains(&Output::Orientation),
    };
    let report = SensitivityReport::new(robot.len(), &settings, &results, outputs);
    let names = &report.parameters;
    write_outputs(&a, &report)?;
    if !a.no_report {
        let p = ctcr_report::html::write_sensitivity_report(&a.out).map_err(Failure::failed)?;
        crate::outln!("report written to {}", p.display());
    }
    crate::outln!(
        "{} configurations × {} samples: {} model solves in {:.1} s ({:.1} µs per solve, {} threads)",
        a.configs,
        a.samples,
        total,
        secs,
        secs * 1e6 / total as f64,
        rayon::current_num_threads()
    );
    crate::outln!("mean S_T over configurations:");
    let mean = |f: &dyn Fn(&ConfigResult) -> &Vec<f64>, k: usize| {
        results.iter().map(|c| f(c)[k]).sum::<f64>() / results.len() as f64
    };
    for (k, n) in names.iter().enumerate() {
        crate::outln!(
            "  {n:<8} position {:.3}  orientation {:.3}",
            mean(&|c| &c.position.st, k),
            mean(&|c| &c.orientation.st, k)
        );
    }
    crate::outln!(
        "wrote {}/sensitivity.json, sensitivity.csv, fig3-sensitivity.svg",
        a.out.display()
    );
    Ok(())
}

fn write_outputs(a: &Args, report: &SensitivityReport) -> Result<(), Failure> {
    std::fs::create_dir_all(&a.out)
        .map_err(|e| Failure::input(format!("cannot create {}: {e}", a.out.display())))?;
    // Through a `serde_json::Value`, whose map is sorted: the key order
    // sensitivity.json has always had.
    let json = serde_json::to_value(report).map_err(Failure::failed)?;
    crate::calibrate::write_json(&a.out.join("sensitivity.json"), &json)?;
    let mut csv = Vec::new();
    report.write_csv(&mut csv).map_err(Failure::failed)?;
    crate::write_output(&a.out.join("sensitivity.csv"), &csv)?;
    ctcr_report::sensitivity_figure(
        &report.parameters,
        &report.figure_panels(),
        &report.tips_mm(),
        &a.out.join("fig3-sensitivity.svg"),
    )
    .map_err(Failure::failed)
}
