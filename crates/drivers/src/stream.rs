//! What the sensor drivers' stream threads share: a thread that owns the
//! device handle while it streams and hands it back when stopped, and the
//! order in which a stream's samples and its failure are delivered.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use ctcr_devices::{DeviceError, SensorSample};

/// A stream thread holding the device handle `T`; [`Worker::stop`] sets
/// its stop flag and joins it to get the handle back.
pub(crate) struct Worker<T> {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<T>,
}

impl<T: Send + 'static> Worker<T> {
    /// Starts `run` on a thread named `name`; it gets the stop flag to
    /// watch and returns the handle when it ends.
    pub(crate) fn spawn(
        name: &str,
        run: impl FnOnce(Arc<AtomicBool>) -> T + Send + 'static,
    ) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || run(flag))?;
        Ok(Self { stop, handle })
    }

    /// Stops the thread and returns its handle; `None` if it panicked
    /// (the handle is lost).
    pub(crate) fn stop(self) -> Option<T> {
        self.stop.store(true, Ordering::SeqCst);
        self.handle.join().ok()
    }
}

/// A stream's delivery: the samples taken so far, and once the stream has
/// failed, first the samples taken before the failure and then, on every
/// later call, the error.
pub(crate) fn drain(
    samples: &mut Vec<SensorSample>,
    error: &Option<DeviceError>,
) -> Result<Vec<SensorSample>, DeviceError> {
    match error {
        Some(e) if samples.is_empty() => Err(e.clone()),
        _ => Ok(std::mem::take(samples)),
    }
}
