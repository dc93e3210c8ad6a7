//! Why a figure could not be drawn.

use std::path::Path;

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The data to plot is empty (no statistics, no samples in a pass, …).
    #[error("cannot draw {path}: {what} is empty; there is nothing to plot")]
    Empty {
        /// Output path.
        path: String,
        /// What is empty.
        what: String,
    },
    /// Inputs that belong together have different lengths.
    #[error("cannot draw {path}: {detail}")]
    Mismatch {
        /// Output path.
        path: String,
        /// Which lengths disagree.
        detail: String,
    },
    /// The SVG backend failed (usually: the file cannot be written).
    #[error("cannot draw {path}: {detail}")]
    Draw {
        /// Output path.
        path: String,
        /// The backend's message.
        detail: String,
    },
}

/// A backend failure at `path`.
pub(crate) fn draw_err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.display().to_string(),
        detail: e.to_string(),
    }
}

/// Refuses an empty input before anything is drawn.
pub(crate) fn non_empty(path: &Path, len: usize, what: &str) -> Result<(), PlotError> {
    if len == 0 {
        return Err(PlotError::Empty {
            path: path.display().to_string(),
            what: what.to_string(),
        });
    }
    Ok(())
}

/// Refuses inputs whose lengths disagree.
pub(crate) fn same_len(path: &Path, a: usize, b: usize, what: &str) -> Result<(), PlotError> {
    if a != b {
        return Err(PlotError::Mismatch {
            path: path.display().to_string(),
            detail: format!("{what}: {a} against {b}"),
        });
    }
    Ok(())
}
