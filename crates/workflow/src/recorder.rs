//! S-7's two streams, written to disk as they arrive.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use ctcr_calib::io::StreamWriter;
use serde::Serialize;

use crate::layout::{RecordingDir, COMPLETE_MARKER, JOINT_FILE, SIGNAL_FILE};
use crate::{Bench, WorkflowError};

/// Raw streams reach the disk at least this often (bench seconds).
const FLUSH_PERIOD_S: f64 = 1.0;

/// Both streams of one S-7 motion, streamed to `joint.csv` and
/// `signal.csv` as they arrive and flushed at least once a second of bench
/// time, so a crash or a power loss loses at most the last second.
pub(crate) struct Recorder {
    tube_index: usize,
    dir: PathBuf,
    joint: StreamWriter<BufWriter<File>>,
    signal: StreamWriter<BufWriter<File>>,
    samples: [usize; 2],
    started_s: f64,
    last_flush_s: f64,
}

/// `complete.json`: what a whole recording holds.
#[derive(Serialize)]
struct CompleteMarker {
    tube: usize,
    signal_samples: usize,
    joint_samples: usize,
    started_s: f64,
    ended_s: f64,
}

fn io_err(path: &Path, e: std::io::Error) -> WorkflowError {
    WorkflowError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

impl Recorder {
    /// Opens the two files of `rec` for tube `tube_index` (0-based),
    /// setting aside what a cut earlier attempt left there.
    pub(crate) fn create(
        tube_index: usize,
        columns: &[&str],
        rec: &RecordingDir,
        now_s: f64,
        set_aside: impl FnOnce(&RecordingDir) -> std::io::Result<()>,
    ) -> Result<Self, WorkflowError> {
        let dir = &rec.path;
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        set_aside(rec).map_err(|e| io_err(dir, e))?;
        let marker = dir.join(COMPLETE_MARKER);
        if marker.exists() {
            std::fs::remove_file(&marker).map_err(|e| io_err(&marker, e))?;
        }
        let open = |name: &str, cols: &[&str]| {
            let path = dir.join(name);
            let f = File::create(&path).map_err(|e| io_err(&path, e))?;
            StreamWriter::new(BufWriter::new(f), cols).map_err(|e| io_err(&path, e))
        };
        Ok(Self {
            tube_index,
            dir: dir.clone(),
            joint: open(JOINT_FILE, &["alpha_deg"])?,
            signal: open(SIGNAL_FILE, columns)?,
            samples: [0, 0],
            started_s: now_s,
            last_flush_s: now_s,
        })
    }

    /// Writes what both devices delivered since the last call, then reports
    /// the first device failure (the data before it is kept).
    pub(crate) fn drain(&mut self, bench: &mut Bench<'_>) -> Result<(), WorkflowError> {
        let joint = bench.actuators.drain_stream();
        let signal = bench.sensor.drain();
        for s in joint.as_deref().unwrap_or_default() {
            let alpha = s
                .alpha_deg
                .get(self.tube_index)
                .copied()
                .unwrap_or(f64::NAN);
            self.joint
                .row(s.time_s, &[alpha])
                .map_err(|e| io_err(&self.dir, e))?;
            self.samples[1] += 1;
        }
        for s in signal.as_deref().unwrap_or_default() {
            self.signal
                .row(s.time_s, &s.values)
                .map_err(|e| io_err(&self.dir, e))?;
            self.samples[0] += 1;
        }
        let now = bench.clock.now_s();
        if now - self.last_flush_s >= FLUSH_PERIOD_S {
            self.joint.flush().map_err(|e| io_err(&self.dir, e))?;
            self.signal.flush().map_err(|e| io_err(&self.dir, e))?;
            self.last_flush_s = now;
        }
        joint?;
        signal?;
        Ok(())
    }

    /// Flushes and syncs both files; with `complete`, then writes the
    /// marker that says the whole motion is in them.
    pub(crate) fn finish(self, complete: bool, now_s: f64) -> Result<(), WorkflowError> {
        let dir = self.dir.clone();
        let io = |e: std::io::Error| io_err(&dir, e);
        for w in [self.joint, self.signal] {
            let f = w
                .into_inner()
                .map_err(io)?
                .into_inner()
                .map_err(|e| io(e.into_error()))?;
            f.sync_all().map_err(io)?;
        }
        if complete {
            let marker = CompleteMarker {
                tube: self.tube_index + 1,
                signal_samples: self.samples[0],
                joint_samples: self.samples[1],
                started_s: self.started_s,
                ended_s: now_s,
            };
            let text = serde_json::to_string_pretty(&marker).map_err(|e| io(e.into()))? + "\n";
            crate::session::write_atomic(&dir.join(COMPLETE_MARKER), &text)?;
        }
        Ok(())
    }
}
