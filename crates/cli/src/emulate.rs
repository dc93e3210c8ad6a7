//! `ctcr emulate`: the simulated bench's world served over the real
//! protocols on loopback and ptys, for CI and for trying a bench file.

use std::io::Write as _;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ctcr_bench::emulator::{EmulateOptions, Emulated, Emulators};
use ctcr_emulate::plant::Faults;

use crate::run::bench_file;
use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// What to serve: galil, aurora, serial-lines (one world shared by all).
    #[arg(required = true, value_parser = parse_device)]
    devices: Vec<Emulated>,
    /// Robot file; default: the paper's three-tube robot.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Bench file: the world's settings, axes, counts, reference pose,
    /// fixed loopback ports and pty links.
    #[arg(long)]
    bench: Option<PathBuf>,
    /// Seed of the world (true homes, noise).
    #[arg(long)]
    seed: Option<u64>,
    /// Galil listen address (loopback).
    #[arg(long)]
    listen: Option<SocketAddr>,
    /// Fixture channel listen address (loopback).
    #[arg(long)]
    fixture: Option<SocketAddr>,
    /// Write the bench file pointing `ctcr run` at these emulators here.
    #[arg(long)]
    write_bench: Option<PathBuf>,
    /// Write the true homes (JSON) here at start.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Append every Galil command received to this file.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Stop by itself after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Fault: close the Galil connection after the n-th BG.
    #[arg(long)]
    drop_connection_after_bg: Option<usize>,
    /// Fault: answer `?` to the n-th command after the first BG.
    #[arg(long)]
    reject_command_after_bg: Option<usize>,
    /// Fault: delay every reply (s).
    #[arg(long, default_value_t = 0.0)]
    reply_delay_s: f64,
    /// Fault: corrupt the CRC of every n-th Aurora BX reply.
    #[arg(long)]
    corrupt_crc_every: Option<usize>,
    /// Fault: the tracked tool leaves the volume this long after TSTART (s).
    #[arg(long)]
    tool_missing_after_s: Option<f64>,
    /// Fault: the sensor stops this long after its stream starts (s).
    #[arg(long)]
    sensor_stops_after_s: Option<f64>,
    /// Fault: every n-th serial line is garbage.
    #[arg(long)]
    garbage_lines_every: Option<usize>,
}

fn parse_device(s: &str) -> Result<Emulated, String> {
    s.parse()
}

pub fn run(a: Args) -> Result<(), Failure> {
    let (robot, _) = ctcr_model::Robot::load(a.robot.as_deref())?;
    let (bench, text) = bench_file(a.bench.as_deref(), None, a.seed)?;
    let mut text = text.unwrap_or_default();
    if let Some(seed) = a.seed {
        // The written bench file carries the seed the world uses.
        let mut t: toml::Table = text.parse().unwrap_or_default();
        t.insert("seed".into(), toml::Value::Integer(seed as i64));
        text = toml::to_string(&t).unwrap_or_default();
    }
    if let Some(d) = a.duration_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(Failure::input("--duration-s must be a positive number"));
        }
    }
    let opts = EmulateOptions {
        devices: a.devices.clone(),
        galil_listen: a.listen,
        fixture_listen: a.fixture,
        faults: Faults {
            drop_connection_after_bg: a.drop_connection_after_bg,
            reject_command_after_bg: a.reject_command_after_bg,
            reply_delay_s: a.reply_delay_s,
            corrupt_crc_every: a.corrupt_crc_every,
            tool_missing_after_s: a.tool_missing_after_s,
            sensor_stops_after_s: a.sensor_stops_after_s,
            garbage_lines_every: a.garbage_lines_every,
        },
        galil_log: a.log.clone(),
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let mut em = Emulators::start(&robot, &bench, &text, &opts).map_err(Failure::input)?;
    let truth = em.true_home_deg();
    if let Some(p) = &a.truth {
        let json = serde_json::json!({ "seed": em.seed(), "true_home_deg": truth });
        crate::calibrate::write_json(p, &json)?;
    }
    for (device, at) in em.endpoints() {
        crate::outln!("{device} on {at}");
    }
    if let Some(p) = &a.write_bench {
        // Atomically: a watcher never reads half a file.
        ctcr_workflow::session::write_atomic(p, em.bench_toml()).map_err(Failure::input)?;
        crate::outln!("bench file for ctcr run written to {}", p.display());
    }
    crate::outln!("serving (seed {}); Ctrl-C to stop", em.seed());
    let _ = std::io::stdout().flush();
    let started = Instant::now();
    while !stop.load(Ordering::SeqCst)
        && a.duration_s
            .is_none_or(|d| started.elapsed().as_secs_f64() < d)
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    em.shutdown();
    let homes: Vec<String> = truth.iter().map(|h| format!("{h:+.5}")).collect();
    crate::outln!("true homes (deg): {}", homes.join(" "));
    Ok(())
}
