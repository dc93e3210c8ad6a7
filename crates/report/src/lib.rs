//! SVG figures for ctcr results, drawn with `plotters`' SVG backend, which
//! writes text as SVG `<text>` and needs no system fonts.
//!
//! Every figure refuses empty input with [`PlotError::Empty`] before it
//! draws anything; legends sit in a band between the caption and the plot,
//! so they never cover data; log axes label their ticks as round numbers.
//!
//! * [`calibration_figure`]: the paper's Fig. 5 for one recording.
//! * [`reproducibility_figure`], [`pvalue_figure`]: Figs. 8 and 9.
//! * [`sensitivity_figure`]: Fig. 3.
//! * [`tip_error_figure`]: Level 2, tip errors before and after identification.
//!
//! Each figure also renders to a string (`*_svg`), which the self-contained
//! HTML reports of [`html`] inline.

mod calibration;
mod error;
pub mod html;
mod level2;
mod sensitivity;
mod stats;
mod style;

pub use calibration::{calibration_figure, calibration_svg};
pub use error::PlotError;
pub use level2::{tip_error_figure, tip_error_svg};
pub use sensitivity::{sensitivity_figure, sensitivity_svg};
pub use stats::{pvalue_figure, pvalue_svg, reproducibility_figure, reproducibility_svg};
