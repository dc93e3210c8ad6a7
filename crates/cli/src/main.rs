//! `ctcr`: rotational home calibration of concentric tube continuum robots.
//!
//! A thin binary: it parses flags, calls the libraries and turns their
//! errors into one `error: …` line and an exit status, the same for every
//! subcommand: 0 success, 2 unusable input or flags, 1 the input was read
//! but gave no result.

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};

/// `--quiet`: nothing but errors on the terminal (files and `-` outputs that
/// were asked for are still written).
static QUIET: AtomicBool = AtomicBool::new(false);

/// Whether `--quiet` was given.
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// A progress bar of `len` steps on stderr with `template`; hidden under
/// `--quiet` (and, by indicatif, when stderr is not a terminal).
pub fn progress_bar(len: u64, template: &str) -> indicatif::ProgressBar {
    if quiet() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(template) {
        bar.set_style(style);
    }
    bar
}

/// Prints `warning: …` on stderr unless `--quiet`.
pub fn warn(message: impl std::fmt::Display) {
    if !quiet() {
        eprintln!("warning: {message}");
    }
}

/// `println!` for human-readable output: silent under `--quiet`, and it ends
/// the program quietly when stdout is closed (e.g. `ctcr stats … | head`)
/// instead of panicking.
#[macro_export]
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if !$crate::quiet() && writeln!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

/// A summary line on standard output, or on stderr when standard output
/// carries a `-` file (JSON) that the line must not mix into; nothing under
/// `--quiet`.
pub fn summary_line(to_stderr: bool, line: &str) {
    if to_stderr {
        if !quiet() {
            eprintln!("{line}");
        }
    } else {
        outln!("{line}");
    }
}

/// `print!` with the same behaviour as [`outln!`].
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if !$crate::quiet() && write!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

mod align;
mod calibrate;
mod emulate;
mod failure;
mod figure;
mod fk;
mod hardware;
mod identify;
mod inspect;
mod report;
mod run;
mod sensitivity;
mod simulate;
mod stats;

pub use failure::{write_output, Failure};

#[derive(Parser)]
#[command(
    name = "ctcr",
    version,
    about = "Rotational home calibration of concentric tube continuum robots"
)]
struct Cli {
    /// Print nothing but errors (files and `-` outputs asked for are still written).
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Find a tube's rotational home from a recorded calibration motion (S-8..S-10).
    Calibrate(calibrate::Args),
    /// Simulate one tube's calibration motion past a sensor and write the recording.
    SimulateRecording(simulate::Args),
    /// Forward kinematics (Cosserat model with torsion): one configuration or a batch.
    Fk(fk::Args),
    /// Level-2 calibration: identify offsets, curvatures (and more) from tracked tip positions.
    Identify(identify::Args),
    /// Tracked tip positions (poses.csv) of a seeded true robot at given configurations.
    SimulatePoses(identify::SimulateArgs),
    /// The whole calibration workflow S-1..S-12; default: the paper's robot on the simulated bench.
    Run(run::RunArgs),
    /// Print the sensor placement, S-6 poses and S-7 sweeps planned for a robot and sensor.
    Plan(run::PlanArgs),
    /// Reproducibility statistics (σ, χ² interval, F-test) of measured calibration series.
    Stats(stats::StatsArgs),
    /// The paper's reproducibility experiment on the simulated bench, with accuracy against truth.
    Repro(stats::ReproArgs),
    /// Sobol sensitivity of tip errors to home-position offsets (the paper's Fig. 3).
    Sensitivity(sensitivity::Args),
    /// S-3 assistance: sweep one tube at its pose and show the signal until the sensor is placed well.
    Align(align::Args),
    /// Real bench devices: `ctcr devices check --bench FILE`.
    Devices(hardware::DevicesArgs),
    /// Serve the simulated world over the Galil / NDI Aurora / serial-line protocols (loopback, ptys).
    Emulate(emulate::Args),
    /// What a ROS 2 bag (MCAP) holds: topics, types, counts, time span, rates, JointState joint names.
    Inspect(inspect::Args),
    /// One self-contained HTML report (DIR/report.html) of a session, repro or sensitivity folder, or a recording.
    Report(report::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    QUIET.store(cli.quiet, Ordering::Relaxed);
    let result = match cli.command {
        Command::Calibrate(a) => calibrate::run(a),
        Command::SimulateRecording(a) => simulate::run(a),
        Command::Fk(a) => fk::run(a),
        Command::Identify(a) => identify::run(a),
        Command::SimulatePoses(a) => identify::simulate_poses(a),
        Command::Run(a) => run::run(a),
        Command::Plan(a) => run::plan_cmd(a),
        Command::Stats(a) => stats::stats(a),
        Command::Repro(a) => stats::repro(a),
        Command::Sensitivity(a) => sensitivity::run(a),
        Command::Align(a) => align::run(a),
        Command::Devices(a) => hardware::devices(a),
        Command::Emulate(a) => emulate::run(a),
        Command::Report(a) => report::run(a),
        Command::Inspect(a) => inspect::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
