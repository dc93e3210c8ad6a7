//! The serial-lines driver against a scripted microcontroller on a pty
//! pair: the test writes the lines itself, so every protocol rule is
//! checked against bytes chosen here.

use std::io::Write;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ctcr_devices::testing::drain_until;
use ctcr_devices::{DeviceError, Sensor, SensorSample};
use ctcr_drivers::polled::unix_clock;
use ctcr_drivers::serial_lines::{Scale, SerialLines, SerialLinesConfig};
use ctcr_sensors::SensorKind;
use serialport::{SerialPort, TTYPort};

/// A pty pair: the test writes on the master, the driver opens the slave.
fn pty() -> (TTYPort, TTYPort, String) {
    let (mut master, slave) = TTYPort::pair().expect("pty pair");
    master.set_timeout(Duration::from_millis(200)).unwrap();
    let path = slave.name().expect("slave path");
    (master, slave, path)
}

fn config(path: &str, kind: SensorKind) -> SerialLinesConfig {
    let mut cfg = SerialLinesConfig::new(path, kind);
    cfg.timeout_s = 0.3;
    cfg
}

/// Drains until `enough` holds, an error arrives or `max` passes.
fn collect(
    sensor: &mut SerialLines,
    max: Duration,
    enough: impl Fn(&[SensorSample]) -> bool,
) -> (Vec<SensorSample>, Option<DeviceError>) {
    drain_until(sensor, max, Duration::from_millis(5), enough)
}

/// A pty (master, slave) with a started driver of `kind` on its slave.
fn started(kind: SensorKind) -> (TTYPort, TTYPort, SerialLines) {
    let (master, slave, path) = pty();
    let mut sensor = SerialLines::open(&config(&path, kind)).unwrap();
    sensor.start().unwrap();
    (master, slave, sensor)
}

fn values(samples: &[SensorSample]) -> Vec<Vec<f64>> {
    samples.iter().map(|s| s.values.clone()).collect()
}

#[test]
fn config_keys_parse_from_bench_toml_and_unknown_keys_are_refused() {
    let cfg: SerialLinesConfig = toml::from_str(
        r#"
        driver = "serial-lines"
        port = "/dev/ttyACM0"
        kind = "hall"
        scale = [0.5, 0.5, 2.0]
        columns = ["bx_mT", "by_mT", "bz_mT"]
        "#,
    )
    .unwrap();
    assert_eq!(cfg.baud, 115_200);
    assert_eq!(cfg.timeout_s, 0.5);
    assert_eq!(cfg.kind, SensorKind::Hall);
    assert_eq!(cfg.scale, Scale::PerColumn(vec![0.5, 0.5, 2.0]));
    let one: SerialLinesConfig = toml::from_str(
        "driver = \"serial-lines\"\nport = \"p\"\nkind = \"inductive\"\nscale = 0.00322265625\n",
    )
    .unwrap();
    assert_eq!(one.scale, Scale::All(3.3 / 1024.0));
    assert!(toml::from_str::<SerialLinesConfig>(
        "driver = \"serial-lines\"\nport = \"p\"\nkind = \"hall\"\nbaudrate = 9600\n"
    )
    .is_err());
}

#[test]
fn open_refuses_em_kind_mismatched_scale_and_a_missing_port() {
    let (_m, _s, path) = pty();
    let mut cfg = config(&path, SensorKind::Em);
    assert!(matches!(
        SerialLines::open(&cfg),
        Err(DeviceError::Other { .. })
    ));
    cfg.kind = SensorKind::Hall;
    cfg.scale = Scale::PerColumn(vec![1.0, 2.0]);
    let err = SerialLines::open(&cfg).err().unwrap().to_string();
    assert!(err.contains("2 factors for 3 columns"), "{err}");
    let cfg = config("/dev/does-not-exist-ctcr", SensorKind::Inductive);
    let err = SerialLines::open(&cfg).err().unwrap().to_string();
    assert!(
        err.contains("cannot open /dev/does-not-exist-ctcr"),
        "{err}"
    );
}

/// Protocol: data lines `t_us,v…` become samples (scaled, extra trailing
/// values ignored); `#` comments, blank lines and `\r\n` endings are
/// accepted; lines sent before `start()` are discarded.
#[test]
fn data_lines_become_scaled_samples_and_comments_blank_lines_and_crlf_are_ignored() {
    let (mut master, _slave, path) = pty();
    let mut cfg = config(&path, SensorKind::Inductive);
    cfg.scale = Scale::All(2.0);
    let mut sensor = SerialLines::open(&cfg).unwrap();
    assert_eq!(sensor.columns(), vec!["value"]);
    master.write_all(b"900,100\n950,100\n").unwrap();
    std::thread::sleep(Duration::from_millis(50));
    sensor.start().unwrap();
    master
        .write_all(b"# banner v1\r\n\r\n1000,1.5\r\n2000,2.5\n   \n# comment\n3000,3.5,99\n")
        .unwrap();
    let (samples, err) = collect(&mut sensor, Duration::from_secs(3), |s| s.len() >= 3);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(values(&samples), vec![vec![3.0], vec![5.0], vec![7.0]]);
    assert!(samples.windows(2).all(|w| w[1].time_s > w[0].time_s));
    let stats = sensor.stats();
    assert_eq!(stats.lines, 7);
    assert_eq!(stats.comments, 2);
    assert_eq!(stats.dropped, 0);
    assert_eq!(stats.last_comment.as_deref(), Some("comment"));
    sensor.stop().unwrap();
}

/// Protocol: a malformed line is dropped and counted, never turned into a
/// value: no number, a bad value, too few values, non-ASCII bytes.
#[test]
fn garbage_lines_are_counted_and_dropped() {
    let (mut master, _slave, path) = pty();
    let mut sensor = SerialLines::open(&config(&path, SensorKind::Hall)).unwrap();
    assert_eq!(sensor.columns(), vec!["bx_mT", "by_mT", "bz_mT"]);
    sensor.start().unwrap();
    master
        .write_all(
            b"1000,1,2,3,25.5\nxyz\n2000,1,abc,3\n3000,1,2\n4000,4,5,6\n\xff\xfe,5\n5000,7,8,9\n",
        )
        .unwrap();
    let (samples, err) = collect(&mut sensor, Duration::from_secs(3), |s| s.len() >= 3);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(
        values(&samples),
        vec![
            vec![1.0, 2.0, 3.0],
            vec![4.0, 5.0, 6.0],
            vec![7.0, 8.0, 9.0]
        ]
    );
    let stats = sensor.stats();
    assert_eq!(stats.dropped, 4);
    assert_eq!(stats.samples, 3);
    assert!(stats.last_error.is_some());
}

/// Contract: more than half of the lines over a second dropped is a
/// protocol error (the symptom of a wrong baud rate).
#[test]
fn a_second_of_mostly_garbage_is_a_protocol_error() {
    let (mut master, _slave, mut sensor) = started(SensorKind::Inductive);
    let writer = std::thread::spawn(move || {
        for k in 0..100u64 {
            let chunk = format!("{},{}\n~~\n#x\n%%\n", 1000 + k * 20_000, k);
            if master.write_all(chunk.as_bytes()).is_err() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        master
    });
    let (_, err) = collect(&mut sensor, Duration::from_secs(4), |_| false);
    let err = err.expect("an error");
    assert!(matches!(err, DeviceError::Protocol { .. }), "{err}");
    assert!(err.to_string().contains("baud rate"), "{err}");
    drop(writer.join());
}

/// Time: a u32 `t_us` wrapping at 2³² keeps the stamps monotonic and
/// regular (no line dropped, no restart).
#[test]
fn t_us_wrapping_at_2_pow_32_is_unwrapped() {
    let (mut master, _slave, mut sensor) = started(SensorKind::Inductive);
    let first: u64 = (1 << 32) - 20_000;
    for k in 0..20u64 {
        let t = (first + k * 4_000) % (1 << 32);
        master.write_all(format!("{t},{k}\n").as_bytes()).unwrap();
        std::thread::sleep(Duration::from_millis(4));
    }
    let (samples, err) = collect(&mut sensor, Duration::from_secs(3), |s| s.len() >= 20);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(samples.len(), 20);
    let stats = sensor.stats();
    assert_eq!((stats.dropped, stats.restarts), (0, 0));
    assert!(samples.windows(2).all(|w| w[1].time_s > w[0].time_s));
    // 19 steps of 4 ms on the device: the stamps span the same time (the
    // fit starts at rate 1 and the writer's sleeps only add jitter).
    let span = samples[19].time_s - samples[0].time_s;
    assert!((span - 0.076).abs() < 0.03, "span {span}");
}

/// Time: lines that arrive with jitter but carry regular `t_us` get
/// regular host stamps (the clock fit removes the transport jitter).
#[test]
fn jittered_arrival_with_regular_t_us_gives_regular_stamps() {
    let (mut master, _slave, path) = pty();
    let clock = unix_clock();
    let mut sensor =
        SerialLines::open_with_clock(&config(&path, SensorKind::Inductive), Arc::clone(&clock))
            .unwrap();
    sensor.start().unwrap();
    const N: usize = 150;
    const STEP_S: f64 = 0.010;
    let writer_clock = Arc::clone(&clock);
    let writer = std::thread::spawn(move || {
        let start = Instant::now();
        let mut sent_s = Vec::new();
        let mut state: u32 = 0x1234_5678;
        for k in 0..N {
            // Delay uniform in 0..6 ms after the tick (xorshift).
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let jitter_s = (state % 6000) as f64 * 1e-6;
            let due = start + Duration::from_secs_f64(k as f64 * STEP_S + jitter_s);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            sent_s.push(writer_clock());
            let t_us = 5_000_000 + k as u64 * 10_000;
            master
                .write_all(format!("{t_us},{k}\n").as_bytes())
                .unwrap();
        }
        (master, sent_s)
    });
    let (samples, err) = collect(&mut sensor, Duration::from_secs(6), |s| s.len() >= N);
    let (_master, sent_s) = writer.join().unwrap();
    assert!(err.is_none(), "{err:?}");
    assert_eq!(samples.len(), N);
    // Residuals from the straight line through (k, time): RMS over the
    // samples after the fit has 30 pairs.
    let rms_residual = |t: &[f64]| {
        let n = t.len() as f64;
        let ks: Vec<f64> = (0..t.len()).map(|k| k as f64).collect();
        let (mk, mt) = (ks.iter().sum::<f64>() / n, t.iter().sum::<f64>() / n);
        let sxx: f64 = ks.iter().map(|k| (k - mk).powi(2)).sum();
        let sxy: f64 = ks.iter().zip(t).map(|(k, t)| (k - mk) * (t - mt)).sum();
        let b = sxy / sxx;
        let ss: f64 = ks
            .iter()
            .zip(t)
            .map(|(k, t)| (t - (mt + b * (k - mk))).powi(2))
            .sum();
        (ss / n).sqrt()
    };
    let stamps: Vec<f64> = samples[30..].iter().map(|s| s.time_s).collect();
    let arrivals: Vec<f64> = sent_s[30..].to_vec();
    let (stamp_rms, arrival_rms) = (rms_residual(&stamps), rms_residual(&arrivals));
    // Uniform 0..6 ms delays scatter arrivals by 1.7 ms RMS; the fit over
    // ≥ 30 of them leaves about 1.7/√30 = 0.3 ms.
    assert!(arrival_rms > 1.2e-3, "arrival jitter only {arrival_rms}");
    assert!(
        stamp_rms < 0.7e-3,
        "stamps scatter {stamp_rms} s RMS (arrivals {arrival_rms})"
    );
}

/// Contract: a started stream that stops delivering for `timeout_s` is a
/// `Timeout` error, after the samples that did arrive.
#[test]
fn lines_stopping_is_a_timeout_after_the_samples_that_arrived() {
    let (mut master, _slave, mut sensor) = started(SensorKind::Inductive);
    master.write_all(b"1000,1\n2000,2\n").unwrap();
    let t0 = Instant::now();
    let (samples, err) = collect(&mut sensor, Duration::from_secs(3), |_| false);
    let waited = t0.elapsed().as_secs_f64();
    assert_eq!(values(&samples), vec![vec![1.0], vec![2.0]]);
    match err {
        Some(DeviceError::Timeout { waited_s, .. }) => {
            assert!((0.3..1.0).contains(&waited_s), "{waited_s}");
        }
        other => panic!("expected a timeout, got {other:?}"),
    }
    assert!((0.3..2.5).contains(&waited), "{waited}");
    // The error sticks until the stream is restarted.
    assert!(sensor.drain().is_err());
    sensor.stop().unwrap();
    sensor.start().unwrap();
    master.write_all(b"9000,9\n").unwrap();
    let (samples, err) = collect(&mut sensor, Duration::from_secs(3), |s| !s.is_empty());
    assert!(err.is_none(), "{err:?}");
    assert_eq!(values(&samples), vec![vec![9.0]]);
}

/// The timeout names what the firmware said last (a comment such as a
/// "sensor not found" message).
#[test]
fn comments_only_time_out_with_the_devices_last_words() {
    let (mut master, _slave, mut sensor) = started(SensorKind::Hall);
    master.write_all(b"# TLE493D not found\n").unwrap();
    let (_, err) = collect(&mut sensor, Duration::from_secs(3), |_| false);
    let err = err.expect("an error");
    assert!(matches!(err, DeviceError::Timeout { .. }), "{err}");
    assert!(err.to_string().contains("TLE493D not found"), "{err}");
}

/// Contract: the writer closing its end (a device unplugged) is
/// `Disconnected`.
#[test]
fn writer_closing_the_port_is_disconnected() {
    let (mut master, slave, mut sensor) = started(SensorKind::Inductive);
    master.write_all(b"1000,1\n").unwrap();
    let (samples, err) = collect(&mut sensor, Duration::from_secs(3), |s| !s.is_empty());
    assert!(err.is_none(), "{err:?}");
    assert_eq!(samples.len(), 1);
    drop(master);
    drop(slave);
    let (_, err) = collect(&mut sensor, Duration::from_secs(3), |_| false);
    let err = err.expect("an error");
    assert!(matches!(err, DeviceError::Disconnected { .. }), "{err}");
    // stop() still joins cleanly.
    sensor.stop().unwrap();
}

/// `identify()` (for `ctcr devices check`) reports the banner, the first
/// line, the values per line and the line rate from `t_us`.
#[test]
fn identify_reports_banner_rate_and_values_per_line() {
    let (mut master, _slave, path) = pty();
    let mut sensor = SerialLines::open(&config(&path, SensorKind::Hall)).unwrap();
    let writer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(100));
        master.write_all(b"# TLE493D 2GO\r\n").unwrap();
        for k in 0..60u64 {
            let line = format!("{},0.1,0.2,0.3,24.5\r\n", 77_000 + k * 10_000);
            master.write_all(line.as_bytes()).unwrap();
            std::thread::sleep(Duration::from_millis(10));
        }
        master
    });
    let id = sensor.identify().unwrap();
    drop(writer.join());
    assert_eq!(id.first_line.as_deref(), Some("# TLE493D 2GO"));
    assert_eq!(id.banner.as_deref(), Some("TLE493D 2GO"));
    assert_eq!(id.values_per_line, 4);
    assert_eq!(id.garbage_lines, 0);
    assert!(id.data_lines >= 30, "{}", id.data_lines);
    // t_us advances 10 ms per line: 100 lines/s exactly.
    assert!((id.lines_per_s - 100.0).abs() < 1e-6, "{}", id.lines_per_s);
}
