//! The serial-lines driver against the serial-lines emulator on a pty,
//! with a fake plant: a 2 Hz sine sampled at 250 Hz by a "microcontroller"
//! whose microsecond counter is about to wrap at 2³².

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ctcr_devices::testing::drain_until;
use ctcr_devices::{DeviceError, Sensor, SensorSample};
use ctcr_drivers::serial_lines::{SerialLines, SerialLinesConfig};
use ctcr_emulate::plant::{Faults, LinePlant};
use ctcr_emulate::serial_lines::LinesServer;
use ctcr_sensors::SensorKind;

const PERIOD_US: u64 = 4_000;

/// A sine sampled every 4 ms from `start()`; every sample it hands out is
/// also recorded for the test.
struct SinePlant {
    t0: Option<Instant>,
    next_k: u64,
    t_us0: u64,
    produced: Arc<Mutex<Vec<(u64, f64)>>>,
    stopped: Arc<Mutex<bool>>,
}

impl LinePlant for SinePlant {
    fn start(&mut self) {
        self.t0 = Some(Instant::now());
        self.next_k = 0;
    }
    fn stop(&mut self) {
        self.t0 = None;
        *self.stopped.lock().unwrap() = true;
    }
    fn take_samples(&mut self) -> Vec<(u64, Vec<f64>)> {
        let Some(t0) = self.t0 else {
            return Vec::new();
        };
        let due = t0.elapsed().as_micros() as u64 / PERIOD_US;
        let mut out = Vec::new();
        while self.next_k <= due {
            let k = self.next_k;
            let t_s = (k * PERIOD_US) as f64 * 1e-6;
            let v = (2.0 * std::f64::consts::PI * 2.0 * t_s).sin();
            let t_us = self.t_us0 + k * PERIOD_US;
            self.produced.lock().unwrap().push((t_us, v));
            out.push((t_us, vec![v]));
            self.next_k += 1;
        }
        out
    }
}

struct Rig {
    server: LinesServer,
    produced: Arc<Mutex<Vec<(u64, f64)>>>,
    stopped: Arc<Mutex<bool>>,
    driver: SerialLines,
}

/// The emulator (counter starting 0.4 s before the 2³² wrap, written as a
/// u32) and a driver on its pty, both started.
fn rig(faults: Faults) -> Rig {
    let produced = Arc::new(Mutex::new(Vec::new()));
    let stopped = Arc::new(Mutex::new(false));
    let plant = SinePlant {
        t0: None,
        next_k: 0,
        t_us0: (1 << 32) - 400_000,
        produced: produced.clone(),
        stopped: stopped.clone(),
    };
    let mut server = LinesServer::open_pty(Arc::new(Mutex::new(plant)), faults)
        .unwrap()
        .wrap_t_us_at_u32(true);
    let mut cfg = SerialLinesConfig::new(server.device_path(), SensorKind::Inductive);
    cfg.timeout_s = 0.3;
    let mut driver = SerialLines::open(&cfg).unwrap();
    server.spawn().unwrap();
    driver.start().unwrap();
    Rig {
        server,
        produced,
        stopped,
        driver,
    }
}

fn collect(driver: &mut SerialLines, max: Duration) -> (Vec<SensorSample>, Option<DeviceError>) {
    drain_until(driver, max, Duration::from_millis(10), |_| false)
}

/// End to end: every line the emulator writes after `start()` becomes one
/// sample with the plant's value, in order, without gaps; the stamps keep
/// the 4 ms spacing across the u32 wrap of `t_us`.
#[test]
fn driver_reads_the_emulated_sine_in_order_across_the_u32_wrap() {
    let mut rig = rig(Faults::default());
    let (mut samples, err) = collect(&mut rig.driver, Duration::from_millis(1000));
    rig.driver.stop().unwrap();
    samples.extend(rig.driver.drain().unwrap());
    rig.server.shutdown().unwrap();
    assert!(err.is_none(), "{err:?}");
    assert!(*rig.stopped.lock().unwrap(), "shutdown stops the plant");
    let produced = rig.produced.lock().unwrap().clone();
    assert!(samples.len() >= 150, "only {} samples", samples.len());
    // The samples are a contiguous run of what the plant produced.
    let values: Vec<f64> = samples.iter().map(|s| s.values[0]).collect();
    let start = (0..produced.len())
        .find(|&j| {
            produced.len() - j >= values.len()
                && produced[j..j + values.len()]
                    .iter()
                    .zip(&values)
                    .all(|(p, v)| p.1 == *v)
        })
        .expect("samples are a contiguous run of the plant's samples");
    // The run crossed the wrap: its counters straddle 2³².
    let (first_t, last_t) = (produced[start].0, produced[start + values.len() - 1].0);
    assert!(first_t < 1 << 32 && last_t >= 1 << 32, "{first_t} {last_t}");
    let stats = rig.driver.stats();
    assert_eq!((stats.dropped, stats.restarts), (0, 0));
    // Regular stamps: 4 ms apart once the fit has settled, and the whole
    // run spans the device time it covers.
    for w in samples[20..].windows(2) {
        let dt = w[1].time_s - w[0].time_s;
        assert!((dt - 0.004).abs() < 1e-3, "step {dt}");
    }
    let span = samples.last().unwrap().time_s - samples[0].time_s;
    let device_span = (last_t - first_t) as f64 * 1e-6;
    assert!(
        (span - device_span).abs() < 0.02 * device_span + 0.005,
        "{span} vs {device_span}"
    );
}

/// Fault `garbage_lines_every = 5`: one line in five is garbage; the driver
/// drops and counts those and keeps the rest, without failing the stream.
#[test]
fn every_fifth_line_garbage_is_dropped_and_counted() {
    let mut rig = rig(Faults {
        garbage_lines_every: Some(5),
        ..Faults::default()
    });
    let (samples, err) = collect(&mut rig.driver, Duration::from_millis(1200));
    rig.driver.stop().unwrap();
    assert!(err.is_none(), "{err:?}");
    let stats = rig.driver.stats();
    assert!(stats.dropped > 10, "{stats:?}");
    // Four data lines per garbage line (±2 at either end of the run).
    let data = samples.len() as i64 + rig.driver.drain().unwrap().len() as i64;
    assert!(
        (data - 4 * stats.dropped as i64).abs() <= 8,
        "{data} vs {stats:?}"
    );
    let produced: Vec<f64> = rig.produced.lock().unwrap().iter().map(|p| p.1).collect();
    assert!(samples.iter().all(|s| produced.contains(&s.values[0])));
}

/// Fault `garbage_lines_every = 1`: nothing but garbage is a protocol
/// error (as with a wrong baud rate).
#[test]
fn only_garbage_is_a_protocol_error() {
    let mut rig = rig(Faults {
        garbage_lines_every: Some(1),
        ..Faults::default()
    });
    let (samples, err) = collect(&mut rig.driver, Duration::from_secs(3));
    assert!(samples.is_empty());
    let err = err.expect("an error");
    assert!(matches!(err, DeviceError::Protocol { .. }), "{err}");
}

/// Fault `sensor_stops_after_s`: the stream goes quiet and the driver
/// reports a timeout after the samples that came.
#[test]
fn sensor_stopping_is_a_timeout() {
    let mut rig = rig(Faults {
        sensor_stops_after_s: Some(0.4),
        ..Faults::default()
    });
    let (samples, err) = collect(&mut rig.driver, Duration::from_secs(3));
    assert!(samples.len() >= 40, "{}", samples.len());
    let err = err.expect("an error");
    assert!(matches!(err, DeviceError::Timeout { .. }), "{err}");
}

/// Closing the emulator's pty (a microcontroller unplugged) is a
/// disconnection for the driver.
#[test]
fn closing_the_emulator_disconnects_the_driver() {
    let mut rig = rig(Faults::default());
    let (samples, err) = collect(&mut rig.driver, Duration::from_millis(200));
    assert!(err.is_none(), "{err:?}");
    assert!(!samples.is_empty());
    rig.server.close().unwrap();
    let (_, err) = collect(&mut rig.driver, Duration::from_secs(3));
    let err = err.expect("an error");
    assert!(matches!(err, DeviceError::Disconnected { .. }), "{err}");
}
