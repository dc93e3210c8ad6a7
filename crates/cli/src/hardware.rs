//! `ctcr run` on a real bench (or on the protocol emulators) and `ctcr
//! devices check`: the operator at the terminal, confirmation before the
//! first motion.

use std::io::{BufRead, IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use ctcr_bench::hardware::{connect, identify, run_on_devices, Identity};
use ctcr_bench::{OperatorChoice, Session};
use ctcr_workflow::{Operator, Plan, SessionResult, Step, TubePlan, WorkflowError};

use crate::run::bench_file;
use crate::Failure;

/// A person at the terminal performs S-1..S-3.
struct TerminalOperator {
    /// Whether the sensor must be placed before this tube (the first
    /// tube, and every tube when the plan re-places it).
    replace: Vec<bool>,
}

impl Operator for TerminalOperator {
    fn place_sensor(&mut self, tube: usize, tp: &TubePlan) -> Result<(), WorkflowError> {
        if !self.replace.get(tube - 1).copied().unwrap_or(true) {
            return Ok(());
        }
        let [x, y, z] = tp.sensor_pose.position_mm;
        eprint!(
            "S-1..S-3 tube {tube}: place the sensor at [{x:.2}, {y:.2}, {z:.2}] mm (base frame), then press Enter (or type q to stop): "
        );
        let _ = std::io::stderr().flush();
        let mut line = String::new();
        let read = std::io::stdin().lock().read_line(&mut line);
        match read {
            Ok(n) if n > 0 && !line.trim().eq_ignore_ascii_case("q") => Ok(()),
            _ => Err(WorkflowError::Interrupted),
        }
    }
}

/// Asks a yes/no question on the terminal; anything but yes is no.
pub(crate) fn confirm(question: &str) -> bool {
    eprint!("{question} [y/N] ");
    let _ = std::io::stderr().flush();
    let mut line = String::new();
    std::io::stdin().lock().read_line(&mut line).is_ok() && matches!(line.trim(), "y" | "Y" | "yes")
}

/// Which tubes need the operator to place the sensor before them.
fn placements(p: &Plan, first_placed: bool) -> Vec<bool> {
    p.tubes
        .iter()
        .enumerate()
        .map(|(k, _)| {
            if k == 0 {
                !first_placed
            } else {
                !p.common_sensor_pose
            }
        })
        .collect()
}

/// Runs the session on the bench's drivers.
pub fn run(
    session: &Session,
    yes: bool,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<Result<SessionResult, WorkflowError>, Failure> {
    session.bench.check().map_err(Failure::input)?;
    let the_plan = session.plan().map_err(Failure::failed)?;
    let by_person = !matches!(session.bench.operator, OperatorChoice::Emulator { .. });
    let interactive = std::io::stdin().is_terminal();
    // --yes means the sensor already sits at the first tube's pose.
    let replace = placements(&the_plan, yes);
    if by_person && replace.iter().any(|&r| r) && !interactive {
        return Err(Failure::input(
            "the plan needs the sensor placed by hand before a tube, and nobody can be asked (standard input is not a terminal): fix the pose with sensor_pose_mm in the bench file, or run attended",
        ));
    }
    if !yes {
        crate::run::print_plan(&the_plan);
        if let Some(l2) = &session.level2 {
            crate::outln!(
                "then Level 2: {} designed configurations, each reached from the tubes at their homes and approached from below and from above, the tracker sampled at each",
                l2.configs.len()
            );
        }
        if !interactive {
            return Err(Failure::input(
                "a real bench moves only after confirmation: run in a terminal, or give --yes for unattended runs",
            ));
        }
        if !confirm("Move the robot through this plan?") {
            return Err(Failure::input("not confirmed; nothing moved"));
        }
    }
    let mut devices = connect(&session.bench, &session.robot).map_err(Failure::failed)?;
    let mut operator = TerminalOperator { replace };
    Ok(run_on_devices(
        session,
        &mut devices,
        &mut operator,
        stop,
        progress,
    ))
}

#[derive(clap::Args)]
pub struct DevicesArgs {
    #[command(subcommand)]
    command: DevicesCommand,
}

#[derive(clap::Subcommand)]
enum DevicesCommand {
    /// Connect to every device of a bench file, identify it and say what is wrong.
    Check {
        /// Bench file (bench.toml) with driver tables.
        #[arg(long)]
        bench: PathBuf,
        /// Robot file; default: the paper's three-tube robot.
        #[arg(long)]
        robot: Option<PathBuf>,
    },
}

pub fn devices(a: DevicesArgs) -> Result<(), Failure> {
    let DevicesCommand::Check { bench, robot } = a.command;
    let (robot, _) = ctcr_model::Robot::load(robot.as_deref())?;
    let (bench, _) = bench_file(Some(&bench), None, None)?;
    if bench.is_simulated() {
        crate::outln!(
            "the bench file names no driver: it is the simulated bench, nothing to check"
        );
        return Ok(());
    }
    bench.check().map_err(Failure::input)?;
    let mut failed = Vec::new();
    for (device, id) in identify(&bench, &robot) {
        match id {
            Ok(id) => describe(device, &id, robot.len()),
            Err(e) => {
                crate::outln!("{device}: FAILED: {e}");
                failed.push(device);
            }
        }
    }
    if failed.is_empty() {
        crate::outln!("all devices answered");
        Ok(())
    } else {
        Err(Failure::failed(format!(
            "{} did not pass the check; see above for what to do",
            failed.join(" and ")
        )))
    }
}

fn describe(device: &str, id: &Identity, tubes: usize) {
    match id {
        Identity::Galil(g) => {
            crate::outln!(
                "{device}: Galil controller serial {} at {}, {} axes (firmware revision not queried: outside the command subset)",
                g.serial_number,
                g.address,
                g.controller_axes
            );
            crate::outln!(
                "  rotation axes {} at {:?} deg, translation axes {} at {:?} mm",
                g.rotation_axes,
                g.alpha_deg,
                g.translation_axes,
                g.beta_mm
            );
            match (g.qr_works, g.qr_round_trip_s) {
                (true, Some(rt)) => crate::outln!(
                    "  QR data record round trip {:.2} ms: encoder stream up to {:.0} Hz",
                    rt * 1e3,
                    1.0 / rt.max(1e-6)
                ),
                _ => crate::outln!(
                    "  QR unusable ({}): TP polling, round trip {:.2} ms",
                    g.qr_problem.as_deref().unwrap_or("no reason given"),
                    g.tp_round_trip_s * 1e3
                ),
            }
            let wide = g.alpha_deg.iter().chain(&g.beta_mm).any(|v| v.abs() > 1e6);
            if wide || g.alpha_deg.len() != tubes {
                crate::outln!(
                    "  WARNING: readings look implausible: check counts_per_deg / counts_per_mm and the axis letters"
                );
            }
        }
        Identity::NdiAurora(a) => {
            crate::outln!("{device}: NDI tracker {:?}", a);
        }
        Identity::SerialLines(s) => {
            crate::outln!("{device}: serial-line sensor {:?}", s);
        }
        Identity::BusSensor { samples, rate_hz } => {
            crate::outln!("{device}: {samples} samples in 0.5 s ({rate_hz:.0} Hz)");
        }
    }
}
