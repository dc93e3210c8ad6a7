//! `ctcr align` (S-3 assistance): small sweeps of one tube at its S-6 pose
//! with the signal against α drawn in the terminal, until the operator
//! accepts the sensor's placement.

use std::io::{BufRead, IsTerminal, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use ctcr_bench::align::{align, AlignNext, AlignReport, AlignSweep, Change};
use ctcr_bench::hardware::{connect, operator_for};
use ctcr_bench::session::{limits, motion};
use ctcr_bench::simulated::SimulatedDevices;
use ctcr_bench::Session;
use ctcr_devices::WallClock;
use ctcr_workflow::{Operator, TubePlan, WorkflowError};

use crate::run::bench_file;
use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    choice: crate::run::BenchChoice,
    /// The tube to align the sensor for (1 = innermost).
    #[arg(long)]
    tube: usize,
    /// Half-range of each alignment sweep about the preliminary home (deg).
    #[arg(long, default_value_t = 20.0)]
    half_range_deg: f64,
    /// Sweep this many times and stop, without asking (unattended checks);
    /// exit 1 if the last sweep still advises a change.
    #[arg(long)]
    sweeps: Option<usize>,
    /// Move real hardware without asking first.
    #[arg(long)]
    yes: bool,
}

/// Places nothing: `ctcr align` is where the operator places the sensor.
struct Nobody;

impl Operator for Nobody {
    fn place_sensor(&mut self, _tube: usize, _tp: &TubePlan) -> Result<(), WorkflowError> {
        Ok(())
    }
}

/// The signal against α as text: `rows` lines of `cols` characters.
fn plot(r: &AlignReport, cols: usize, rows: usize) -> Vec<String> {
    let (a0, a1) = r
        .alpha_deg
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), a| {
            (l.min(*a), h.max(*a))
        });
    let (v0, v1) = r
        .value
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(*v), h.max(*v))
        });
    let mut grid = vec![vec![' '; cols]; rows];
    let scale = |x: f64, lo: f64, hi: f64, n: usize| {
        (((x - lo) / (hi - lo).max(1e-12)) * (n - 1) as f64).round() as usize
    };
    for (a, v) in r.alpha_deg.iter().zip(&r.value) {
        let (c, row) = (scale(*a, a0, a1, cols), rows - 1 - scale(*v, v0, v1, rows));
        grid[row.min(rows - 1)][c.min(cols - 1)] = '*';
    }
    let ce = scale(r.extremum_alpha_deg, a0, a1, cols).min(cols - 1);
    for line in grid.iter_mut() {
        if line[ce] == ' ' {
            line[ce] = '|';
        }
    }
    let mut out: Vec<String> = grid
        .into_iter()
        .enumerate()
        .map(|(k, l)| {
            let label = match k {
                0 => format!("{v1:>9.3} "),
                k if k == rows - 1 => format!("{v0:>9.3} "),
                _ => " ".repeat(10),
            };
            format!("{label}{}", l.into_iter().collect::<String>())
        })
        .collect();
    out.push(format!(
        "{}{a0:<+8.1}{:^w$}{a1:>+8.1}  α (deg)",
        " ".repeat(10),
        format!("extremum {:+.2}°", r.extremum_alpha_deg),
        w = cols.saturating_sub(16)
    ));
    out
}

fn show(r: &AlignReport) {
    for l in plot(r, 60, 12) {
        crate::outln!("{l}");
    }
    crate::outln!(
        "extremum at {:+.2}° ({}), signal/noise {:.0}, {}",
        r.extremum_alpha_deg,
        if r.extremum_inside {
            "inside the sweep"
        } else {
            "AT THE EDGE of the sweep"
        },
        r.snr,
        match r.saturation_margin {
            Some(m) => format!("margin to saturation {m:.3} {}", r.unit),
            None => "no saturation limit (tracker)".into(),
        }
    );
    if r.advice.is_empty() {
        crate::outln!("placement looks good");
    }
    for a in &r.advice {
        // The flag that makes the change (the library names none).
        let flag = match a.change {
            Change::SweepWider => " (--half-range-deg)",
            _ => "",
        };
        crate::outln!("advice: {a}{flag}");
    }
}

pub fn run(a: Args) -> Result<(), Failure> {
    let (robot, robot_text) = ctcr_model::Robot::load(a.choice.robot.as_deref())?;
    let (bench, _) = bench_file(a.choice.bench.as_deref(), a.choice.sensor, None)?;
    if a.tube == 0 || a.tube > robot.len() {
        return Err(Failure::input(format!(
            "--tube must be 1..{} for this robot",
            robot.len()
        )));
    }
    let session = Session::new(&robot, &robot_text, bench, std::path::Path::new("."));
    let the_plan = session.plan().map_err(Failure::failed)?;
    let interactive = std::io::stdin().is_terminal();
    if a.sweeps.is_none() && !interactive {
        return Err(Failure::input(
            "ctcr align asks after every sweep: run it in a terminal, or give --sweeps N",
        ));
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let mut done = 0usize;
    let budget = a.sweeps;
    let mut next = |r: &AlignReport| {
        show(r);
        done += 1;
        if let Some(n) = budget {
            return if done >= n {
                AlignNext::Accept
            } else {
                AlignNext::Again
            };
        }
        eprint!("[Enter] sweep again after moving the sensor, [a] accept, [q] quit: ");
        let _ = std::io::stderr().flush();
        let mut line = String::new();
        match std::io::stdin().lock().read_line(&mut line) {
            Ok(0) | Err(_) => AlignNext::Quit,
            Ok(_) => match line.trim() {
                "a" | "A" => AlignNext::Accept,
                "q" | "Q" => AlignNext::Quit,
                _ => AlignNext::Again,
            },
        }
    };
    let (lim, mot) = (limits(&session.bench.sim), motion(&session.bench));
    let sweep = AlignSweep {
        plan: &the_plan,
        tube: a.tube,
        half_range_deg: a.half_range_deg,
        limits: &lim,
        motion: &mot,
    };
    let outcome = if session.bench.is_simulated() {
        let mut devices = SimulatedDevices::new(&session, &the_plan).map_err(Failure::failed)?;
        align(&mut devices.bench(), &sweep, &stop, &mut next)
    } else {
        if !a.yes {
            if !interactive {
                return Err(Failure::input(
                    "give --yes to move real hardware unattended",
                ));
            }
            let question = format!("Move tube {} to its S-6 pose and sweep it?", a.tube);
            if !crate::hardware::confirm(&question) {
                return Err(Failure::input("not confirmed; nothing moved"));
            }
        }
        let mut devices = connect(&session.bench, &robot).map_err(Failure::failed)?;
        let (mut nobody, mut fixture) = (Nobody, None);
        let operator = operator_for(&session.bench, &mut nobody, &mut fixture);
        let clock = WallClock;
        align(
            &mut devices.bench(&clock, operator),
            &sweep,
            &stop,
            &mut next,
        )
    };
    match outcome.map_err(Failure::failed)? {
        (_, AlignNext::Quit) => Err(Failure::failed(
            "alignment stopped without accepting a placement",
        )),
        (r, _) if a.sweeps.is_some() && !r.advice.is_empty() => Err(Failure::failed(
            "the placement still needs a change (see the advice above)",
        )),
        _ => {
            crate::outln!("placement accepted for tube {}", a.tube);
            Ok(())
        }
    }
}
