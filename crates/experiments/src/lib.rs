//! The paper's experiments as libraries: what `ctcr repro` and `ctcr
//! sensitivity` compute and write, as `Serialize` types and CSV records, so
//! that the CLI only parses flags and prints.
//!
//! * [`repro`]: the reproducibility experiment (paper III-B) — series of
//!   complete calibrations on the simulated bench and a manual-alignment
//!   series, σ with its confidence interval, F-tests, and the bias and RMS
//!   error against the simulated truth.
//! * [`sensitivity`]: the files of the Fig. 3 study (`sensitivity.json`,
//!   `sensitivity.csv`) and the figure's panels, from
//!   [`ctcr_sensitivity::study`]'s results.
//!
//! Why a crate of its own: the reproducibility experiment runs the simulated
//! bench, so it sits above `ctcr-bench` (which `ctcr-workflow` and
//! `ctcr-sensitivity` must not import), and below the CLI. `ctcr-report`
//! does not import it: it reads the files these types write, with lenient
//! types of its own that also accept folders written by older versions.

pub mod csv_format;
pub mod repro;
pub mod sensitivity;
