//! Level-2 geometric calibration of concentric tube robots from tracked tip
//! positions.
//!
//! After the rotational homes (Level 1), the robot is driven through a set
//! of configurations and its tip is tracked; this crate identifies what the
//! model needs to predict those tips:
//!
//! * [`ParamSet`]: per tube the translational offset `beta_offset_mm`
//!   (joint reading minus true β), the precurvature `kappa_per_m`,
//!   optionally the Young's modulus relative to the outermost tube and the
//!   curved length, and optionally the 6-DOF tracker-to-base registration;
//! * [`identify`]: bounded, robust least squares (`ctcr-lsq`) on the
//!   Cosserat model (`ctcr-model`), with an identifiability check (singular
//!   values of the column-scaled Jacobian; parameters the poses cannot
//!   determine are named and held at nominal), covariance and correlation;
//! * [`perturbed_robot`] / [`simulate_poses`]: a seeded "true" robot and its
//!   tracked tips, so accuracy is measured against truth;
//! * [`design()`]: greedy A- or D-optimal choice of feasible, snapping-free
//!   configurations;
//! * [`read_poses`] / [`write_poses`]: `poses.csv`;
//! * [`IdentifyReport`]: the record written as `identify.json`.
//!
//! ```
//! use ctcr_level2::{design, identify, perturbed_robot, simulate_poses, DesignOptions,
//!     IdentifyOptions, ParamSet, Perturbation};
//! use ctcr_model::Robot;
//! let nominal = Robot::paper();
//! let set = ParamSet::parse("offsets", &nominal).unwrap();
//! let truth = perturbed_robot(&nominal, &Perturbation { kappa_rel: 0.0, youngs_rel: 0.0,
//!     straight_mm: 0.0, ..Perturbation::default() }, 3);
//! let opts = DesignOptions { candidates: 60, ..DesignOptions::default() };
//! let d = design(&nominal, &set, 12, &opts).unwrap();
//! let poses = simulate_poses(&truth, &d.configs, 0.0, 1).unwrap();
//! let id = identify(&nominal, &set, &poses, &IdentifyOptions::default()).unwrap();
//! for (p, t) in id.params.iter().zip(&truth.tubes) {
//!     assert!((p.value - t.beta_offset_m * 1e3).abs() < 1e-3);
//! }
//! ```

/// The model solver every Level-2 computation uses: the default with a
/// 1e-5 mm tip tolerance (as the simulated bench's truth), ten times finer
/// than the default, so that finite differences of 0.01 mm stay accurate.
pub fn model_solver() -> ctcr_model::FkSolver {
    ctcr_model::FkSolver {
        tolerance_mm: 1e-5,
        ..ctcr_model::FkSolver::default()
    }
}

mod design;
mod error;
mod identify;
mod params;
mod poses;
mod report;
mod truth;

pub use design::{design, feasible_with_margin, Design, DesignCriterion, DesignOptions};
pub use error::Level2Error;
pub use identify::{
    identify, predicted_tips_mm, rms, tip_errors_mm, DroppedPose, Identification, IdentifyOptions,
    ParamEstimate,
};
pub use params::{ParamKind, ParamSet, Registration, DEFAULT_PARAMS};
pub use poses::{header, pose_record, read_configs, read_poses, write_poses, Pose};
pub use report::{DroppedRecord, HoldoutScores, IdentifyReport, ParamRecord, TipErrorRecord};
pub use truth::{effective_offsets_mm, perturbed_robot, simulate_poses, Perturbation};
