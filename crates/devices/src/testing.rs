//! What the tests of the sensor drivers and their emulators share (feature
//! `testing`, which only their dev-dependencies turn on).

use std::time::{Duration, Instant};

use crate::{DeviceError, Sensor, SensorSample};

/// Drains `sensor` every `poll` until `enough` holds for the samples so
/// far, the stream fails or `max` passes: the samples, and the error that
/// ended the stream if one did.
pub fn drain_until(
    sensor: &mut impl Sensor,
    max: Duration,
    poll: Duration,
    enough: impl Fn(&[SensorSample]) -> bool,
) -> (Vec<SensorSample>, Option<DeviceError>) {
    let start = Instant::now();
    let mut all = Vec::new();
    while start.elapsed() < max {
        match sensor.drain() {
            Ok(s) => all.extend(s),
            Err(e) => return (all, Some(e)),
        }
        if enough(&all) {
            break;
        }
        std::thread::sleep(poll);
    }
    (all, None)
}

/// Asserts that `e` is the device refusing `command` for `reason`.
#[track_caller]
pub fn assert_refused(e: &DeviceError, command: &str, reason: &str) {
    match e {
        DeviceError::Refused {
            command: c,
            reason: r,
            ..
        } => {
            assert_eq!(c, command);
            assert_eq!(r, reason);
        }
        other => panic!("expected Refused, got {other:?}"),
    }
}
