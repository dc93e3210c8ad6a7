//! What the sensor drivers' stream threads share: a thread that owns the
//! device handle while it streams and hands it back when stopped, and the
//! order in which a stream's samples and its failure are delivered.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;

use ctcr_devices::{DeviceError, SensorSample};

/// A stream thread holding the device handle `T`; [`Worker::stop`] sets
/// its stop flag and joins it to get the handle back.
pub(crate) struct Worker<T> {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<T>,
}

impl<T: Send + 'static> Worker<T> {
    /// Starts `run` on a thread named `name` for the driver of `device`;
    /// it gets the stop flag to watch and returns the handle when it ends.
    /// A thread the system refuses is `device`'s error, naming `what`
    /// thread it was.
    pub(crate) fn start(
        device: &str,
        name: &str,
        what: &str,
        run: impl FnOnce(Arc<AtomicBool>) -> T + Send + 'static,
    ) -> Result<Self, DeviceError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || run(flag))
            .map_err(|e| DeviceError::Other {
                device: device.to_string(),
                detail: format!("cannot start the {what} thread: {e}"),
            })?;
        Ok(Self { stop, handle })
    }

    /// Stops the thread and returns its handle; `None` if it panicked
    /// (the handle is lost).
    pub(crate) fn stop(self) -> Option<T> {
        self.stop.store(true, Ordering::SeqCst);
        self.handle.join().ok()
    }
}

/// Stops the thread in `worker`, if one runs, and puts the handle it held
/// back into `handle`. False when the thread died with the handle.
pub(crate) fn stop_into<T: Send + 'static>(
    worker: &mut Option<Worker<T>>,
    handle: &mut Option<T>,
) -> bool {
    match worker.take().map(Worker::stop) {
        None => true,
        Some(Some(h)) => {
            *handle = Some(h);
            true
        }
        Some(None) => false,
    }
}

/// What a stream thread shares with its driver: the samples not yet
/// drained, the failure that ended the stream, and the driver's counters.
#[derive(Default)]
pub(crate) struct Shared<S> {
    pub(crate) samples: Vec<SensorSample>,
    pub(crate) error: Option<DeviceError>,
    pub(crate) stats: S,
}

impl<S> Shared<S> {
    /// A stream's delivery: the samples taken so far, and once the stream
    /// has failed, first the samples taken before the failure and then, on
    /// every later call, the error.
    pub(crate) fn drain(&mut self) -> Result<Vec<SensorSample>, DeviceError> {
        match &self.error {
            Some(e) if self.samples.is_empty() => Err(e.clone()),
            _ => Ok(std::mem::take(&mut self.samples)),
        }
    }
}

pub(crate) fn lock<S>(state: &Mutex<Shared<S>>) -> MutexGuard<'_, Shared<S>> {
    // Plain data: a panic elsewhere cannot leave it torn.
    state.lock().unwrap_or_else(|p| p.into_inner())
}
