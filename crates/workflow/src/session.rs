//! The session folder: `session.toml`, `tubeN/joint.csv`, `tubeN/signal.csv`,
//! `result.json`; and reprocessing a session from its raw data.

use std::path::{Path, PathBuf};

use ctcr_calib::{calibrate, io, RingMagnet, Settings};
use ctcr_sensors::SensorKind;
use serde::{Deserialize, Serialize};

use crate::plan::Plan;
use crate::WorkflowError;

/// What a simulation knows that a real bench does not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulationInfo {
    /// Seed of the simulated bench.
    pub seed: u64,
    /// True home of each tube (joint reading, deg).
    pub true_home_deg: Vec<f64>,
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
    /// Ground truth (simulation only).
    pub simulation: Option<SimulationInfo>,
}

impl SessionInfo {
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
}

/// One tube's calibration in `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TubeResult {
    /// Tube number (1 = innermost).
    pub tube: usize,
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
    recs: &[RecordingResult],
    earlier_rounds: Vec<RecordingResult>,
) -> TubeResult {
    let k = recs.len().max(1) as f64;
    let mean = |f: &dyn Fn(&RecordingResult) -> f64| recs.iter().map(f).sum::<f64>() / k;
    TubeResult {
        tube,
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
    /// Per tube, in calibration order.
    pub tubes: Vec<TubeResult>,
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
            tubes: Vec::new(),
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

fn io_err(path: &Path, e: impl std::fmt::Display) -> WorkflowError {
    WorkflowError::Io {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

/// Writes `session.toml` (creating the folder).
pub fn write_info(dir: &Path, info: &SessionInfo) -> Result<(), WorkflowError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let text = toml::to_string_pretty(info).map_err(|e| io_err(dir, e))?;
    let path = dir.join("session.toml");
    std::fs::write(&path, text).map_err(|e| io_err(&path, e))
}

/// Reads `session.toml`.
pub fn read_info(dir: &Path) -> Result<SessionInfo, WorkflowError> {
    let path = dir.join("session.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| WorkflowError::Session {
        path: path.clone(),
        detail: format!("{e} (is this a session folder written by `ctcr run`?)"),
    })?;
    toml::from_str(&text).map_err(|e| WorkflowError::Session {
        path,
        detail: e.message().to_string(),
    })
}

/// Writes `result.json`.
pub fn write_result(dir: &Path, result: &SessionResult) -> Result<(), WorkflowError> {
    let path = dir.join("result.json");
    let text = serde_json::to_string_pretty(result).map_err(|e| io_err(&path, e))? + "\n";
    std::fs::write(&path, text).map_err(|e| io_err(&path, e))
}

/// S-8..S-10 on one recording's files in `dir`.
pub fn process_recording(
    dir: &Path,
    tube: usize,
    folder: &str,
    settings: &Settings,
) -> Result<RecordingResult, WorkflowError> {
    let wrap = |e| WorkflowError::Calibration { tube, source: e };
    let joint = io::read_joint(&dir.join("joint.csv")).map_err(wrap)?;
    let signal = io::read_signal(&dir.join("signal.csv"), settings.sensor).map_err(wrap)?;
    let c = calibrate(&joint.series, &signal.series, settings).map_err(wrap)?;
    Ok(RecordingResult {
        folder: folder.to_string(),
        alpha_c_deg: c.alpha_c_deg,
        alpha_c_std_err_deg: c.alpha_c_std_err_deg,
        alpha_cl_deg: c.alpha_cl_deg,
        alpha_cr_deg: c.alpha_cr_deg,
        half_hysteresis_deg: c.half_hysteresis_deg,
        segments_s: c.segments_s,
        samples: [signal.series.len(), joint.series.len()],
    })
}

/// Folder of tube `tube`'s recording in round `round` (a one-tube robot has
/// a single round, recorded in `tubeN` itself).
pub fn round_dir(dir: &Path, tube: usize, round: usize, tubes: usize) -> PathBuf {
    let td = dir.join(format!("tube{tube}"));
    if tubes == 1 {
        td
    } else {
        td.join(format!("round{round}"))
    }
}

/// Copies the converged round's recordings to `tubeN/` and
/// `tubeN/from-above/`, the files the session contract names.
pub fn promote_round(
    dir: &Path,
    tube: usize,
    round: usize,
    tubes: usize,
) -> Result<(), WorkflowError> {
    if tubes == 1 {
        return Ok(());
    }
    let td = dir.join(format!("tube{tube}"));
    let src = round_dir(dir, tube, round, tubes);
    for sub in ["", "from-above"] {
        let (from, to) = (src.join(sub), td.join(sub));
        if !has_recording(&from) {
            continue;
        }
        std::fs::create_dir_all(&to).map_err(|e| io_err(&to, e))?;
        for f in ["joint.csv", "signal.csv"] {
            std::fs::copy(from.join(f), to.join(f)).map_err(|e| io_err(&to.join(f), e))?;
        }
    }
    Ok(())
}

fn has_recording(dir: &Path) -> bool {
    dir.join("joint.csv").exists() && dir.join("signal.csv").exists()
}

/// Reprocesses a session folder from its raw data, with the settings
/// recorded in `session.toml`, as the workflow did: for every `tubeN`, its
/// final recordings (`tubeN/` and `tubeN/from-above/`) combined, and the
/// earlier rounds (`roundK/`) for inspection.
///
/// A session that ended early (a failed fit, a sensor timeout, Ctrl-C) has
/// no final recordings yet: then each tube's latest recorded round stands in,
/// the tubes that can be calibrated are, and the first failure is reported
/// in [`SessionResult::error`] rather than discarding the rest.
pub fn reprocess(dir: &Path) -> Result<SessionResult, WorkflowError> {
    let info = read_info(dir)?;
    let settings = info.settings();
    let mut result = SessionResult::new(info.sensor);
    for tube in 1.. {
        let td: PathBuf = dir.join(format!("tube{tube}"));
        let rounds: Vec<usize> = (1..=crate::MAX_ROUNDS)
            .take_while(|k| has_recording(&td.join(format!("round{k}"))))
            .collect();
        let finished = has_recording(&td);
        let final_dir = match (finished, rounds.last()) {
            (true, _) => td.clone(),
            (false, Some(k)) => td.join(format!("round{k}")),
            (false, None) => break,
        };
        let name = |d: &Path| d.strip_prefix(&td).unwrap_or(d).display().to_string();
        let outcome = (|| -> Result<TubeResult, WorkflowError> {
            let mut recs = vec![process_recording(
                &final_dir,
                tube,
                &name(&final_dir),
                &settings,
            )?];
            let above = final_dir.join("from-above");
            if has_recording(&above) {
                recs.push(process_recording(&above, tube, &name(&above), &settings)?);
            }
            // Earlier rounds: all but the one standing as final (a finished
            // session's final recordings are copies of its last round).
            let mut earlier = Vec::new();
            for &k in rounds.iter().take(rounds.len().saturating_sub(1)) {
                let rd = td.join(format!("round{k}"));
                earlier.push(process_recording(&rd, tube, &name(&rd), &settings)?);
                if has_recording(&rd.join("from-above")) {
                    earlier.push(process_recording(
                        &rd.join("from-above"),
                        tube,
                        &name(&rd.join("from-above")),
                        &settings,
                    )?);
                }
            }
            Ok(combine(tube, &recs, earlier))
        })();
        result.rounds = result.rounds.max(rounds.len().max(1));
        match outcome {
            Ok(t) => result.tubes.push(t),
            Err(e) => {
                result.error = Some(e.to_string());
                break;
            }
        }
    }
    if result.tubes.is_empty() && result.error.is_none() {
        return Err(WorkflowError::Session {
            path: dir.to_path_buf(),
            detail: "no tubeN/joint.csv and tubeN/signal.csv recordings in it".into(),
        });
    }
    if let Some(sim) = &info.simulation {
        result.attach_truth(sim);
    }
    Ok(result)
}
