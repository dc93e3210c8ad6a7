//! Errors of Level-2 calibration.

use ctcr_lsq::LsqError;
use ctcr_model::ModelError;

/// Errors of parameter selection, pose input, identification and design.
#[derive(Debug, thiserror::Error)]
pub enum Level2Error {
    /// A `--params` entry names no parameter of this robot.
    #[error("unknown parameter '{0}': use offsets, curvatures, stiffness, curved, registration or a name such as tube1.kappa_per_m")]
    UnknownParam(String),
    /// The parameter list is empty.
    #[error("no parameters to identify: give at least one in the parameter list")]
    NoParams,
    /// Fewer usable poses than parameters to identify.
    #[error("{poses} usable poses cannot determine {params} parameters: record at least {params} poses (3 or more per parameter is better)")]
    TooFewPoses {
        /// Usable poses.
        poses: usize,
        /// Parameters asked for.
        params: usize,
    },
    /// A pose is unusable (wrong column count, NaN, outside the joint limits).
    #[error("pose {pose}: {message}")]
    Pose {
        /// 1-based pose (data row) number.
        pose: usize,
        /// What is wrong.
        message: String,
    },
    /// The poses file has the wrong columns.
    #[error("poses file: {0}")]
    PosesFile(String),
    /// The poses file is not readable CSV.
    #[error("poses file: {0}")]
    PosesCsv(#[source] csv::Error),
    /// A row of the poses file is not readable CSV.
    #[error("poses file: pose {pose}: {source}")]
    PoseCsv {
        /// 1-based pose (data row) number.
        pose: usize,
        /// The reader's error.
        #[source]
        source: csv::Error,
    },
    /// The poses cannot be written.
    #[error("poses file: {0}")]
    PosesWrite(#[source] std::io::Error),
    /// The robot or a configuration is invalid for the model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The least-squares solver refused the problem.
    #[error("least squares: {0}")]
    Lsq(#[from] LsqError),
    /// A setting is out of its range.
    #[error("{0}")]
    Settings(String),
    /// The data determine none of the selected parameters.
    #[error(
        "the poses determine none of the selected parameters ({0}): vary the configurations more"
    )]
    NothingIdentifiable(String),
    /// Experiment design found too few usable candidates.
    #[error("only {found} feasible, snapping-free candidate configurations for {wanted} poses: ask for fewer poses or more candidates")]
    TooFewCandidates {
        /// Candidates that passed the checks.
        found: usize,
        /// Poses asked for.
        wanted: usize,
    },
}
