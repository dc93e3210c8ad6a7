//! The serial-lines protocol served on a pseudo-terminal: a stand-in for a
//! microcontroller that streams `t_us,v1[,v2…]` lines (see
//! `ctcr_drivers::serial_lines` for the protocol).
//!
//! [`LinesServer::open_pty`] opens a pty pair; the driver opens
//! [`LinesServer::device_path`] like a real `/dev/ttyACM0`.
//! [`LinesServer::spawn`] starts the plant, writes the banner
//! `# ctcr serial-lines emulator` and then every sample the plant takes,
//! polling it every 2 ms, until [`LinesServer::shutdown`] (or drop) stops
//! and joins the writer.
//!
//! Faults: `sensor_stops_after_s` stops writing that long after `spawn`
//! (the pty stays open: the driver sees silence, not a hang-up);
//! `garbage_lines_every = n` replaces every n-th data line with garbage.

use std::io::Write;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::TTYPort;

use crate::plant::{Faults, LinePlant};

/// The first line written after `spawn`.
pub const BANNER: &str = "# ctcr serial-lines emulator";

/// How often the writer asks the plant for new samples.
pub const POLL_PERIOD: Duration = Duration::from_millis(2);

/// What can go wrong running the emulator.
#[derive(Debug, thiserror::Error)]
pub enum LinesServerError {
    /// The pty pair could not be created.
    #[error("cannot open a pseudo-terminal pair: {0}")]
    Pty(String),
    /// `spawn` on a running server.
    #[error("the serial-lines emulator is already running")]
    AlreadyRunning,
    /// `spawn` after `shutdown`.
    #[error("the serial-lines emulator was shut down: open a new one")]
    Closed,
    /// The writer thread could not start, or died.
    #[error("serial-lines emulator writer thread: {0}")]
    Thread(String),
}

/// Counters of the writer, readable while it runs.
#[derive(Debug, Default)]
pub struct LinesCounters {
    /// Data lines written intact.
    pub data_lines: AtomicU64,
    /// Garbage lines written in place of data lines.
    pub garbage_lines: AtomicU64,
    /// Samples dropped because the pty could not take them (nobody read).
    pub dropped_samples: AtomicU64,
}

struct Writer {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<TTYPort>,
}

/// A microcontroller streaming text lines on a pty.
pub struct LinesServer {
    plant: Arc<Mutex<dyn LinePlant>>,
    faults: Faults,
    master: Option<TTYPort>,
    /// Held open so the pty keeps its settings until a driver opens it.
    _slave: TTYPort,
    path: String,
    wrap_u32: bool,
    counters: Arc<LinesCounters>,
    writer: Option<Writer>,
}

impl LinesServer {
    /// Opens a pty pair serving `plant` with `faults`.
    pub fn open_pty(
        plant: Arc<Mutex<dyn LinePlant>>,
        faults: Faults,
    ) -> Result<Self, LinesServerError> {
        // A reader that stalls must not stall the writer for long.
        let (master, slave, path) =
            crate::pty::open_pair(Duration::from_millis(50)).map_err(LinesServerError::Pty)?;
        Ok(Self {
            plant,
            faults,
            master: Some(master),
            _slave: slave,
            path,
            wrap_u32: false,
            counters: Arc::new(LinesCounters::default()),
            writer: None,
        })
    }

    /// Writes `t_us` modulo 2³², as firmware using a 32-bit `micros()` does.
    pub fn wrap_t_us_at_u32(mut self, on: bool) -> Self {
        self.wrap_u32 = on;
        self
    }

    /// The path a driver opens (`/dev/pts/N`).
    pub fn device_path(&self) -> &str {
        &self.path
    }

    /// The writer's counters.
    pub fn counters(&self) -> Arc<LinesCounters> {
        self.counters.clone()
    }

    /// Starts the plant and the writer thread.
    pub fn spawn(&mut self) -> Result<(), LinesServerError> {
        if self.writer.is_some() {
            return Err(LinesServerError::AlreadyRunning);
        }
        let master = self.master.take().ok_or(LinesServerError::Closed)?;
        let stop = Arc::new(AtomicBool::new(false));
        let ctx = WriterContext {
            plant: self.plant.clone(),
            faults: self.faults.clone(),
            wrap_u32: self.wrap_u32,
            counters: self.counters.clone(),
            stop: stop.clone(),
        };
        let handle = std::thread::Builder::new()
            .name("ctcr-emulate-lines".to_string())
            .spawn(move || write_loop(master, ctx))
            .map_err(|e| LinesServerError::Thread(e.to_string()))?;
        self.writer = Some(Writer { stop, handle });
        Ok(())
    }

    /// Stops the writer, joins it and stops the plant. The pty stays
    /// open until the server is dropped.
    pub fn shutdown(&mut self) -> Result<(), LinesServerError> {
        let Some(writer) = self.writer.take() else {
            return Ok(());
        };
        writer.stop.store(true, Ordering::SeqCst);
        let joined = writer.handle.join();
        lock_plant(&self.plant).stop();
        match joined {
            Ok(master) => {
                self.master = Some(master);
                Ok(())
            }
            Err(_) => Err(LinesServerError::Thread("the writer panicked".to_string())),
        }
    }

    /// Shuts down and closes the pty: a driver reading it sees a hang-up,
    /// as when a microcontroller is unplugged.
    pub fn close(mut self) -> Result<(), LinesServerError> {
        self.shutdown()
    }
}

impl Drop for LinesServer {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

fn lock_plant(plant: &Mutex<dyn LinePlant>) -> std::sync::MutexGuard<'_, dyn LinePlant + 'static> {
    plant.lock().unwrap_or_else(|p| p.into_inner())
}

struct WriterContext {
    plant: Arc<Mutex<dyn LinePlant>>,
    faults: Faults,
    wrap_u32: bool,
    counters: Arc<LinesCounters>,
    stop: Arc<AtomicBool>,
}

/// One data line for a sample.
fn format_line(t_us: u64, values: &[f64], wrap_u32: bool) -> String {
    let t = if wrap_u32 { t_us % (1 << 32) } else { t_us };
    let mut line = t.to_string();
    for v in values {
        line.push(',');
        line.push_str(&v.to_string());
    }
    line.push('\n');
    line
}

fn write_loop(mut master: TTYPort, ctx: WriterContext) -> TTYPort {
    let started = Instant::now();
    lock_plant(&ctx.plant).start();
    // The banner is best effort, like a firmware's boot message.
    let _ = master.write_all(format!("{BANNER}\n").as_bytes());
    let stops_after = ctx
        .faults
        .sensor_stops_after_s
        .and_then(|s| Duration::try_from_secs_f64(s.max(0.0)).ok());
    let mut data_index: u64 = 0;
    while !ctx.stop.load(Ordering::SeqCst) {
        std::thread::sleep(POLL_PERIOD);
        let samples = lock_plant(&ctx.plant).take_samples();
        if stops_after.is_some_and(|d| started.elapsed() >= d) {
            // The sensor went quiet: samples are taken and lost.
            continue;
        }
        let mut chunk = String::new();
        for (t_us, values) in &samples {
            data_index += 1;
            let garbage = ctx
                .faults
                .garbage_lines_every
                .is_some_and(|n| n > 0 && data_index.is_multiple_of(n as u64));
            if garbage {
                chunk.push_str(&format!("~?garbage {data_index}?~\n"));
                ctx.counters.garbage_lines.fetch_add(1, Ordering::Relaxed);
            } else {
                chunk.push_str(&format_line(*t_us, values, ctx.wrap_u32));
                ctx.counters.data_lines.fetch_add(1, Ordering::Relaxed);
            }
        }
        if !chunk.is_empty() && master.write_all(chunk.as_bytes()).is_err() {
            // Nobody is reading and the pty buffer is full: the lines are
            // lost, as from a microcontroller's full USB buffer.
            ctx.counters
                .dropped_samples
                .fetch_add(samples.len() as u64, Ordering::Relaxed);
        }
    }
    master
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_carry_the_counter_and_every_value_round_trips() {
        assert_eq!(format_line(17, &[0.1, -2.5], false), "17,0.1,-2.5\n");
        assert_eq!(format_line((1 << 32) + 5, &[1.0], true), "5,1\n");
        assert_eq!(format_line((1 << 32) + 5, &[1.0], false), "4294967301,1\n");
        let v = std::f64::consts::PI / 7.0;
        let line = format_line(1, &[v], false);
        let back: f64 = line.trim().split(',').nth(1).unwrap().parse().unwrap();
        assert_eq!(back, v);
    }
}
