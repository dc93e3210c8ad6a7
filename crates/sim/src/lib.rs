//! Simulated calibration bench.
//!
//! [`recording`] simulates one tube's S-7 motion past a sensor and writes the
//! two streams the real bench would record, with the ground truth the real
//! bench cannot know. The tip's path comes from a [`TipSource`]; the
//! [`CircleTip`] of the paper's assumption (II-A) is the default.

pub mod bench;
pub mod motion;
pub mod noise;
pub mod readout;
pub mod recording;

pub use motion::{Backlash, Trapezoid};
pub use recording::{simulate, CircleTip, Recording, RecordingConfig, TipSource};

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("invalid simulation setting: {0}")]
    Setting(String),
    #[error("the tip model failed: {0}")]
    Tip(String),
    #[error("cannot write {path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
}
