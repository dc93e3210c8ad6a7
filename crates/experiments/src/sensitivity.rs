//! The files of the paper's Fig. 3 study (`ctcr sensitivity`):
//! `sensitivity.json` (settings and, per configuration, the indices of the
//! outputs asked for), `sensitivity.csv` (one row per configuration, output
//! and parameter) and the figure's panels.

use ctcr_sensitivity::study::{parameter_names, ConfigResult, ConfigSummary, StudySettings};
use ctcr_sensitivity::Indices;
use serde::Serialize;

use crate::csv_format::six_decimals;

/// Which outputs a report holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outputs {
    /// The tip position error.
    pub position: bool,
    /// The tip orientation error.
    pub orientation: bool,
}

/// One configuration of `sensitivity.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ConfigReport {
    /// The configuration and its mean errors (the study's own).
    #[serde(flatten)]
    pub summary: ConfigSummary,
    /// Indices for the tip position error, when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position: Option<Indices>,
    /// Indices for the tip orientation error, when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub orientation: Option<Indices>,
}

/// `sensitivity.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SensitivityReport {
    /// Parameter names in design order (`dalpha1`.., `dbeta1`..).
    pub parameters: Vec<String>,
    /// Base samples per configuration.
    pub samples: usize,
    /// Seed of the study.
    pub seed: u64,
    /// Δα_i range: uniform in ±this (deg).
    pub alpha_range_deg: f64,
    /// Δβ_i range: uniform in ±this (mm).
    pub beta_range_mm: f64,
    /// Per configuration.
    pub configurations: Vec<ConfigReport>,
}

/// One row of `sensitivity.csv`: columns
/// `config,output,parameter,S1,S1_conf,ST,ST_conf,tip_x_mm,tip_y_mm,tip_z_mm`,
/// numbers with six decimals.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensitivityRow<'a> {
    /// Configuration number (1-based).
    pub config: usize,
    /// `position` or `orientation`.
    pub output: &'static str,
    /// Parameter name.
    pub parameter: &'a str,
    /// First-order index.
    #[serde(rename = "S1", serialize_with = "six_decimals")]
    pub s1: f64,
    /// Its confidence half-width.
    #[serde(rename = "S1_conf", serialize_with = "six_decimals")]
    pub s1_conf: f64,
    /// Total-order index.
    #[serde(rename = "ST", serialize_with = "six_decimals")]
    pub st: f64,
    /// Its confidence half-width.
    #[serde(rename = "ST_conf", serialize_with = "six_decimals")]
    pub st_conf: f64,
    /// Nominal tip x (mm).
    #[serde(serialize_with = "six_decimals")]
    pub tip_x_mm: f64,
    /// Nominal tip y (mm).
    #[serde(serialize_with = "six_decimals")]
    pub tip_y_mm: f64,
    /// Nominal tip z (mm).
    #[serde(serialize_with = "six_decimals")]
    pub tip_z_mm: f64,
}

impl SensitivityReport {
    /// The report of `results` (for a robot of `tubes` tubes) with the
    /// outputs asked for.
    pub fn new(
        tubes: usize,
        settings: &StudySettings,
        results: &[ConfigResult],
        outputs: Outputs,
    ) -> Self {
        Self {
            parameters: parameter_names(tubes),
            samples: settings.samples,
            seed: settings.seed,
            alpha_range_deg: settings.alpha_range_deg,
            beta_range_mm: settings.beta_range_mm,
            configurations: results
                .iter()
                .map(|c| ConfigReport {
                    summary: c.summary.clone(),
                    position: outputs.position.then(|| c.position.clone()),
                    orientation: outputs.orientation.then(|| c.orientation.clone()),
                })
                .collect(),
        }
    }

    /// The outputs in the report, in file order: (name, indices) per
    /// configuration.
    fn outputs_of(c: &ConfigReport) -> impl Iterator<Item = (&'static str, &Indices)> {
        [
            ("position", c.position.as_ref()),
            ("orientation", c.orientation.as_ref()),
        ]
        .into_iter()
        .filter_map(|(name, ix)| ix.map(|ix| (name, ix)))
    }

    /// The rows of `sensitivity.csv`: per configuration, output and parameter.
    pub fn rows(&self) -> Vec<SensitivityRow<'_>> {
        let mut rows = Vec::new();
        for c in &self.configurations {
            for (output, ix) in Self::outputs_of(c) {
                for (k, parameter) in self.parameters.iter().enumerate() {
                    rows.push(SensitivityRow {
                        config: c.summary.config,
                        output,
                        parameter,
                        s1: ix.s1[k],
                        s1_conf: ix.s1_conf[k],
                        st: ix.st[k],
                        st_conf: ix.st_conf[k],
                        tip_x_mm: c.summary.tip_mm[0],
                        tip_y_mm: c.summary.tip_mm[1],
                        tip_z_mm: c.summary.tip_mm[2],
                    });
                }
            }
        }
        rows
    }

    /// Writes `sensitivity.csv`.
    pub fn write_csv(&self, out: impl std::io::Write) -> Result<(), csv::Error> {
        crate::csv_format::write_records(self.rows(), out)
    }

    /// The Fig. 3 panels: per output in the report, its title and S_T per
    /// configuration.
    pub fn figure_panels(&self) -> Vec<(&'static str, Vec<Vec<f64>>)> {
        let st_of = |of: fn(&ConfigReport) -> Option<&Indices>| -> Vec<Vec<f64>> {
            self.configurations
                .iter()
                .filter_map(of)
                .map(|ix| ix.st.clone())
                .collect()
        };
        [
            ("tip position error", st_of(|c| c.position.as_ref())),
            ("tip orientation error", st_of(|c| c.orientation.as_ref())),
        ]
        .into_iter()
        .filter(|(_, st)| !st.is_empty())
        .collect()
    }

    /// The nominal tips (mm), per configuration.
    pub fn tips_mm(&self) -> Vec<[f64; 3]> {
        self.configurations
            .iter()
            .map(|c| c.summary.tip_mm)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(config: usize) -> ConfigResult {
        let ix = |base: f64| Indices {
            s1: vec![base, base + 0.5],
            s1_conf: vec![0.01, 0.02],
            st: vec![base + 0.1, base + 0.6],
            st_conf: vec![0.03, 0.04],
        };
        ConfigResult {
            summary: ConfigSummary {
                config,
                alpha_deg: vec![10.0],
                beta_mm: vec![-100.0],
                tip_mm: [1.0, -2.5, 1.0 / 3.0],
                mean_position_error_mm: 1.5,
                mean_orientation_error_deg: 0.75,
            },
            position: ix(0.25),
            orientation: ix(0.125),
        }
    }

    /// sensitivity.csv's contract: the columns in this order, numbers with
    /// six decimals, rows per configuration, output and parameter — only
    /// for the outputs asked for.
    #[test]
    fn the_csv_keeps_its_columns_six_decimals_and_the_outputs_asked_for() {
        let settings = StudySettings::default();
        let results = [result(1), result(2)];
        let both = Outputs {
            position: true,
            orientation: true,
        };
        let report = SensitivityReport::new(1, &settings, &results, both);
        let mut out = Vec::new();
        report.write_csv(&mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "config,output,parameter,S1,S1_conf,ST,ST_conf,tip_x_mm,tip_y_mm,tip_z_mm"
        );
        assert_eq!(
            lines[1],
            "1,position,dalpha1,0.250000,0.010000,0.350000,0.030000,1.000000,-2.500000,0.333333"
        );
        assert_eq!(
            lines[4],
            "1,orientation,dbeta1,0.625000,0.020000,0.725000,0.040000,1.000000,-2.500000,0.333333"
        );
        assert_eq!(lines.len(), 1 + 2 * 2 * 2);
        assert_eq!(report.figure_panels().len(), 2);

        let position = Outputs {
            position: true,
            orientation: false,
        };
        let report = SensitivityReport::new(1, &settings, &results, position);
        assert_eq!(report.rows().len(), 2 * 2);
        assert!(report.rows().iter().all(|r| r.output == "position"));
        assert!(report
            .configurations
            .iter()
            .all(|c| c.orientation.is_none()));
        let panels = report.figure_panels();
        assert_eq!(panels.len(), 1);
        assert_eq!(panels[0].0, "tip position error");
        assert_eq!(panels[0].1, vec![vec![0.35, 0.85]; 2]);
    }

    /// sensitivity.json's configurations: the study's summary keys first,
    /// in their order, then only the indices asked for.
    #[test]
    fn a_configuration_in_the_json_keeps_its_keys_and_order() {
        let position = Outputs {
            position: true,
            orientation: false,
        };
        let report = SensitivityReport::new(1, &StudySettings::default(), &[result(1)], position);
        let json = serde_json::to_string(&report.configurations[0]).unwrap();
        let keys = [
            "\"config\"",
            "\"alpha_deg\"",
            "\"beta_mm\"",
            "\"tip_mm\"",
            "\"mean_position_error_mm\"",
            "\"mean_orientation_error_deg\"",
            "\"position\"",
        ];
        let at: Vec<usize> = keys.iter().map(|k| json.find(k).unwrap()).collect();
        assert!(at.windows(2).all(|w| w[0] < w[1]), "{json}");
        assert!(!json.contains("\"orientation\""), "{json}");
    }
}
