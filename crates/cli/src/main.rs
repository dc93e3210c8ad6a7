//! `ctcr`: rotational home calibration of concentric tube continuum robots.
//!
//! A thin binary: it parses flags, calls the libraries and turns their
//! errors into one `error: …` line and an exit status (0 success, 2 unusable
//! input or flags, 1 data read but no calibration possible).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// `println!` that ends the program quietly when stdout is closed (e.g.
/// `ctcr stats … | head`) instead of panicking.
#[macro_export]
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if writeln!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

/// `print!` with the same behaviour as [`outln!`].
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if write!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

mod calibrate;
mod failure;
mod fk;
mod hardware;
mod run;
mod sensitivity;
mod simulate;
mod stats;

pub use failure::Failure;

#[derive(Parser)]
#[command(
    name = "ctcr",
    version,
    about = "Rotational home calibration of concentric tube continuum robots"
)]
struct Cli {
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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Calibrate(a) => calibrate::run(a),
        Command::SimulateRecording(a) => simulate::run(a),
        Command::Fk(a) => fk::run(a),
        Command::Run(a) => run::run(a),
        Command::Plan(a) => run::plan_cmd(a),
        Command::Stats(a) => stats::stats(a),
        Command::Repro(a) => stats::repro(a),
        Command::Sensitivity(a) => sensitivity::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
