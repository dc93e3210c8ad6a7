//! What the protocol servers emulate: the physical side of each device, as
//! small traits. The simulated bench's real-time world implements them
//! (`ctcr-bench`), tests implement them with simple fakes, and the servers
//! in [`crate::galil`], [`crate::aurora`] and [`crate::serial_lines`] only
//! speak the protocol.
//!
//! Every method is called with the plant's own clock advanced to "now":
//! an implementation runs its physics up to the wall time of the call.

/// Fault injection shared by the servers, chosen on the `ctcr emulate`
/// command line.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// Galil: close the TCP connection after this many `BG` commands.
    pub drop_connection_after_bg: Option<usize>,
    /// Galil: answer `?` (error code 1) to the n-th command (1-based)
    /// after the first `BG`.
    pub reject_command_after_bg: Option<usize>,
    /// Delay every reply by this long (s).
    pub reply_delay_s: f64,
    /// Aurora: corrupt the CRC of every n-th `BX` reply.
    pub corrupt_crc_every: Option<usize>,
    /// Aurora: report the tool as missing (out of volume) from this many
    /// seconds after `TSTART` on.
    pub tool_missing_after_s: Option<f64>,
    /// Sensor (Aurora or serial lines): stop answering / streaming this many
    /// seconds after the stream starts.
    pub sensor_stops_after_s: Option<f64>,
    /// Serial lines: replace every n-th data line with a line of garbage.
    pub garbage_lines_every: Option<usize>,
}

/// One axis' trapezoidal move as the controller profiles it (`PA`/`PR`,
/// `SP`, `AC`, `DC`, then `BG`), in encoder counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMove {
    /// Where the move ends (counts).
    pub target_counts: i64,
    /// Slew speed (counts/s, positive).
    pub speed_counts_s: f64,
    /// Acceleration (counts/s², positive).
    pub accel_counts_s2: f64,
    /// Deceleration (counts/s², positive).
    pub decel_counts_s2: f64,
}

/// The motion controller's axes (Galil: A, B, C, … in that order), in
/// encoder counts.
pub trait AxisPlant: Send {
    /// Number of axes the controller has (8 for a DMC-4080).
    fn axes(&self) -> usize;
    /// Servo ticks since power-up (1 ms each); the data record's sample
    /// number is this modulo 65,536.
    fn servo_ticks(&mut self) -> u64;
    /// Encoder position of `axis` (counts).
    fn position_counts(&mut self, axis: usize) -> i64;
    /// Whether `axis` is moving (profiling).
    fn is_moving(&mut self, axis: usize) -> bool;
    /// Starts the trapezoidal move `m` of `axis`. The caller has checked
    /// the software limits.
    fn start_move(&mut self, axis: usize, m: AxisMove);
    /// Decelerates `axis` to a stop (`ST`; `AB` aborts, which this models
    /// the same way).
    fn stop(&mut self, axis: usize);
    /// Redefines the position of `axis` (`DP`): the reading becomes `counts`.
    fn define_position(&mut self, axis: usize, counts: i64);
    /// The servo tick and the positions of `axes` at one instant, as a data
    /// record holds them (a controller latches its record in one servo
    /// sample). The default reads them one after the other; a plant whose
    /// time runs on while it is read overrides it.
    fn snapshot(&mut self, axes: &[usize]) -> (u64, Vec<i64>) {
        let ticks = self.servo_ticks();
        (
            ticks,
            axes.iter().map(|&a| self.position_counts(a)).collect(),
        )
    }
}

/// One tracker frame: what the Aurora measures at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerFrame {
    /// Frame number (the tracker counts frames from power-up).
    pub frame: u32,
    /// Tip coil (the tool) in the field generator's frame (mm), with the
    /// tracker's noise; `None` when it is out of the volume.
    pub tool_mm: Option<[f64; 3]>,
    /// The tool's orientation quaternion (q0, qx, qy, qz).
    pub tool_quat: [f64; 4],
    /// Reference tool in the field generator's frame: position (mm) and
    /// orientation quaternion (q0, qx, qy, qz).
    pub reference_mm: [f64; 3],
    /// Reference orientation quaternion (q0, qx, qy, qz).
    pub reference_quat: [f64; 4],
}

/// The EM tracker's physical side.
pub trait TrackerPlant: Send {
    /// Starts tracking (`TSTART`): frames begin.
    fn start_tracking(&mut self);
    /// Stops tracking (`TSTOP`).
    fn stop_tracking(&mut self);
    /// The newest complete frame, if tracking has produced one.
    fn latest_frame(&mut self) -> Option<TrackerFrame>;
}

/// A sensor read by a microcontroller that streams text lines.
pub trait LinePlant: Send {
    /// Starts sampling.
    fn start(&mut self);
    /// Stops sampling.
    fn stop(&mut self);
    /// Samples taken since the last call: (device time in µs, values).
    fn take_samples(&mut self) -> Vec<(u64, Vec<f64>)>;
}
