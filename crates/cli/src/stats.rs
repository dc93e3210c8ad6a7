//! `ctcr stats`: the paper's reproducibility statistics on a lab's own series,
//! and `ctcr repro`: the paper's experiment (III-B) on the simulated bench.

use std::path::{Path, PathBuf};

use ctcr_calib::stats::{summarize, Alternative, PValues, SeriesStats, Summary};
use ctcr_experiments::repro::{self, ReproError, ReproSettings};
use ctcr_sensors::SensorKind;
use serde_json::json;

use crate::Failure;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Tail {
    TwoSided,
    Greater,
    Less,
}

impl From<Tail> for Alternative {
    fn from(t: Tail) -> Self {
        match t {
            Tail::TwoSided => Alternative::TwoSided,
            Tail::Greater => Alternative::Greater,
            Tail::Less => Alternative::Less,
        }
    }
}

#[derive(clap::Args)]
pub struct StatsArgs {
    /// CSV with columns series,tube,alpha_c_deg (one row per calibration).
    file: PathBuf,
    /// Confidence level of the σ interval.
    #[arg(long, default_value_t = 0.95)]
    confidence: f64,
    /// F-test alternative.
    #[arg(long, value_enum, default_value_t = Tail::TwoSided)]
    alternative: Tail,
    /// Write the statistics as JSON (`-`: standard output).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write the σ figure (like the paper's Fig. 8) to this .svg or .png; the
    /// p-value figure (Fig. 9) goes beside it with `-pvalues` in its name.
    #[arg(long)]
    plot: Option<PathBuf>,
}

fn read_rows(path: &Path) -> Result<Vec<(String, usize, f64)>, Failure> {
    let bytes = std::fs::read(path)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", path.display())))?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        Failure::input(format!(
            "{} is not UTF-8 text (invalid byte at {}); export the series as CSV",
            path.display(),
            e.valid_up_to()
        ))
    })?;
    // The same separators as `ctcr calibrate`: comma or tab, not semicolon.
    let delimiter = ctcr_calib::io::delimiter(path, text)?;
    let mut r = csv::ReaderBuilder::new()
        .delimiter(delimiter)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(&bytes[..]);
    let header: Vec<String> = r
        .headers()
        .map_err(|e| Failure::input(format!("{} is not a readable CSV: {e}", path.display())))?
        .iter()
        .map(str::to_string)
        .collect();
    let col = |name: &str| {
        crate::failure::column(&header, name, path, "expected series,tube,alpha_c_deg")
    };
    let (cs, ct, ca) = (col("series")?, col("tube")?, col("alpha_c_deg")?);
    let mut rows = Vec::new();
    for (k, rec) in r.records().enumerate() {
        let line = k + 2;
        let rec =
            rec.map_err(|e| Failure::input(format!("{} line {line}: {e}", path.display())))?;
        let get = |c: usize| rec.get(c).unwrap_or("").to_string();
        let tube: usize = get(ct).parse().ok().filter(|t| *t >= 1).ok_or_else(|| {
            Failure::input(format!(
                "{} line {line}: tube '{}' is not a tube number (1, 2, …)",
                path.display(),
                get(ct)
            ))
        })?;
        let a: f64 = get(ca)
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| {
                Failure::input(format!(
                    "{} line {line}: alpha_c_deg '{}' is not a finite number",
                    path.display(),
                    get(ca)
                ))
            })?;
        rows.push((get(cs), tube, a));
    }
    if rows.is_empty() {
        return Err(Failure::input(format!(
            "{} holds no calibrations",
            path.display()
        )));
    }
    Ok(rows)
}

fn analyse(
    rows: &[(String, usize, f64)],
    level: f64,
    alt: Alternative,
) -> Result<Summary, Failure> {
    summarize(rows, level, alt).map_err(Failure::input)
}

/// The statistics table, p-values and notes; on stderr when stdout carries
/// JSON (`--json -`).
fn print_summary(summary: &Summary, level: f64, to_stderr: bool) {
    if crate::quiet() {
        return;
    }
    let text = String::from_utf8_lossy(&stats_text(summary, level)).into_owned();
    if to_stderr {
        eprint!("{text}");
    } else {
        crate::out!("{text}");
    }
}

/// [`print_summary`]'s text.
fn stats_text(summary: &Summary, level: f64) -> Vec<u8> {
    use std::io::Write as _;
    let mut out = Vec::new();
    // Writing to memory cannot fail.
    let _ = writeln!(
        out,
        "series        tube    N   mean (deg)     sigma (deg)   {:.0} % CI of sigma (deg)",
        level * 100.0
    );
    for s in &summary.series {
        let _ = writeln!(
            out,
            "{:<12}  {:>4}  {:>3}  {:>+11.5}  {:>13.6}   [{:.6}, {:.6}]",
            s.series, s.tube, s.n, s.mean_deg, s.sigma_deg, s.ci_low_deg, s.ci_high_deg
        );
    }
    for m in summary.p_values.iter().filter(|m| !m.series.is_empty()) {
        let _ = writeln!(out, "F-test p-values, tube {}:", m.tube);
        let _ = write!(out, "{:<12}", "");
        for s in &m.series {
            let _ = write!(out, "  {s:>11}");
        }
        let _ = writeln!(out);
        for (a, row) in m.p.iter().enumerate() {
            let _ = write!(out, "{:<12}", m.series[a]);
            for p in row {
                let _ = write!(out, "  {p:>11.3e}");
            }
            let _ = writeln!(out);
        }
    }
    for n in &summary.notes {
        let _ = writeln!(
            out,
            "note: series '{}', tube {} (N = {}, mean {:+.5} deg): {}",
            n.series, n.tube, n.n, n.mean_deg, n.reason
        );
    }
    out
}

fn figures(
    stats: &[SeriesStats],
    ps: &[PValues],
    sigma_path: &Path,
    p_path: &Path,
) -> Result<(), Failure> {
    crate::figure::write(sigma_path, "--plot", |p| {
        ctcr_report::reproducibility_figure(stats, p)
    })?;
    crate::figure::write(p_path, "--plot", |p| ctcr_report::pvalue_figure(ps, p))
}

pub fn stats(a: StatsArgs) -> Result<(), Failure> {
    if !(a.confidence > 0.0 && a.confidence < 1.0) {
        return Err(Failure::input(
            "--confidence must lie strictly between 0 and 1",
        ));
    }
    let pvalue_path = match &a.plot {
        Some(p) => {
            crate::figure::format_of(p, "--plot")?;
            let stem = p
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "stats".into());
            let ext = p
                .extension()
                .map(|e| e.to_string_lossy().to_string())
                .unwrap_or_else(|| "svg".into());
            Some(p.with_file_name(format!("{stem}-pvalues.{ext}")))
        }
        None => None,
    };
    let rows = read_rows(&a.file)?;
    let summary = analyse(&rows, a.confidence, a.alternative.into())?;
    let json_to_stdout = a.json.as_deref().is_some_and(crate::failure::is_stdout);
    print_summary(&summary, a.confidence, json_to_stdout);
    if let Some(p) = &a.json {
        crate::calibrate::write_json(
            p,
            &json!({"confidence": a.confidence, "series": summary.series, "p_values": summary.p_values, "notes": summary.notes}),
        )?;
    }
    if summary.series.is_empty() {
        return Err(Failure::failed(format!(
            "no series in {} has two or more calibrations of a tube: σ needs N ≥ 2",
            a.file.display()
        )));
    }
    if let (Some(p), Some(pv)) = (&a.plot, &pvalue_path) {
        figures(&summary.series, &summary.p_values, p, pv)?;
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct ReproArgs {
    /// Complete calibrations per series.
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Sensor series to run, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "inductive,hall,em")]
    sensors: Vec<SensorKind>,
    /// σ of the manual (visual) calibration series (deg).
    #[arg(long, default_value_t = 0.5)]
    manual_sigma_deg: f64,
    /// Seed of the experiment.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder (repro.json, repro.csv, figures, sessions/).
    #[arg(long, default_value = "repro")]
    out: PathBuf,
    /// Robot file; default: the paper's robot.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Do not write OUT/report.html.
    #[arg(long)]
    no_report: bool,
}

pub fn repro(a: ReproArgs) -> Result<(), Failure> {
    let settings = ReproSettings {
        runs: a.runs,
        sensors: a.sensors.clone(),
        manual_sigma_deg: a.manual_sigma_deg,
        seed: a.seed,
    };
    settings.validate().map_err(repro_failure)?;
    if crate::failure::is_stdout(&a.out) {
        return Err(Failure::input(
            "--out names a folder (repro.json, repro.csv, figures, sessions/); it cannot be standard output",
        ));
    }
    let (robot, robot_text) = ctcr_model::Robot::load(a.robot.as_deref())?;
    std::fs::create_dir_all(&a.out)
        .map_err(|e| Failure::input(format!("cannot create {}: {e}", a.out.display())))?;
    let jobs = a.sensors.len() * a.runs;
    let bar = crate::progress_bar(
        jobs as u64,
        "{bar:40} {pos}/{len} calibrations ({elapsed}, {eta} left)",
    );
    let result = repro::run(&robot, &robot_text, &settings, &a.out, &|| bar.inc(1));
    bar.finish_and_clear();
    let r = result.map_err(repro_failure)?;
    print_summary(&r.summary, repro::CONFIDENCE, false);
    // Through a `serde_json::Value`, whose map is sorted: the key order
    // repro.json has always had.
    let study = serde_json::to_value(&r.study).map_err(Failure::failed)?;
    crate::calibrate::write_json(&a.out.join("repro.json"), &study)?;
    let mut csv = Vec::new();
    r.write_csv(&mut csv).map_err(Failure::failed)?;
    crate::write_output(&a.out.join("repro.csv"), &csv)?;
    figures(
        &r.summary.series,
        &r.summary.p_values,
        &a.out.join("fig8-sigma.svg"),
        &a.out.join("fig9-pvalues.svg"),
    )?;
    crate::outln!(
        "wrote {}/repro.json, repro.csv, fig8-sigma.svg, fig9-pvalues.svg and sessions/",
        a.out.display()
    );
    if !a.no_report {
        let p = ctcr_report::html::write_repro_report(&a.out).map_err(Failure::failed)?;
        crate::outln!("report written to {}", p.display());
    }
    Ok(())
}

/// The experiment's refusals as the flags that caused them.
fn repro_failure(e: ReproError) -> Failure {
    match e {
        ReproError::TooFewRuns { .. } => {
            Failure::input("--runs must be at least 2 (σ needs two calibrations)")
        }
        ReproError::SensorTwice(s) => Failure::input(format!(
            "--sensors names {s} twice: each series needs its own sensor (e.g. --sensors inductive,hall,em)"
        )),
        ReproError::ManualSigma { .. } => {
            Failure::input("--manual-sigma-deg must be a non-negative number")
        }
        ReproError::Statistics(e) => Failure::input(e),
        e @ ReproError::Run { .. } => Failure::failed(e),
    }
}
