//! Polled sensors: a background thread reads a synchronous device (an SPI
//! ADC, an I²C Hall sensor) at a fixed period into a buffer that
//! [`Sensor::drain`] empties.
//!
//! A polled read is synchronous: the host starts the transfer and the
//! device answers within it, so the host clock read around the transfer is
//! the sample time (no device counter, no clock fit). Each device decides
//! its own stamp through [`PolledDevice::poll`] (the MCP3008 uses the
//! transfer's midpoint; the TLE493D in master-controlled mode the moment
//! the conversion was triggered).
//!
//! Failure policy, shared by every polled driver:
//! * a read that fails (bus error) or returns an unusable frame (parity,
//!   stale, …) is counted and skipped, never turned into a value;
//! * no valid sample for `timeout_s` ends the stream with the last bus
//!   error if there was one, else [`DeviceError::Timeout`];
//! * more than half of the reads over a full second unusable ends the
//!   stream with [`DeviceError::Protocol`].
//!
//! The thread stops and is joined on [`Sensor::stop`] and on drop.

use crate::stream::{lock, Shared, Worker};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ctcr_devices::{DeviceError, Sensor, SensorSample};
use ctcr_sensors::SensorKind;

pub use ctcr_devices::{unix_clock, HostClock};

/// Most samples kept between two drains before the stream fails (about
/// an hour at 250 Hz): a caller that never drains would otherwise grow
/// memory without bound.
pub const MAX_BUFFERED_SAMPLES: usize = 1_000_000;

/// The outcome of one poll.
#[derive(Debug, Clone, PartialEq)]
pub enum Poll {
    /// A valid sample, stamped on the host clock.
    Sample(SensorSample),
    /// The device answered, but with nothing usable (why, for the stats).
    Skipped(String),
}

/// A device read synchronously, one sample per call.
pub trait PolledDevice: Send + 'static {
    /// Names the device in errors, e.g. `MCP3008 on /dev/spidev0.0 channel 2`.
    fn describe(&self) -> String;
    /// Called by [`Sensor::start`] in the caller's thread before polling
    /// begins (configure registers, prime a conversion); an error here is
    /// returned by `start`.
    fn prepare(&mut self, clock: &HostClock) -> Result<(), DeviceError> {
        let _ = clock;
        Ok(())
    }
    /// Reads one sample, stamping it on `clock`.
    fn poll(&mut self, clock: &HostClock) -> Result<Poll, DeviceError>;
}

/// How often to poll and how long a stream may go without a valid sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PollTiming {
    /// Poll period (s).
    pub period_s: f64,
    /// No valid sample for this long ends the stream (s).
    pub timeout_s: f64,
}

impl PollTiming {
    /// Checks that both times are finite and sensible (period 0.1 ms to
    /// 10 s, timeout longer than the period).
    pub fn validate(&self, device: &str) -> Result<(), DeviceError> {
        let bad = |detail: String| DeviceError::Other {
            device: device.to_string(),
            detail,
        };
        if !(self.period_s.is_finite() && (1e-4..=10.0).contains(&self.period_s)) {
            return Err(bad(format!(
                "period_s = {} is outside 0.0001..10 s: set a poll period in seconds",
                self.period_s
            )));
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > self.period_s) {
            return Err(bad(format!(
                "timeout_s = {} must be longer than period_s = {}",
                self.timeout_s, self.period_s
            )));
        }
        Ok(())
    }
}

/// Counters of a polled stream since the last [`Sensor::start`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PolledStats {
    /// Reads attempted.
    pub polls: u64,
    /// Valid samples buffered.
    pub samples: u64,
    /// Reads that answered with an unusable frame.
    pub skipped: u64,
    /// Reads that failed on the bus.
    pub failed: u64,
    /// Poll slots missed because a read (or the scheduler) ran late.
    pub overruns: u64,
    /// The newest reason a read was skipped or failed.
    pub last_problem: Option<String>,
}

/// Good/bad verdicts of the last second, to tell an occasional bad frame
/// from a stream that is mostly garbage (wrong baud rate, wrong device).
#[derive(Debug)]
pub(crate) struct QualityWindow {
    since: Instant,
    entries: VecDeque<(Instant, bool)>,
    bad: usize,
}

/// The span the garbage rate is judged over.
pub(crate) const QUALITY_WINDOW: Duration = Duration::from_secs(1);

impl QualityWindow {
    pub(crate) fn new(now: Instant) -> Self {
        Self {
            since: now,
            entries: VecDeque::new(),
            bad: 0,
        }
    }

    /// Records one verdict at `now`.
    pub(crate) fn push(&mut self, now: Instant, good: bool) {
        self.entries.push_back((now, good));
        if !good {
            self.bad += 1;
        }
        while let Some(&(t, g)) = self.entries.front() {
            if now.duration_since(t) <= QUALITY_WINDOW {
                break;
            }
            self.entries.pop_front();
            if !g {
                self.bad -= 1;
            }
        }
    }

    /// `(bad, total)` when the window has covered a full second and more
    /// than half of at least four verdicts in it are bad.
    pub(crate) fn mostly_bad(&self, now: Instant) -> Option<(usize, usize)> {
        let total = self.entries.len();
        let covered = now.duration_since(self.since) >= QUALITY_WINDOW;
        (covered && total >= 4 && 2 * self.bad > total).then_some((self.bad, total))
    }
}

type State = Shared<PolledStats>;

/// A [`Sensor`] that polls a [`PolledDevice`] from a background thread.
pub struct PolledSensor<D: PolledDevice> {
    device: Option<D>,
    name: String,
    kind: SensorKind,
    columns: Vec<&'static str>,
    timing: PollTiming,
    clock: HostClock,
    state: Arc<Mutex<State>>,
    worker: Option<Worker<D>>,
}

impl<D: PolledDevice> PolledSensor<D> {
    /// A stopped sensor over `device`, whose samples carry `columns`
    /// (the `signal.csv` names after `time_s`), stamped on `clock`.
    pub fn new(
        device: D,
        kind: SensorKind,
        columns: Vec<&'static str>,
        timing: PollTiming,
        clock: HostClock,
    ) -> Result<Self, DeviceError> {
        let name = device.describe();
        timing.validate(&name)?;
        Ok(Self {
            device: Some(device),
            name,
            kind,
            columns,
            timing,
            clock,
            state: Arc::new(Mutex::new(State::default())),
            worker: None,
        })
    }

    /// Counters of the current (or last) stream.
    pub fn stats(&self) -> PolledStats {
        lock(&self.state).stats.clone()
    }

    /// Whether the poll thread is running.
    pub fn is_running(&self) -> bool {
        self.worker.is_some()
    }

    /// The device, while the stream is stopped (for direct reads such as
    /// a `devices check`).
    pub fn device_mut(&mut self) -> Option<&mut D> {
        if self.worker.is_some() {
            None
        } else {
            self.device.as_mut()
        }
    }

    /// Stops the stream and gives the device back.
    pub fn into_device(mut self) -> Result<D, DeviceError> {
        self.stop()?;
        self.device.take().ok_or_else(|| self.lost())
    }

    fn lost(&self) -> DeviceError {
        DeviceError::Other {
            device: self.name.clone(),
            detail: "the poll thread died and took the device with it: open the sensor again"
                .to_string(),
        }
    }
}

impl<D: PolledDevice> Sensor for PolledSensor<D> {
    fn kind(&self) -> SensorKind {
        self.kind
    }

    fn columns(&self) -> Vec<&'static str> {
        self.columns.clone()
    }

    /// Prepares the device and starts polling; clears samples and stats
    /// left from a previous stream. Starting a running stream does nothing.
    fn start(&mut self) -> Result<(), DeviceError> {
        if self.worker.is_some() {
            return Ok(());
        }
        let mut device = self.device.take().ok_or_else(|| self.lost())?;
        if let Err(e) = device.prepare(&self.clock) {
            self.device = Some(device);
            return Err(e);
        }
        *lock(&self.state) = State::default();
        let (name, timing, clock, state) = (
            self.name.clone(),
            self.timing,
            self.clock.clone(),
            self.state.clone(),
        );
        let worker = Worker::start(&self.name, "ctcr-poll", "poll", move |stop| {
            let ctx = PollContext {
                name,
                timing,
                clock,
                state,
                stop,
            };
            poll_loop(device, ctx)
        })?;
        self.worker = Some(worker);
        Ok(())
    }

    /// Samples polled since the last call. Once the stream has failed,
    /// the samples taken before the failure come first; after them every
    /// call returns the error until the stream is restarted.
    fn drain(&mut self) -> Result<Vec<SensorSample>, DeviceError> {
        lock(&self.state).drain()
    }

    /// Stops polling and joins the thread; samples not yet drained stay
    /// available to [`Sensor::drain`].
    fn stop(&mut self) -> Result<(), DeviceError> {
        if crate::stream::stop_into(&mut self.worker, &mut self.device) {
            Ok(())
        } else {
            Err(self.lost())
        }
    }
}

impl<D: PolledDevice> Drop for PolledSensor<D> {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

struct PollContext {
    name: String,
    timing: PollTiming,
    clock: HostClock,
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
}

/// Sleeps until `due`, in slices short enough to notice a stop request;
/// false when stopped.
fn sleep_until(due: Instant, stop: &AtomicBool) -> bool {
    const SLICE: Duration = Duration::from_millis(20);
    loop {
        if stop.load(Ordering::SeqCst) {
            return false;
        }
        let now = Instant::now();
        if now >= due {
            return true;
        }
        std::thread::sleep((due - now).min(SLICE));
    }
}

fn poll_loop<D: PolledDevice>(mut device: D, ctx: PollContext) -> D {
    let start = Instant::now();
    let timeout = Duration::from_secs_f64(ctx.timing.timeout_s);
    let mut window = QualityWindow::new(start);
    let mut last_good = start;
    let mut slot: u64 = 0;
    loop {
        let due = start + Duration::from_secs_f64(slot as f64 * ctx.timing.period_s);
        if !sleep_until(due, &ctx.stop) {
            break;
        }
        let result = device.poll(&ctx.clock);
        let now = Instant::now();
        let mut state = lock(&ctx.state);
        state.stats.polls += 1;
        // The newest poll's bus error, the one to report on a timeout.
        let bus_error = match result {
            Ok(Poll::Sample(sample)) => {
                if state.samples.len() >= MAX_BUFFERED_SAMPLES {
                    state.error = Some(DeviceError::Other {
                        device: ctx.name.clone(),
                        detail: format!(
                            "{MAX_BUFFERED_SAMPLES} samples were not drained: call drain() more often"
                        ),
                    });
                    break;
                }
                state.samples.push(sample);
                state.stats.samples += 1;
                last_good = now;
                window.push(now, true);
                None
            }
            Ok(Poll::Skipped(reason)) => {
                state.stats.skipped += 1;
                state.stats.last_problem = Some(reason);
                window.push(now, false);
                None
            }
            Err(e) => {
                state.stats.failed += 1;
                state.stats.last_problem = Some(e.to_string());
                window.push(now, false);
                Some(e)
            }
        };
        if now.duration_since(last_good) > timeout {
            let last = state.stats.last_problem.clone();
            state.error = Some(bus_error.unwrap_or_else(|| DeviceError::Timeout {
                device: ctx.name.clone(),
                what: match last {
                    Some(p) => format!("valid sample (last problem: {p})"),
                    None => "valid sample".to_string(),
                },
                waited_s: now.duration_since(last_good).as_secs_f64(),
            }));
            break;
        }
        if let Some((bad, total)) = window.mostly_bad(now) {
            let last = state.stats.last_problem.clone().unwrap_or_default();
            state.error = Some(DeviceError::Protocol {
                device: ctx.name.clone(),
                command: "poll".to_string(),
                detail: format!(
                    "{bad} of the last {total} reads within 1 s were unusable (last: {last})"
                ),
            });
            break;
        }
        drop(state);
        // The next slot on the fixed grid; slots already past are skipped
        // rather than read in a burst.
        slot += 1;
        let elapsed_slots = now.duration_since(start).as_secs_f64() / ctx.timing.period_s;
        let next = elapsed_slots.ceil() as u64;
        if next > slot {
            lock(&ctx.state).stats.overruns += next - slot;
            slot = next;
        }
    }
    device
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quality_window_judges_only_a_full_second_of_mostly_bad_verdicts() {
        let t0 = Instant::now();
        let mut w = QualityWindow::new(t0);
        // Three bad of four, but only 0.3 s in: not judged yet.
        for (i, good) in [false, true, false, false].into_iter().enumerate() {
            w.push(t0 + Duration::from_millis(100 * i as u64), good);
        }
        assert_eq!(w.mostly_bad(t0 + Duration::from_millis(300)), None);
        // A full second later the same pattern is judged.
        let t1 = t0 + Duration::from_millis(1500);
        for (i, good) in [false, true, false, false].into_iter().enumerate() {
            w.push(t1 + Duration::from_millis(10 * i as u64), good);
        }
        let now = t1 + Duration::from_millis(30);
        // Only the verdicts of the last second count: 3 of 4 are bad.
        assert_eq!(w.mostly_bad(now), Some((3, 4)));
        // Exactly half bad is tolerated.
        let mut w = QualityWindow::new(t0);
        for i in 0..10u64 {
            w.push(t0 + Duration::from_millis(100 * i), i % 2 == 0);
        }
        assert_eq!(w.mostly_bad(t0 + Duration::from_millis(1000)), None);
    }

    #[test]
    fn timing_rejects_a_timeout_shorter_than_the_period() {
        let t = PollTiming {
            period_s: 0.1,
            timeout_s: 0.05,
        };
        assert!(t.validate("x").is_err());
        let t = PollTiming {
            period_s: f64::NAN,
            timeout_s: 1.0,
        };
        assert!(t.validate("x").is_err());
        let t = PollTiming {
            period_s: 0.004,
            timeout_s: 0.5,
        };
        assert!(t.validate("x").is_ok());
    }
}
