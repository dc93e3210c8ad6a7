//! `ctcr fk`: forward kinematics, one configuration or a CSV batch.

use std::path::{Path, PathBuf};

use ctcr_experiments::csv_format::{nine_decimals, six_decimals, write_records};
use ctcr_model::{FkSolution, FkSolver, Joints, ModelError, Robot};
use indicatif::ProgressBar;
use rayon::prelude::*;
use serde_json::json;

use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// Robot file (robot.toml); default: the paper's three-tube robot.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Rotations α_i (deg), innermost first: a1,a2,a3.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    alpha_deg: Vec<f64>,
    /// Translations β_i (mm, ≤ 0), innermost first: b1,b2,b3.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    beta_mm: Vec<f64>,
    /// Print the result as JSON (standard output, also under --quiet).
    #[arg(long)]
    json: bool,
    /// Write the backbone (s_mm,x_mm,y_mm,z_mm) to this CSV file (`-`:
    /// standard output, the summary then goes to stderr).
    #[arg(long)]
    backbone: Option<PathBuf>,
    /// Backbone sample spacing (mm).
    #[arg(long, default_value_t = 1.0)]
    backbone_step_mm: f64,
    /// Batch input: CSV with alpha1_deg..alphaN_deg,beta1_mm..betaN_mm.
    #[arg(long, requires = "out", conflicts_with_all = ["alpha_deg", "beta_mm", "backbone"])]
    configs: Option<PathBuf>,
    /// Batch output CSV (`-`: standard output).
    #[arg(long, requires = "configs")]
    out: Option<PathBuf>,
    /// Integration error allowed at the tip (mm); the solver picks its
    /// steps from it.
    #[arg(long, default_value_t = FkSolver::default().tolerance_mm)]
    tolerance_mm: f64,
}

/// One backbone sample of `--backbone`'s CSV: arc length with six
/// decimals, the position with nine.
#[derive(serde::Serialize)]
struct BackboneRow {
    #[serde(serialize_with = "six_decimals")]
    s_mm: f64,
    #[serde(serialize_with = "nine_decimals")]
    x_mm: f64,
    #[serde(serialize_with = "nine_decimals")]
    y_mm: f64,
    #[serde(serialize_with = "nine_decimals")]
    z_mm: f64,
}

/// Unusable joints are input errors; a solve that fails is not.
fn model_failure(e: ModelError) -> Failure {
    match e {
        ModelError::NotConverged { .. } | ModelError::Singular => Failure::failed(e),
        other => Failure::input(other),
    }
}

pub fn run(a: Args) -> Result<(), Failure> {
    let (robot, _) = Robot::load(a.robot.as_deref())?;
    if !(a.tolerance_mm.is_finite() && a.tolerance_mm > 0.0) {
        return Err(Failure::input(format!(
            "--tolerance-mm {} is not a positive length; give e.g. 0.0001",
            a.tolerance_mm
        )));
    }
    let solver = FkSolver {
        tolerance_mm: a.tolerance_mm,
        ..FkSolver::default()
    };
    if let (Some(configs), Some(out)) = (&a.configs, &a.out) {
        return batch(&robot, &solver, configs, out);
    }
    let n = robot.len();
    if a.alpha_deg.len() != n || a.beta_mm.len() != n {
        return Err(Failure::input(format!(
            "robot '{}' has {n} tubes: give --alpha-deg and --beta-mm with {n} comma-separated values each",
            robot.name
        )));
    }
    let backbone_to_stdout = a.backbone.as_deref().is_some_and(crate::failure::is_stdout);
    if backbone_to_stdout && a.json {
        return Err(Failure::input(
            "--json prints to standard output: write the backbone to a file, or drop --json",
        ));
    }
    let q = Joints::from_deg_mm(&a.alpha_deg, &a.beta_mm);
    let sol = match solver.solve(&robot, &q) {
        Ok(s) => s,
        Err(e) => {
            if a.json && matches!(e, ModelError::NotConverged { .. } | ModelError::Singular) {
                let text = json!({"converged": false, "error": e.to_string()}).to_string() + "\n";
                crate::write_output(Path::new("-"), text.as_bytes())?;
            }
            return Err(model_failure(e));
        }
    };
    if let Some(path) = &a.backbone {
        if a.backbone_step_mm.is_nan() || a.backbone_step_mm <= 0.0 {
            return Err(Failure::input(
                "--backbone-step-mm must be a positive length",
            ));
        }
        let bb = solver
            .backbone(&robot, &q, &sol, a.backbone_step_mm * 1e-3)
            .map_err(model_failure)?;
        let rows = bb.iter().map(|p| {
            let v = p.position_m * 1e3;
            BackboneRow {
                s_mm: p.s_m * 1e3,
                x_mm: v.x,
                y_mm: v.y,
                z_mm: v.z,
            }
        });
        let mut csv = Vec::new();
        write_records(rows, &mut csv).map_err(Failure::failed)?;
        crate::write_output(path, &csv)?;
    }
    if a.json {
        let text = serde_json::to_string_pretty(&solution_json(&sol)).map_err(Failure::failed)?;
        crate::write_output(Path::new("-"), (text + "\n").as_bytes())?;
    } else if !crate::quiet() {
        let (p, t) = (sol.tip_m * 1e3, sol.tangent());
        let lines = [
            format!("tip      [{:.6}, {:.6}, {:.6}] mm", p.x, p.y, p.z),
            format!("tangent  [{:.8}, {:.8}, {:.8}]", t.x, t.y, t.z),
            format!(
                "u_z(0)   {:?} 1/m ({} Newton iterations, residual {:.1e} 1/m, stability σ_min {:.3})",
                sol.uz0_per_m
                    .iter()
                    .map(|u| (u * 1e6).round() / 1e6)
                    .collect::<Vec<_>>(),
                sol.iterations,
                sol.residual_per_m,
                sol.min_singular_value()
            ),
        ];
        for l in lines {
            // The backbone owns standard output when it is written there.
            if backbone_to_stdout {
                eprintln!("{l}");
            } else {
                crate::outln!("{l}");
            }
        }
    }
    Ok(())
}

fn solution_json(sol: &FkSolution) -> serde_json::Value {
    let p = sol.tip_m * 1e3;
    let t = sol.tangent();
    let f = sol.frame;
    json!({
        "tip_mm": [p.x, p.y, p.z],
        "tangent": [t.x, t.y, t.z],
        "converged": true,
        "uz0_per_m": sol.uz0_per_m,
        "iterations": sol.iterations,
        "residual_per_m": sol.residual_per_m,
        "min_singular_value": sol.min_singular_value(),
        "frame": [[f[(0, 0)], f[(0, 1)], f[(0, 2)]], [f[(1, 0)], f[(1, 1)], f[(1, 2)]], [f[(2, 0)], f[(2, 1)], f[(2, 2)]]],
    })
}

/// One parsed batch row: its 1-based data-row number and joints, or why not.
type Row = (usize, Vec<String>, Result<Joints, String>);

fn batch(robot: &Robot, solver: &FkSolver, configs: &Path, out: &Path) -> Result<(), Failure> {
    let n = robot.len();
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .flexible(true)
        .trim(csv::Trim::All)
        .from_path(configs)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", configs.display())))?;
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| Failure::input(format!("{}: {e}", configs.display())))?
        .iter()
        .map(str::to_string)
        .collect();
    let needs = format!("a {n}-tube robot needs alpha1_deg..alpha{n}_deg,beta1_mm..beta{n}_mm");
    let find = |name: &str| crate::failure::column(&header, name, configs, &needs);
    let alpha_cols: Vec<usize> = (1..=n)
        .map(|i| find(&format!("alpha{i}_deg")))
        .collect::<Result<_, _>>()?;
    let beta_cols: Vec<usize> = (1..=n)
        .map(|i| find(&format!("beta{i}_mm")))
        .collect::<Result<_, _>>()?;
    let mut rows: Vec<Row> = Vec::new();
    for (k, rec) in reader.records().enumerate() {
        let row = k + 1;
        let rec = match rec {
            Ok(r) => r,
            Err(e) => {
                rows.push((row, vec![], Err(format!("unreadable row: {e}"))));
                continue;
            }
        };
        let fields: Vec<String> = rec.iter().map(str::to_string).collect();
        let num = |c: usize| -> Result<f64, String> {
            let f = fields
                .get(c)
                .ok_or_else(|| format!("missing column '{}'", header[c]))?;
            f.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("'{f}' in column '{}' is not a finite number", header[c]))
        };
        let parsed = (|| {
            let alpha: Vec<f64> = alpha_cols
                .iter()
                .map(|&c| num(c))
                .collect::<Result<_, _>>()?;
            let beta: Vec<f64> = beta_cols
                .iter()
                .map(|&c| num(c))
                .collect::<Result<_, _>>()?;
            Ok(Joints::from_deg_mm(&alpha, &beta))
        })();
        rows.push((row, fields, parsed));
    }
    if rows.is_empty() {
        return Err(Failure::input(format!(
            "{} holds no configurations (only a header)",
            configs.display()
        )));
    }
    let bar = if rows.len() >= 2000 {
        crate::progress_bar(
            rows.len() as u64,
            "{bar:40} {pos}/{len} configurations ({eta} left)",
        )
    } else {
        ProgressBar::hidden()
    };
    let results: Vec<Result<FkSolution, String>> = rows
        .par_iter()
        .map(|(_, _, q)| {
            let r = match q {
                Ok(q) => solver.solve(robot, q).map_err(|e| e.to_string()),
                Err(e) => Err(e.clone()),
            };
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    // Built in memory, written once: `-` and files alike.
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head = header.clone();
    for c in [
        "tip_x_mm",
        "tip_y_mm",
        "tip_z_mm",
        "tangent_x",
        "tangent_y",
        "tangent_z",
        "converged",
        "error",
    ] {
        head.push(c.to_string());
    }
    let write_err = |e: csv::Error| Failure::input(format!("cannot write {}: {e}", out.display()));
    w.write_record(&head).map_err(write_err)?;
    let mut failed = 0;
    for ((row, fields, _), res) in rows.iter().zip(&results) {
        let mut rec: Vec<String> = (0..header.len())
            .map(|c| fields.get(c).cloned().unwrap_or_default())
            .collect();
        match res {
            Ok(s) => {
                let (p, t) = (s.tip_m * 1e3, s.tangent());
                for v in [p.x, p.y, p.z] {
                    rec.push(format!("{v:.9}"));
                }
                for v in [t.x, t.y, t.z] {
                    rec.push(format!("{v:.12}"));
                }
                rec.push("true".into());
                rec.push(String::new());
            }
            Err(e) => {
                failed += 1;
                crate::warn(format!("row {row}: {e}"));
                rec.extend(std::iter::repeat_n("nan".to_string(), 6));
                rec.push("false".into());
                rec.push(e.clone());
            }
        }
        w.write_record(&rec).map_err(write_err)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Failure::input(format!("cannot write {}: {e}", out.display())))?;
    crate::write_output(out, &bytes)?;
    if !crate::quiet() {
        eprintln!(
            "solved {} of {} configurations{}; wrote {}",
            rows.len() - failed,
            rows.len(),
            if failed > 0 {
                format!(" ({failed} reported above)")
            } else {
                String::new()
            },
            if crate::failure::is_stdout(out) {
                "standard output".to_string()
            } else {
                out.display().to_string()
            }
        );
    }
    if failed == rows.len() {
        return Err(Failure::failed(format!(
            "no configuration of {} could be solved (see the error column of {})",
            configs.display(),
            out.display()
        )));
    }
    Ok(())
}
