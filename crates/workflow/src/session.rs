//! The session's records: `session.toml`, `result.json` (both written
//! atomically), and reprocessing a session from its raw data. The folder
//! layout is [`crate::layout`]'s.

use std::io::Write;
use std::path::Path;

use ctcr_calib::{calibrate_loaded, io, RingMagnet, Settings};
use ctcr_sensors::SensorKind;
use serde::{Deserialize, Serialize};

use crate::layout::{approaches, RecordingDir, SessionLayout, JOINT_FILE, SIGNAL_FILE};
use crate::plan::Plan;
use crate::{Approach, WorkflowError};

/// What a simulation knows that a real bench does not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulationInfo {
    /// Seed of the simulated bench.
    pub seed: u64,
    /// True home of each tube (joint reading, deg).
    pub true_home_deg: Vec<f64>,
    /// Seed of the true robot when it differs from the robot file (bench
    /// key `true_robot_seed`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_robot_seed: Option<u64>,
}

/// `session.toml`: everything needed to understand and reprocess a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionInfo {
    /// ctcr version that recorded the session.
    pub software_version: String,
    /// Sensor kind.
    pub sensor: SensorKind,
    /// Sensor clock delay applied in processing (s).
    pub signal_delay_s: f64,
    /// Hall target: ring magnet OD, ID, height (mm).
    pub magnet_mm: [f64; 3],
    /// The robot file's text.
    pub robot_toml: String,
    /// The bench file's text (simulated bench), if any.
    pub bench_toml: Option<String>,
    /// The plan that was executed.
    pub plan: Plan,
    /// The command that started the session, if recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_line: Option<String>,
    /// Ground truth (simulation only).
    pub simulation: Option<SimulationInfo>,
}

impl SessionInfo {
    /// Why a session recorded with `self` cannot be resumed as `other`
    /// (`--resume`), if it cannot: a different robot, bench, sensor,
    /// processing setting, plan or simulation seed would mix two sessions.
    pub fn resume_mismatch(&self, other: &SessionInfo) -> Option<String> {
        let checks = [
            (self.robot_toml == other.robot_toml, "robot file"),
            (self.bench_toml == other.bench_toml, "bench file"),
            (self.sensor == other.sensor, "sensor"),
            (
                self.signal_delay_s == other.signal_delay_s && self.magnet_mm == other.magnet_mm,
                "processing settings",
            ),
            (self.plan == other.plan, "plan"),
            (
                self.simulation.as_ref().map(|s| s.seed)
                    == other.simulation.as_ref().map(|s| s.seed),
                "simulation seed",
            ),
        ];
        checks
            .iter()
            .find(|(same, _)| !same)
            .map(|(_, what)| format!("its {what} differs from this run's"))
    }

    /// Processing settings recorded for this session.
    pub fn settings(&self) -> Settings {
        let [od, id, h] = self.magnet_mm;
        Settings {
            sensor: self.sensor,
            signal_delay_s: self.signal_delay_s,
            magnet: RingMagnet::from_mm(od, id, h, 1.0),
        }
    }
}

/// One recording's calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingResult {
    /// Sub-folder of `tubeN` ("" for the primary recording).
    pub folder: String,
    /// Home from this recording (deg).
    pub alpha_c_deg: f64,
    /// Its standard error (deg).
    pub alpha_c_std_err_deg: f64,
    /// First pass extremum (deg).
    pub alpha_cl_deg: f64,
    /// Second pass extremum (deg).
    pub alpha_cr_deg: f64,
    /// ½(α_cl − α_cr) (deg).
    pub half_hysteresis_deg: f64,
    /// The four t_C (s, bench clock).
    pub segments_s: [f64; 4],
    /// Samples recorded: signal, joint.
    pub samples: [usize; 2],
    /// What the calibration of this recording warned about (saturated
    /// samples removed, implausible lag, misfit, repaired rows).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl RecordingResult {
    /// The result of recording `folder` from its calibration and the number
    /// of signal and joint samples it was made from.
    pub fn from_calibration(
        folder: &str,
        c: &ctcr_calib::Calibration,
        samples: [usize; 2],
    ) -> Self {
        Self {
            folder: folder.to_string(),
            alpha_c_deg: c.alpha_c_deg,
            alpha_c_std_err_deg: c.alpha_c_std_err_deg,
            alpha_cl_deg: c.alpha_cl_deg,
            alpha_cr_deg: c.alpha_cr_deg,
            half_hysteresis_deg: c.half_hysteresis_deg,
            segments_s: c.segments_s,
            samples,
            warnings: c.warnings.clone(),
        }
    }
}

/// One tube's calibration in `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TubeResult {
    /// Tube number (1 = innermost).
    pub tube: usize,
    /// The round whose recordings give this home.
    #[serde(default)]
    pub round: usize,
    /// A later round of this tube that was started but cut (its raw data is
    /// on disk, unused).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cut_round: Option<usize>,
    /// Home α_c (deg, joint reading): the mean over the final recordings.
    pub alpha_c_deg: f64,
    /// Its standard error (deg).
    pub alpha_c_std_err_deg: f64,
    /// Mean first-pass extremum (deg).
    pub alpha_cl_deg: f64,
    /// Mean second-pass extremum (deg).
    pub alpha_cr_deg: f64,
    /// The four t_C of the primary recording (s, bench clock).
    pub segments_s: [f64; 4],
    /// The final recordings (others approached from below, from above).
    pub recordings: Vec<RecordingResult>,
    /// Recordings of the earlier rounds (other tubes not yet at their final
    /// homes), for inspection; they do not enter α_c.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub earlier_rounds: Vec<RecordingResult>,
    /// True home (simulation only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_home_deg: Option<f64>,
    /// α_c − true home (simulation only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_deg: Option<f64>,
}

/// Combines a tube's final recordings: the mean, whose first-order
/// dependence on the other tubes' backlash offsets cancels.
pub fn combine(
    tube: usize,
    round: usize,
    recs: &[RecordingResult],
    earlier_rounds: Vec<RecordingResult>,
) -> TubeResult {
    let k = recs.len().max(1) as f64;
    let mean = |f: &dyn Fn(&RecordingResult) -> f64| recs.iter().map(f).sum::<f64>() / k;
    TubeResult {
        tube,
        round,
        cut_round: None,
        alpha_c_deg: mean(&|r| r.alpha_c_deg),
        alpha_c_std_err_deg: recs
            .iter()
            .map(|r| r.alpha_c_std_err_deg.powi(2))
            .sum::<f64>()
            .sqrt()
            / k,
        alpha_cl_deg: mean(&|r| r.alpha_cl_deg),
        alpha_cr_deg: mean(&|r| r.alpha_cr_deg),
        segments_s: recs.first().map(|r| r.segments_s).unwrap_or([0.0; 4]),
        recordings: recs.to_vec(),
        earlier_rounds,
        true_home_deg: None,
        error_deg: None,
    }
}

/// `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionResult {
    /// Sensor kind.
    pub sensor: SensorKind,
    /// Seed of the simulated bench (simulation only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Rounds run (the last one's recordings define the homes).
    #[serde(default)]
    pub rounds: usize,
    /// Whether the rounds settled and every tube's final recordings were
    /// written; `false` while running and after an early end.
    #[serde(default)]
    pub complete: bool,
    /// Per tube with a complete calibration, in calibration order.
    pub tubes: Vec<TubeResult>,
    /// What was kept and what was not (cut rounds, fallbacks).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
    /// Why the session ended early, if it did.
    #[serde(default)]
    pub error: Option<String>,
}

impl SessionResult {
    /// An empty result.
    pub fn new(sensor: SensorKind) -> Self {
        Self {
            sensor,
            seed: None,
            rounds: 0,
            complete: false,
            tubes: Vec::new(),
            notes: Vec::new(),
            error: None,
        }
    }

    /// Adds the simulation's truth: true home and error per tube.
    pub fn attach_truth(&mut self, sim: &SimulationInfo) {
        self.seed = Some(sim.seed);
        for t in &mut self.tubes {
            if let Some(&h) = sim.true_home_deg.get(t.tube - 1) {
                t.true_home_deg = Some(h);
                t.error_deg = Some(t.alpha_c_deg - h);
            }
        }
    }
}

pub(crate) fn io_err(path: &Path, e: std::io::Error) -> WorkflowError {
    WorkflowError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

fn encode_err(path: &Path, e: impl std::error::Error + Send + Sync + 'static) -> WorkflowError {
    WorkflowError::Encode {
        path: path.to_path_buf(),
        source: Box::new(e),
    }
}

/// Writes `text` to `path` atomically: a temporary file beside it, synced,
/// then renamed over it, so a reader (or a crash) never sees half a file.
pub fn write_atomic(path: &Path, text: &str) -> Result<(), WorkflowError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| io_err(path, e))
}

/// Writes `session.toml` (creating the folder).
pub fn write_info(dir: &Path, info: &SessionInfo) -> Result<(), WorkflowError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let text = toml::to_string_pretty(info).map_err(|e| encode_err(dir, e))?;
    write_atomic(&dir.join("session.toml"), &text)
}

/// Reads `session.toml`.
pub fn read_info(dir: &Path) -> Result<SessionInfo, WorkflowError> {
    let path = dir.join("session.toml");
    let text = std::fs::read_to_string(&path).map_err(|source| WorkflowError::NotASession {
        path: path.clone(),
        source,
    })?;
    toml::from_str(&text).map_err(|source| WorkflowError::SessionToml { path, source })
}

/// Reads `result.json`.
pub fn read_result(dir: &Path) -> Result<SessionResult, WorkflowError> {
    let path = dir.join("result.json");
    let text = std::fs::read_to_string(&path).map_err(|source| WorkflowError::Read {
        path: path.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| WorkflowError::SessionJson { path, source })
}

/// Writes `result.json` atomically.
pub fn write_result(dir: &Path, result: &SessionResult) -> Result<(), WorkflowError> {
    let path = dir.join("result.json");
    let text = serde_json::to_string_pretty(result).map_err(|e| encode_err(&path, e))? + "\n";
    write_atomic(&path, &text)
}

/// S-8..S-10 on one recording's files in `dir`.
pub fn process_recording(
    dir: &Path,
    tube: usize,
    folder: &str,
    settings: &Settings,
) -> Result<RecordingResult, WorkflowError> {
    let wrap = |e| WorkflowError::Calibration { tube, source: e };
    let joint = io::read_joint(&dir.join(JOINT_FILE)).map_err(wrap)?;
    let signal = io::read_signal(&dir.join(SIGNAL_FILE), settings.sensor).map_err(wrap)?;
    // With what the reader saw (raw Hall axes at their limit, repairs).
    let c = calibrate_loaded(&joint, &signal, settings).map_err(|f| wrap(f.error))?;
    Ok(RecordingResult::from_calibration(
        folder,
        &c,
        [signal.series.len(), joint.series.len()],
    ))
}

/// Processes the recordings of one round of a tube.
pub fn process_round(
    recs: &[RecordingDir],
    tube: usize,
    settings: &Settings,
) -> Result<Vec<RecordingResult>, WorkflowError> {
    recs.iter()
        .map(|r| process_recording(&r.path, tube, &r.name, settings))
        .collect()
}

/// What a session folder holds for one tube: its complete rounds, processed.
#[derive(Debug, Clone)]
pub struct TubeHistory {
    /// Tube number.
    pub tube: usize,
    /// Combined result of each round completed and processed, in order
    /// (round k at index k − 1).
    pub rounds: Vec<TubeResult>,
    /// The first round on disk that is not usable (cut, or its fit failed),
    /// and why.
    pub unusable: Option<(usize, String)>,
}

/// `result.json`'s entry for a tube whose completed rounds are `rounds`:
/// the latest, with the earlier rounds' recordings for inspection and the
/// round that was cut after it, if any.
pub fn latest_round(rounds: &[TubeResult], cut_round: Option<usize>) -> Option<TubeResult> {
    let (last, earlier) = rounds.split_last()?;
    let mut t = last.clone();
    t.earlier_rounds = earlier.iter().flat_map(|r| r.recordings.clone()).collect();
    t.cut_round = cut_round;
    Some(t)
}

impl TubeHistory {
    /// `result.json`'s entry (see [`latest_round`]).
    pub fn latest(&self) -> Option<TubeResult> {
        latest_round(&self.rounds, self.unusable.as_ref().map(|(k, _)| *k))
    }
}

/// Reads and processes every complete round of `tube`, stopping at the
/// first round that is cut or does not calibrate.
pub fn scan_tube(layout: &SessionLayout, tube: usize, settings: &Settings) -> TubeHistory {
    let mut h = TubeHistory {
        tube,
        rounds: Vec::new(),
        unusable: None,
    };
    for k in layout.rounds_on_disk(tube) {
        if !layout.round_complete(tube, k) {
            h.unusable = Some((
                k,
                format!("tube {tube}: round {k} was cut before its recording ended"),
            ));
            break;
        }
        match process_round(&layout.round(tube, k), tube, settings) {
            Ok(recs) => h.rounds.push(combine(tube, k, &recs, Vec::new())),
            Err(e) => {
                h.unusable = Some((k, e.to_string()));
                break;
            }
        }
    }
    h
}

/// The final recordings of a settled tube (`tubeN/`, `tubeN/from-above/`)
/// in place of its last round's folders, which they copy.
pub fn promote(layout: &SessionLayout, t: &mut TubeResult) -> Result<(), WorkflowError> {
    if layout.tubes() <= 1 {
        return Ok(());
    }
    let from = layout.round(t.tube, t.round);
    for (rec, src) in t.recordings.iter_mut().zip(&from) {
        let approach = if src.name.ends_with("from-above") {
            Approach::FromAbove
        } else {
            Approach::FromBelow
        };
        let to = layout.final_recording(t.tube, approach);
        std::fs::create_dir_all(&to.path).map_err(|e| io_err(&to.path, e))?;
        // The marker goes last: a crash mid-copy leaves no complete final.
        for f in [JOINT_FILE, SIGNAL_FILE, crate::layout::COMPLETE_MARKER] {
            std::fs::copy(src.path.join(f), to.path.join(f))
                .map_err(|e| io_err(&to.path.join(f), e))?;
        }
        rec.folder = to.name;
    }
    Ok(())
}

/// Reprocesses a session folder from its raw data, with the settings
/// recorded in `session.toml`, as the workflow did: per tube the latest
/// complete round (the final `tubeN/` recordings of a settled session), the
/// earlier rounds for inspection. A tube whose later round was cut or did
/// not calibrate keeps its latest complete round, and says so in
/// [`SessionResult::notes`]; a tube with no complete round is not listed,
/// and the first such failure is [`SessionResult::error`].
pub fn reprocess(dir: &Path) -> Result<SessionResult, WorkflowError> {
    let info = read_info(dir)?;
    let settings = info.settings();
    let tubes = info.plan.tubes.len();
    let layout = SessionLayout::new(dir, tubes);
    let mut result = SessionResult::new(info.sensor);
    let mut settled = tubes > 0;
    for tp in &info.plan.tubes {
        let tube = tp.tube;
        let h = scan_tube(&layout, tube, &settings);
        result.rounds = result.rounds.max(layout.rounds_on_disk(tube).len());
        let Some(mut t) = h.latest() else {
            settled = false;
            let why = h
                .unusable
                .map(|(_, why)| why)
                .unwrap_or_else(|| format!("tube {tube}: nothing was recorded"));
            result.error.get_or_insert(why);
            continue;
        };
        if let Some((k, why)) = &h.unusable {
            result.notes.push(format!(
                "tube {tube}: round {} kept; round {k} not used ({why})",
                t.round
            ));
        }
        if h.unusable.is_none() && layout.final_complete(tube) {
            // The final folders copy the last round: name them as the run did.
            for (rec, &a) in t.recordings.iter_mut().zip(approaches(t.round, tubes)) {
                rec.folder = layout.final_recording(tube, a).name;
            }
        } else {
            settled = false;
        }
        result.tubes.push(t);
    }
    result.complete = settled && result.error.is_none();
    if result.tubes.is_empty() && result.error.is_none() {
        return Err(WorkflowError::NoRecordings {
            path: dir.to_path_buf(),
        });
    }
    if let Some(sim) = &info.simulation {
        result.attach_truth(sim);
    }
    Ok(result)
}
