//! The paper's reproducibility experiment (III-B) on the simulated bench:
//! per sensor series, one manual pre-calibration (its true homes) and N
//! complete calibrations; a manual (visual) alignment series beside them;
//! σ with its χ² confidence interval, the F-tests between series, and the
//! bias and RMS error of every series against the simulated truth.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use ctcr_bench::simulated::run_simulated;
use ctcr_bench::Session;
use ctcr_calib::stats::{summarize, Alternative, PValues, SeriesError, SeriesStats, Summary};
use ctcr_model::Robot;
use ctcr_sensors::SensorKind;
use ctcr_sim::bench::BenchConfig;
use ctcr_workflow::WorkflowError;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

use crate::csv_format::nine_decimals;

/// Confidence level of the σ intervals (the paper's 95 %).
pub const CONFIDENCE: f64 = 0.95;

/// The name of the manual-alignment series.
pub const MANUAL_SERIES: &str = "manual";

/// The experiment's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ReproSettings {
    /// Complete calibrations per series (at least 2).
    pub runs: usize,
    /// One series per sensor, each sensor at most once.
    pub sensors: Vec<SensorKind>,
    /// σ of the manual (visual) alignment (deg).
    pub manual_sigma_deg: f64,
    /// Seed of the experiment: every run's bench seed and the manual series.
    pub seed: u64,
}

impl ReproSettings {
    /// Checks the settings: two runs at least, no sensor twice, a
    /// non-negative manual σ.
    pub fn validate(&self) -> Result<(), ReproError> {
        if self.runs < 2 {
            return Err(ReproError::TooFewRuns { runs: self.runs });
        }
        if let Some(dup) = self
            .sensors
            .iter()
            .enumerate()
            .find(|(i, s)| self.sensors[..*i].contains(s))
            .map(|(_, s)| *s)
        {
            return Err(ReproError::SensorTwice(dup));
        }
        if !(self.manual_sigma_deg >= 0.0 && self.manual_sigma_deg.is_finite()) {
            return Err(ReproError::ManualSigma {
                sigma_deg: self.manual_sigma_deg,
            });
        }
        Ok(())
    }
}

/// What stops the experiment.
#[derive(Debug, thiserror::Error)]
pub enum ReproError {
    /// Fewer than two runs per series.
    #[error("{runs} run(s) per series: σ needs at least two calibrations")]
    TooFewRuns {
        /// The runs asked for.
        runs: usize,
    },
    /// A sensor named twice.
    #[error("the sensor {0} is named twice: each series needs its own sensor")]
    SensorTwice(SensorKind),
    /// The manual σ is negative or not a number.
    #[error("the manual alignment's σ ({sigma_deg} deg) must be a non-negative number")]
    ManualSigma {
        /// The σ asked for (deg).
        sigma_deg: f64,
    },
    /// A calibration run failed.
    #[error("{sensor} run {run}: {source} (data in {})", dir.display())]
    Run {
        /// The run's sensor.
        sensor: SensorKind,
        /// The run (1-based).
        run: usize,
        /// Its session folder.
        dir: PathBuf,
        /// Why it failed (boxed: a workflow error is large).
        #[source]
        source: Box<WorkflowError>,
    },
    /// The calibrations cannot be summarised.
    #[error(transparent)]
    Statistics(#[from] SeriesError),
}

/// One calibration of `repro.csv`: columns
/// `series,tube,run,alpha_c_deg,true_home_deg,error_deg`, angles with nine
/// decimals.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReproRow {
    /// Series: a sensor or [`MANUAL_SERIES`].
    pub series: String,
    /// Tube (1-based).
    pub tube: usize,
    /// Run (1-based).
    pub run: usize,
    /// The calibrated home (deg).
    #[serde(serialize_with = "nine_decimals")]
    pub alpha_c_deg: f64,
    /// The simulated true home (deg; NaN when the bench has none).
    #[serde(serialize_with = "nine_decimals")]
    pub true_home_deg: f64,
    /// `alpha_c_deg − true_home_deg` (deg).
    #[serde(serialize_with = "nine_decimals")]
    pub error_deg: f64,
}

/// One series and tube of `repro.json`: the statistics, the values and the
/// accuracy against the truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReproSeries {
    /// σ, its interval and the mean.
    #[serde(flatten)]
    pub stats: SeriesStats,
    /// The calibrated homes, in run order (deg).
    pub values_deg: Vec<f64>,
    /// Mean error against the simulated truth (deg).
    pub bias_deg: f64,
    /// RMS error against the simulated truth (deg).
    pub rms_error_deg: f64,
}

/// `repro.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReproStudy {
    /// Calibrations per series.
    pub runs: usize,
    /// Seed of the experiment.
    pub seed: u64,
    /// σ of the manual alignment (deg).
    pub manual_sigma_deg: f64,
    /// Confidence level of the σ intervals.
    pub confidence: f64,
    /// Per series and tube.
    pub series: Vec<ReproSeries>,
    /// Per tube, the F-test p-values between series.
    pub p_values: Vec<PValues>,
}

/// The experiment's outcome: the study for `repro.json`, the rows for
/// `repro.csv`, and the summary (with its notes) for the printed table.
#[derive(Debug, Clone, PartialEq)]
pub struct Repro {
    /// `repro.json`.
    pub study: ReproStudy,
    /// `repro.csv`, ordered by tube, series and run.
    pub rows: Vec<ReproRow>,
    /// σ, intervals, p-values and the series that could not be summarised.
    pub summary: Summary,
}

impl Repro {
    /// Writes `repro.csv`.
    pub fn write_csv(&self, out: impl std::io::Write) -> Result<(), csv::Error> {
        crate::csv_format::write_records(&self.rows, out)
    }
}

/// The session folder of a run (0-based `run`) under the experiment's
/// folder: `sessions/{sensor}-runNN`.
pub fn session_dir(out: &Path, sensor: SensorKind, run: usize) -> PathBuf {
    out.join("sessions")
        .join(format!("{sensor}-run{:02}", run + 1))
}

/// Runs the experiment: every sensor series on the simulated bench (in
/// parallel, each run's session under `out`, see [`session_dir`]), then the
/// manual series; `progress` is called once per finished calibration.
pub fn run(
    robot: &Robot,
    robot_toml: &str,
    settings: &ReproSettings,
    out: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<Repro, ReproError> {
    settings.validate()?;
    let seed = settings.seed;
    // One manual pre-calibration per series (its true homes), then N runs.
    let jobs: Vec<(usize, SensorKind, usize)> = settings
        .sensors
        .iter()
        .enumerate()
        .flat_map(|(si, &s)| (0..settings.runs).map(move |r| (si, s, r)))
        .collect();
    let results: Vec<Result<Vec<ReproRow>, ReproError>> = jobs
        .par_iter()
        .map(|&(si, sensor, run)| {
            let cfg = BenchConfig {
                sensor,
                home_seed: Some(seed * 1000 + si as u64),
                seed: seed * 1_000_000 + si as u64 * 1000 + run as u64,
                ..BenchConfig::default()
            };
            let dir = session_dir(out, sensor, run);
            let session = Session::simulated(robot, robot_toml, &cfg, &dir);
            let r = run_simulated(&session, &AtomicBool::new(false), &mut |_| {})
                .map_err(|source| ReproError::Run {
                    sensor,
                    run: run + 1,
                    dir: dir.clone(),
                    source: Box::new(source),
                })
                .map(|r| {
                    r.tubes
                        .iter()
                        .enumerate()
                        .map(|(k, t)| {
                            row(
                                sensor.to_string(),
                                k + 1,
                                run + 1,
                                t.alpha_c_deg,
                                t.true_home_deg.unwrap_or(f64::NAN),
                            )
                        })
                        .collect()
                });
            progress();
            r
        })
        .collect();
    let mut rows = Vec::new();
    for r in results {
        rows.extend(r?);
    }
    rows.extend(manual_series(robot.len(), settings));
    rows.sort_by(|x, y| (x.tube, &x.series, x.run).cmp(&(y.tube, &y.series, y.run)));
    let values: Vec<(String, usize, f64)> = rows
        .iter()
        .map(|r| (r.series.clone(), r.tube, r.alpha_c_deg))
        .collect();
    let summary = summarize(&values, CONFIDENCE, Alternative::TwoSided)?;
    let series = summary.series.iter().map(|s| accuracy(s, &rows)).collect();
    Ok(Repro {
        study: ReproStudy {
            runs: settings.runs,
            seed,
            manual_sigma_deg: settings.manual_sigma_deg,
            confidence: CONFIDENCE,
            series,
            p_values: summary.p_values.clone(),
        },
        rows,
        summary,
    })
}

fn row(series: String, tube: usize, run: usize, alpha_c_deg: f64, true_home_deg: f64) -> ReproRow {
    ReproRow {
        series,
        tube,
        run,
        alpha_c_deg,
        true_home_deg,
        error_deg: alpha_c_deg - true_home_deg,
    }
}

/// The manual (visual) alignment: true homes uniform in ±5°, each run
/// N(true home, σ_manual) per tube.
fn manual_series(tubes: usize, settings: &ReproSettings) -> Vec<ReproRow> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(settings.seed ^ 0x6d61_6e75_616c);
    let homes_deg: Vec<f64> = (0..tubes)
        .map(|_| (rng.gen::<f64>() * 2.0 - 1.0) * 5.0)
        .collect();
    let mut rows = Vec::new();
    for run in 0..settings.runs {
        for (k, h) in homes_deg.iter().enumerate() {
            // Box–Muller: one standard normal from two uniforms.
            let z: f64 = {
                let (u1, u2): (f64, f64) = (rng.gen::<f64>().max(f64::MIN_POSITIVE), rng.gen());
                (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            };
            rows.push(row(
                MANUAL_SERIES.into(),
                k + 1,
                run + 1,
                h + settings.manual_sigma_deg * z,
                *h,
            ));
        }
    }
    rows
}

/// A series' statistics with its values and its bias and RMS error.
fn accuracy(s: &SeriesStats, rows: &[ReproRow]) -> ReproSeries {
    let mine: Vec<&ReproRow> = rows
        .iter()
        .filter(|r| r.series == s.series && r.tube == s.tube)
        .collect();
    let m = mine.len() as f64;
    ReproSeries {
        stats: s.clone(),
        values_deg: mine.iter().map(|r| r.alpha_c_deg).collect(),
        bias_deg: mine.iter().map(|r| r.error_deg).sum::<f64>() / m,
        rms_error_deg: (mine.iter().map(|r| r.error_deg * r.error_deg).sum::<f64>() / m).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(runs: usize, manual_sigma_deg: f64) -> ReproSettings {
        ReproSettings {
            runs,
            sensors: vec![SensorKind::Inductive, SensorKind::Em],
            manual_sigma_deg,
            seed: 3,
        }
    }

    /// repro.csv's contract: the columns in this order and the angles with
    /// nine decimals (what scripts and the docs read), NaN for no truth.
    #[test]
    fn repro_csv_keeps_its_columns_and_nine_decimals() {
        let repro = Repro {
            study: ReproStudy {
                runs: 2,
                seed: 1,
                manual_sigma_deg: 0.5,
                confidence: CONFIDENCE,
                series: Vec::new(),
                p_values: Vec::new(),
            },
            rows: vec![
                row("em".into(), 1, 1, -0.25, -0.5),
                row(MANUAL_SERIES.into(), 2, 10, 1.0 / 3.0, f64::NAN),
            ],
            summary: Summary {
                series: Vec::new(),
                p_values: Vec::new(),
                notes: Vec::new(),
            },
        };
        let mut out = Vec::new();
        repro.write_csv(&mut out).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "series,tube,run,alpha_c_deg,true_home_deg,error_deg\n\
             em,1,1,-0.250000000,-0.500000000,0.250000000\n\
             manual,2,10,0.333333333,NaN,NaN\n"
        );
    }

    /// The manual alignment is N(true home, σ): with σ = 0 every run hits
    /// the truth, and over many runs the sample σ approaches the setting.
    #[test]
    fn the_manual_series_scatters_around_its_homes_with_the_given_sigma() {
        let exact = manual_series(3, &settings(4, 0.0));
        assert_eq!(exact.len(), 12);
        assert!(exact
            .iter()
            .all(|r| r.error_deg == 0.0 && r.true_home_deg.abs() <= 5.0));
        let runs = 4000;
        let rows = manual_series(2, &settings(runs, 0.5));
        for tube in 1..=2 {
            let e: Vec<f64> = rows
                .iter()
                .filter(|r| r.tube == tube)
                .map(|r| r.error_deg)
                .collect();
            assert_eq!(e.len(), runs);
            let mean = e.iter().sum::<f64>() / runs as f64;
            let sd =
                (e.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (runs - 1) as f64).sqrt();
            // 4000 draws: σ's standard error is σ/√(2N) ≈ 0.0056, the mean's 0.008.
            assert!((sd - 0.5).abs() < 0.03, "tube {tube}: σ = {sd}");
            assert!(mean.abs() < 0.04, "tube {tube}: mean = {mean}");
        }
        // The same seed gives the same series.
        assert_eq!(rows, manual_series(2, &settings(runs, 0.5)));
    }

    /// Settings are refused before anything runs: one run, a sensor twice,
    /// a negative or NaN manual σ.
    #[test]
    fn unusable_settings_are_refused_with_their_kind() {
        assert!(matches!(
            settings(1, 0.5).validate(),
            Err(ReproError::TooFewRuns { runs: 1 })
        ));
        let mut twice = settings(2, 0.5);
        twice.sensors = vec![SensorKind::Hall, SensorKind::Em, SensorKind::Hall];
        assert!(matches!(
            twice.validate(),
            Err(ReproError::SensorTwice(SensorKind::Hall))
        ));
        for sigma in [-0.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                settings(2, sigma).validate(),
                Err(ReproError::ManualSigma { .. })
            ));
        }
        assert!(settings(2, 0.0).validate().is_ok());
    }
}
