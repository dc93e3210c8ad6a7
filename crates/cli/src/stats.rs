//! `ctcr stats`: the paper's reproducibility statistics on a lab's own series,
//! and `ctcr repro`: the paper's experiment (III-B) on the simulated bench.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use ctcr_calib::stats::{summarize, Alternative, PValues, SeriesStats, Summary};
use ctcr_sensors::SensorKind;
use ctcr_sim::bench::BenchConfig;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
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
        header.iter().position(|h| h == name).ok_or_else(|| {
            Failure::input(format!(
                "{} has no column '{name}' (found: {}); expected series,tube,alpha_c_deg",
                path.display(),
                header.join(",")
            ))
        })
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

/// One repro run: its series, run index and (α_c, true home) per tube.
type RunHomes = (String, usize, Vec<(f64, f64)>);

pub fn repro(a: ReproArgs) -> Result<(), Failure> {
    if a.runs < 2 {
        return Err(Failure::input(
            "--runs must be at least 2 (σ needs two calibrations)",
        ));
    }
    if let Some(dup) = a
        .sensors
        .iter()
        .enumerate()
        .find(|(i, s)| a.sensors[..*i].contains(s))
        .map(|(_, s)| s)
    {
        return Err(Failure::input(format!(
            "--sensors names {dup} twice: each series needs its own sensor (e.g. --sensors inductive,hall,em)"
        )));
    }
    if crate::failure::is_stdout(&a.out) {
        return Err(Failure::input(
            "--out names a folder (repro.json, repro.csv, figures, sessions/); it cannot be standard output",
        ));
    }
    if !(a.manual_sigma_deg >= 0.0 && a.manual_sigma_deg.is_finite()) {
        return Err(Failure::input(
            "--manual-sigma-deg must be a non-negative number",
        ));
    }
    let (robot, robot_text) = crate::run::robot_and_text(a.robot.as_deref())?;
    std::fs::create_dir_all(&a.out)
        .map_err(|e| Failure::input(format!("cannot create {}: {e}", a.out.display())))?;
    // One manual pre-calibration per series (its true homes), then N runs.
    let jobs: Vec<(usize, SensorKind, usize)> = a
        .sensors
        .iter()
        .enumerate()
        .flat_map(|(si, &s)| (0..a.runs).map(move |r| (si, s, r)))
        .collect();
    let bar = crate::progress_bar(
        jobs.len() as u64,
        "{bar:40} {pos}/{len} calibrations ({elapsed}, {eta} left)",
    );
    let results: Vec<Result<RunHomes, String>> = jobs
        .par_iter()
        .map(|&(si, sensor, run)| {
            let cfg = BenchConfig {
                sensor,
                home_seed: Some(a.seed * 1000 + si as u64),
                seed: a.seed * 1_000_000 + si as u64 * 1000 + run as u64,
                ..BenchConfig::default()
            };
            let dir = a
                .out
                .join("sessions")
                .join(format!("{sensor}-run{:02}", run + 1));
            let session = ctcr_bench::Session::simulated(&robot, &robot_text, &cfg, &dir);
            let r = ctcr_bench::simulated::run_simulated(
                &session,
                &AtomicBool::new(false),
                &mut |_| {},
            )
            .map_err(|e| format!("{sensor} run {}: {e} (data in {})", run + 1, dir.display()))
            .map(|r| {
                (
                    sensor.to_string(),
                    run,
                    r.tubes
                        .iter()
                        .map(|t| (t.alpha_c_deg, t.true_home_deg.unwrap_or(f64::NAN)))
                        .collect(),
                )
            });
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    // Manual calibration: visual alignment, N(true home, σ_manual) per run.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed ^ 0x6d61_6e75_616c);
    let manual_homes: Vec<f64> = (0..robot.len())
        .map(|_| (rng.gen::<f64>() * 2.0 - 1.0) * 5.0)
        .collect();
    let mut table: Vec<(String, usize, usize, f64, f64)> = Vec::new(); // series, tube, run, α_c, truth
    for r in results {
        let (series, run, tubes) = r.map_err(Failure::failed)?;
        for (k, (ac, truth)) in tubes.iter().enumerate() {
            table.push((series.clone(), k + 1, run + 1, *ac, *truth));
        }
    }
    for run in 0..a.runs {
        for (k, h) in manual_homes.iter().enumerate() {
            let z: f64 = {
                let (u1, u2): (f64, f64) = (rng.gen::<f64>().max(f64::MIN_POSITIVE), rng.gen());
                (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            };
            table.push((
                "manual".into(),
                k + 1,
                run + 1,
                h + a.manual_sigma_deg * z,
                *h,
            ));
        }
    }
    table.sort_by(|x, y| (x.1, &x.0, x.2).cmp(&(y.1, &y.0, y.2)));
    let rows: Vec<(String, usize, f64)> = table.iter().map(|r| (r.0.clone(), r.1, r.3)).collect();
    let summary = analyse(&rows, 0.95, Alternative::TwoSided)?;
    print_summary(&summary, 0.95, false);
    let (stats, ps) = (&summary.series, &summary.p_values);
    let series_json: Vec<serde_json::Value> = stats
        .iter()
        .map(|s| {
            let mine: Vec<&(String, usize, usize, f64, f64)> = table
                .iter()
                .filter(|r| r.0 == s.series && r.1 == s.tube)
                .collect();
            let errs: Vec<f64> = mine.iter().map(|r| r.3 - r.4).collect();
            let m = errs.len() as f64;
            json!({
                "series": s.series, "tube": s.tube, "n": s.n,
                "values_deg": mine.iter().map(|r| r.3).collect::<Vec<_>>(),
                "mean_deg": s.mean_deg, "sigma_deg": s.sigma_deg,
                "ci_low_deg": s.ci_low_deg, "ci_high_deg": s.ci_high_deg,
                "bias_deg": errs.iter().sum::<f64>() / m,
                "rms_error_deg": (errs.iter().map(|e| e * e).sum::<f64>() / m).sqrt(),
            })
        })
        .collect();
    crate::calibrate::write_json(
        &a.out.join("repro.json"),
        &json!({"runs": a.runs, "seed": a.seed, "manual_sigma_deg": a.manual_sigma_deg, "confidence": 0.95, "series": series_json, "p_values": ps}),
    )?;
    let mut csv = String::from("series,tube,run,alpha_c_deg,true_home_deg,error_deg\n");
    for r in &table {
        csv.push_str(&format!(
            "{},{},{},{:.9},{:.9},{:.9}\n",
            r.0,
            r.1,
            r.2,
            r.3,
            r.4,
            r.3 - r.4
        ));
    }
    let csv_path = a.out.join("repro.csv");
    std::fs::write(&csv_path, csv)
        .map_err(|e| Failure::input(format!("cannot write {}: {e}", csv_path.display())))?;
    figures(
        stats,
        ps,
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
