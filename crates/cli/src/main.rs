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
    Calibrate(Lazy<calibrate::Args>),
    /// Simulate one tube's calibration motion past a sensor and write the recording.
    SimulateRecording(Lazy<simulate::Args>),
    /// Forward kinematics (Cosserat model with torsion): one configuration or a batch.
    Fk(Lazy<fk::Args>),
    /// Level-2 calibration: identify offsets, curvatures (and more) from tracked tip positions.
    Identify(Lazy<identify::Args>),
    /// Tracked tip positions (poses.csv) of a seeded true robot at given configurations.
    SimulatePoses(Lazy<identify::SimulateArgs>),
    /// The whole calibration workflow S-1..S-12; default: the paper's robot on the simulated bench.
    Run(Lazy<run::RunArgs>),
    /// Print the sensor placement, S-6 poses and S-7 sweeps planned for a robot and sensor.
    Plan(Lazy<run::PlanArgs>),
    /// Reproducibility statistics (σ, χ² interval, F-test) of measured calibration series.
    Stats(Lazy<stats::StatsArgs>),
    /// The paper's reproducibility experiment on the simulated bench, with accuracy against truth.
    Repro(Lazy<stats::ReproArgs>),
    /// Sobol sensitivity of tip errors to home-position offsets (the paper's Fig. 3).
    Sensitivity(Lazy<sensitivity::Args>),
    /// S-3 assistance: sweep one tube at its pose and show the signal until the sensor is placed well.
    Align(Lazy<align::Args>),
    /// Real bench devices: `ctcr devices check --bench FILE`.
    Devices(Lazy<hardware::DevicesArgs>),
    /// Serve the simulated world over the Galil / NDI Aurora / serial-line protocols (loopback, ptys).
    Emulate(Lazy<emulate::Args>),
    /// What a ROS 2 bag (MCAP) holds: topics, types, counts, time span, rates, JointState joint names.
    Inspect(Lazy<inspect::Args>),
    /// One self-contained HTML report (DIR/report.html) of a session, repro or sensitivity folder, or a recording.
    Report(Lazy<report::Args>),
}

/// A subcommand's flags, declared to clap only when that subcommand is the
/// one parsed (`Command::defer`). Building every subcommand's flags and
/// help texts took about 340,000 instructions and their code's page faults
/// at every start, about 0.1 ms (3–4 % of a `ctcr calibrate` process on a
/// 2k recording); help, usage and errors read the same, as clap builds a
/// deferred subcommand before it shows or parses it.
struct Lazy<T>(T);

/// `augment` (the flags of an `Args` struct) applied to `cmd`, keeping the
/// subcommand's own description: undeferred, the `Command` variant's doc
/// comment is set after the struct's flags and overrides the struct's doc
/// comment; deferred, the struct's would come last.
fn keep_about(cmd: clap::Command, augment: fn(clap::Command) -> clap::Command) -> clap::Command {
    let (about, long_about) = (cmd.get_about().cloned(), cmd.get_long_about().cloned());
    let cmd = augment(cmd);
    let cmd = match about {
        Some(text) => cmd.about(text),
        None => cmd.about(None::<&str>),
    };
    match long_about {
        Some(text) => cmd.long_about(text),
        None => cmd.long_about(None::<&str>),
    }
}

impl<T: clap::Args> clap::Args for Lazy<T> {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        cmd.defer(|cmd| keep_about(cmd, T::augment_args))
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        cmd.defer(|cmd| keep_about(cmd, T::augment_args_for_update))
    }

    fn group_id() -> Option<clap::Id> {
        T::group_id()
    }
}

impl<T: clap::FromArgMatches> clap::FromArgMatches for Lazy<T> {
    fn from_arg_matches(matches: &clap::ArgMatches) -> Result<Self, clap::Error> {
        T::from_arg_matches(matches).map(Lazy)
    }

    fn from_arg_matches_mut(matches: &mut clap::ArgMatches) -> Result<Self, clap::Error> {
        T::from_arg_matches_mut(matches).map(Lazy)
    }

    fn update_from_arg_matches(&mut self, matches: &clap::ArgMatches) -> Result<(), clap::Error> {
        self.0.update_from_arg_matches(matches)
    }

    fn update_from_arg_matches_mut(
        &mut self,
        matches: &mut clap::ArgMatches,
    ) -> Result<(), clap::Error> {
        self.0.update_from_arg_matches_mut(matches)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    QUIET.store(cli.quiet, Ordering::Relaxed);
    let result = match cli.command {
        Command::Calibrate(Lazy(a)) => calibrate::run(a),
        Command::SimulateRecording(Lazy(a)) => simulate::run(a),
        Command::Fk(Lazy(a)) => fk::run(a),
        Command::Identify(Lazy(a)) => identify::run(a),
        Command::SimulatePoses(Lazy(a)) => identify::simulate_poses(a),
        Command::Run(Lazy(a)) => run::run(a),
        Command::Plan(Lazy(a)) => run::plan_cmd(a),
        Command::Stats(Lazy(a)) => stats::stats(a),
        Command::Repro(Lazy(a)) => stats::repro(a),
        Command::Sensitivity(Lazy(a)) => sensitivity::run(a),
        Command::Align(Lazy(a)) => align::run(a),
        Command::Devices(Lazy(a)) => hardware::devices(a),
        Command::Emulate(Lazy(a)) => emulate::run(a),
        Command::Report(Lazy(a)) => report::run(a),
        Command::Inspect(Lazy(a)) => inspect::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// clap's own consistency checks (conflicting names, bad defaults,
    /// groups naming missing flags) on every subcommand, the deferred ones
    /// built as they are when parsed.
    #[test]
    fn the_command_line_is_consistent() {
        super::Cli::command().debug_assert();
    }
}
