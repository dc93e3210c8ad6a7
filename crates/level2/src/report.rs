//! `identify.json`: an identification as a serialisable record, written by
//! `ctcr identify` and `ctcr run --level2`, read back by the HTML report.
//!
//! Non-finite numbers (a tip the model could not reach) are written as
//! JSON `null` and read back as NaN.

use serde::{Deserialize, Deserializer, Serialize};

use crate::identify::{rms, Identification};

/// One parameter's line of `identify.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamRecord {
    /// Name, e.g. `tube1.beta_offset_mm`.
    pub name: String,
    /// Identified value (its unit is in the name).
    #[serde(deserialize_with = "nan_for_null")]
    pub value: f64,
    /// Standard error (0 when held).
    #[serde(deserialize_with = "nan_for_null")]
    pub std_err: f64,
    /// Nominal value.
    #[serde(deserialize_with = "nan_for_null")]
    pub nominal: f64,
    /// Held at nominal (not determined by the poses).
    pub held: bool,
    /// Why it was held.
    pub held_reason: Option<String>,
}

/// A pose the fit did not use, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroppedRecord {
    /// 1-based pose number in the poses file.
    pub pose: usize,
    /// Why it was dropped.
    pub reason: String,
}

/// One pose's tip error before and after identification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TipErrorRecord {
    /// 1-based pose number in the poses file.
    pub pose: usize,
    /// With the nominal robot (mm).
    #[serde(deserialize_with = "nan_for_null")]
    pub before_mm: f64,
    /// With the identified robot (mm).
    #[serde(deserialize_with = "nan_for_null")]
    pub after_mm: f64,
    /// Held out of the fit (scored only).
    pub held_out: bool,
}

/// `identify.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IdentifyReport {
    /// Every selected parameter.
    pub params: Vec<ParamRecord>,
    /// Correlation matrix over `params`.
    #[serde(deserialize_with = "nan_for_null_matrix")]
    pub correlation: Vec<Vec<f64>>,
    /// Singular values of the column-scaled Jacobian over all selected
    /// parameters (the identifiability check).
    #[serde(deserialize_with = "nan_for_null_vec")]
    pub singular_values: Vec<f64>,
    /// The same over the parameters fitted.
    #[serde(deserialize_with = "nan_for_null_vec")]
    pub singular_values_fitted: Vec<f64>,
    /// Tip RMS error on the fitted poses with the nominal robot (mm).
    #[serde(deserialize_with = "nan_for_null")]
    pub tip_rms_before_mm: f64,
    /// The same with the identified robot (mm).
    #[serde(deserialize_with = "nan_for_null")]
    pub tip_rms_after_mm: f64,
    /// Poses the fit used.
    pub poses_fitted: usize,
    /// Poses dropped.
    pub dropped: Vec<DroppedRecord>,
    /// Poses down-weighted as outliers by the robust loss (1-based).
    pub outliers: Vec<usize>,
    /// Per-axis tracker noise estimated from the residuals (mm).
    #[serde(deserialize_with = "nan_for_null")]
    pub noise_sigma_mm: f64,
    /// Why the least squares stopped.
    pub termination: String,
    /// Model evaluations.
    pub evaluations: usize,
    /// Per pose (fitted and held out, in pose order) its tip errors.
    pub tip_errors: Vec<TipErrorRecord>,
    /// Held-out pose numbers, when some were held out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holdout_poses: Option<Vec<usize>>,
    /// Tip RMS error on the held-out poses with the nominal robot (mm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holdout_tip_rms_before_mm: Option<f64>,
    /// The same with the identified robot (mm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holdout_tip_rms_after_mm: Option<f64>,
}

/// The held-out poses' scores: their 1-based numbers and tip errors (mm)
/// with the nominal and with the identified robot.
#[derive(Debug, Clone, PartialEq)]
pub struct HoldoutScores {
    /// 1-based numbers in the poses file.
    pub poses: Vec<usize>,
    /// Tip errors with the nominal robot (mm).
    pub before_mm: Vec<f64>,
    /// Tip errors with the identified robot (mm).
    pub after_mm: Vec<f64>,
}

impl IdentifyReport {
    /// The record of `id`, whose fitted poses have the file numbers `used`
    /// and outliers `outliers`, with the held-out scores if any.
    pub fn new(
        id: &Identification,
        used: &[usize],
        outliers: &[usize],
        holdout: Option<&HoldoutScores>,
    ) -> Self {
        let mut tip_errors: Vec<TipErrorRecord> = used
            .iter()
            .zip(id.tip_errors_before_mm.iter().zip(&id.tip_errors_after_mm))
            .map(|(&pose, (&before_mm, &after_mm))| TipErrorRecord {
                pose,
                before_mm,
                after_mm,
                held_out: false,
            })
            .collect();
        if let Some(h) = holdout {
            for (&pose, (&before_mm, &after_mm)) in
                h.poses.iter().zip(h.before_mm.iter().zip(&h.after_mm))
            {
                tip_errors.push(TipErrorRecord {
                    pose,
                    before_mm,
                    after_mm,
                    held_out: true,
                });
            }
            tip_errors.sort_by_key(|t| t.pose);
        }
        Self {
            params: id
                .params
                .iter()
                .map(|p| ParamRecord {
                    name: p.name.clone(),
                    value: p.value,
                    std_err: p.std_err,
                    nominal: p.nominal,
                    held: p.held,
                    held_reason: p.held_reason.clone(),
                })
                .collect(),
            correlation: id.correlation.clone(),
            singular_values: id.singular_values.clone(),
            singular_values_fitted: id.singular_values_fitted.clone(),
            tip_rms_before_mm: id.tip_rms_before_mm(),
            tip_rms_after_mm: id.tip_rms_after_mm(),
            poses_fitted: used.len(),
            dropped: id
                .dropped
                .iter()
                .map(|d| DroppedRecord {
                    pose: d.pose,
                    reason: d.reason.clone(),
                })
                .collect(),
            outliers: outliers.to_vec(),
            noise_sigma_mm: id.noise_sigma_mm,
            termination: id.termination.as_str().to_string(),
            evaluations: id.evaluations,
            tip_errors,
            holdout_poses: holdout.map(|h| h.poses.clone()),
            holdout_tip_rms_before_mm: holdout.map(|h| rms(&h.before_mm)),
            holdout_tip_rms_after_mm: holdout.map(|h| rms(&h.after_mm)),
        }
    }

    /// The parameter called `name`, if selected.
    pub fn param(&self, name: &str) -> Option<&ParamRecord> {
        self.params.iter().find(|p| p.name == name)
    }
}

fn nan_for_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nan_for_null_vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect())
}

fn nan_for_null_matrix<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
    Ok(Vec::<Vec<Option<f64>>>::deserialize(d)?
        .into_iter()
        .map(|row| row.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(after_mm: f64) -> IdentifyReport {
        IdentifyReport {
            params: vec![ParamRecord {
                name: "tube1.beta_offset_mm".into(),
                value: 0.5,
                std_err: 0.01,
                nominal: 0.0,
                held: false,
                held_reason: None,
            }],
            correlation: vec![vec![1.0]],
            singular_values: vec![1.0],
            singular_values_fitted: vec![1.0],
            tip_rms_before_mm: 1.0,
            tip_rms_after_mm: 0.05,
            poses_fitted: 1,
            dropped: vec![],
            outliers: vec![],
            noise_sigma_mm: 0.04,
            termination: "ftol".into(),
            evaluations: 9,
            tip_errors: vec![TipErrorRecord {
                pose: 1,
                before_mm: 1.0,
                after_mm,
                held_out: false,
            }],
            holdout_poses: None,
            holdout_tip_rms_before_mm: None,
            holdout_tip_rms_after_mm: None,
        }
    }

    /// JSON has no NaN: a tip the model could not reach is written as
    /// `null` and read back as NaN, so the report can still read the file;
    /// without a hold-out its keys are absent, not null.
    #[test]
    fn non_finite_values_round_trip_through_json_null() {
        let text = serde_json::to_string(&report(f64::NAN)).unwrap();
        assert!(text.contains(r#""after_mm":null"#), "{text}");
        assert!(!text.contains("holdout"), "{text}");
        let back: IdentifyReport = serde_json::from_str(&text).unwrap();
        assert!(back.tip_errors[0].after_mm.is_nan());
        let finite = report(0.05);
        let again: IdentifyReport =
            serde_json::from_str(&serde_json::to_string(&finite).unwrap()).unwrap();
        assert_eq!(again, finite);
    }
}
