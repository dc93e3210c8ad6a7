//! The session folder's layout, in one place:
//!
//! ```text
//! DIR/session.toml                   robot, bench, plan, settings, version (simulation: truth)
//! DIR/result.json                    rewritten atomically after every tube and round
//! DIR/tubeN/roundK/                  round K's recording (others at their homes, from below)
//! DIR/tubeN/roundK/from-above/       round K ≥ 2: others approached from above
//! DIR/tubeN/  and  tubeN/from-above/ the final round's recordings (copies), once settled
//! ```
//!
//! A one-tube robot has a single round, recorded in `tubeN/` itself. Every
//! recording folder holds `joint.csv` and `signal.csv`, streamed while the
//! motion runs, and `complete.json` once its whole S-7 motion was recorded:
//! a folder without it was cut (a fault, Ctrl-C) and is never used for a
//! home. Recordings cut in an earlier attempt are renamed
//! `joint.interrupted-K.csv` / `signal.interrupted-K.csv` before a resumed
//! session records again, so no raw data is ever overwritten.

use std::path::{Path, PathBuf};

use crate::Approach;

/// Written last into a recording folder: the S-7 motion was recorded whole.
pub const COMPLETE_MARKER: &str = "complete.json";
/// The joint stream of a recording.
pub const JOINT_FILE: &str = "joint.csv";
/// The sensor stream of a recording.
pub const SIGNAL_FILE: &str = "signal.csv";
/// The Level-2 folder of a session (`ctcr run --level2 N`).
pub const LEVEL2_DIR: &str = "level2";

/// The folder layout of one session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionLayout {
    root: PathBuf,
    tubes: usize,
}

/// One recording's folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingDir {
    /// The folder.
    pub path: PathBuf,
    /// Its name relative to `tubeN/` ("round2/from-above", "" for the final
    /// primary recording), as `result.json` names it.
    pub name: String,
}

impl RecordingDir {
    /// Whether its S-7 motion was recorded whole.
    pub fn is_complete(&self) -> bool {
        self.path.join(COMPLETE_MARKER).is_file() && self.has_streams()
    }

    /// Whether both stream files exist (complete or cut).
    pub fn has_streams(&self) -> bool {
        self.path.join(JOINT_FILE).is_file() && self.path.join(SIGNAL_FILE).is_file()
    }
}

/// Which recordings make up round `round` of a robot with `tubes` tubes:
/// round 1 is the paper's procedure (one recording); later rounds record
/// with the other tubes approached from below and from above.
pub fn approaches(round: usize, tubes: usize) -> &'static [Approach] {
    if tubes <= 1 {
        &[Approach::FromBelow]
    } else if round <= 1 {
        &[Approach::Preliminary]
    } else {
        &[Approach::FromBelow, Approach::FromAbove]
    }
}

impl SessionLayout {
    /// The layout of a session in `root` for a robot of `tubes` tubes.
    pub fn new(root: &Path, tubes: usize) -> Self {
        Self {
            root: root.to_path_buf(),
            tubes,
        }
    }

    /// The session folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Number of tubes.
    pub fn tubes(&self) -> usize {
        self.tubes
    }

    /// `session.toml`.
    pub fn info_path(&self) -> PathBuf {
        self.root.join("session.toml")
    }

    /// `result.json`.
    pub fn result_path(&self) -> PathBuf {
        self.root.join("result.json")
    }

    /// `level2/`: the Level-2 poses and what was identified from them.
    pub fn level2_dir(&self) -> PathBuf {
        self.root.join(LEVEL2_DIR)
    }

    /// `level2/poses.csv`: one row per recorded configuration.
    pub fn level2_poses(&self) -> PathBuf {
        self.level2_dir().join("poses.csv")
    }

    /// `level2/tip_samples.csv`: every tracker sample behind the poses.
    pub fn level2_samples(&self) -> PathBuf {
        self.level2_dir().join("tip_samples.csv")
    }

    /// `tubeN/` (1-based tube number).
    pub fn tube_dir(&self, tube: usize) -> PathBuf {
        self.root.join(format!("tube{tube}"))
    }

    fn sub(&self, tube: usize, name: String) -> RecordingDir {
        let mut path = self.tube_dir(tube);
        for part in name.split('/').filter(|p| !p.is_empty()) {
            path.push(part);
        }
        RecordingDir { path, name }
    }

    /// The folder of tube `tube`'s recording in round `round` with the
    /// others approached as `approach`.
    pub fn recording(&self, tube: usize, round: usize, approach: Approach) -> RecordingDir {
        if self.tubes <= 1 {
            return self.final_recording(tube, approach);
        }
        let mut name = format!("round{round}");
        if approach == Approach::FromAbove {
            name.push_str("/from-above");
        }
        self.sub(tube, name)
    }

    /// The final (settled) recording folders of a tube: `tubeN/` and
    /// `tubeN/from-above/`.
    pub fn final_recording(&self, tube: usize, approach: Approach) -> RecordingDir {
        let name = if approach == Approach::FromAbove {
            "from-above".to_string()
        } else {
            String::new()
        };
        self.sub(tube, name)
    }

    /// The recordings of a round, in order.
    pub fn round(&self, tube: usize, round: usize) -> Vec<RecordingDir> {
        approaches(round, self.tubes)
            .iter()
            .map(|&a| self.recording(tube, round, a))
            .collect()
    }

    /// Whether every recording of round `round` of `tube` is complete.
    pub fn round_complete(&self, tube: usize, round: usize) -> bool {
        self.round(tube, round)
            .iter()
            .all(RecordingDir::is_complete)
    }

    /// Whether round `round` of `tube` was started (any stream on disk).
    pub fn round_started(&self, tube: usize, round: usize) -> bool {
        self.round(tube, round)
            .iter()
            .any(RecordingDir::has_streams)
    }

    /// Rounds of `tube` with any recording on disk, ascending (a
    /// one-tube robot has round 1 only).
    pub fn rounds_on_disk(&self, tube: usize) -> Vec<usize> {
        let last = if self.tubes <= 1 { 1 } else { 100 };
        (1..=last)
            .take_while(|&k| self.round_started(tube, k))
            .collect()
    }

    /// Whether the final recordings of a tube were written (the session
    /// settled).
    pub fn final_complete(&self, tube: usize) -> bool {
        if self.tubes <= 1 {
            return self.round_complete(tube, 1);
        }
        self.final_recording(tube, Approach::Preliminary)
            .is_complete()
    }

    /// Renames the streams of a cut recording aside (`joint.interrupted-K.csv`)
    /// so that recording again into its folder overwrites nothing.
    pub fn set_aside(&self, rec: &RecordingDir) -> std::io::Result<()> {
        if rec.is_complete() || !rec.has_streams() {
            return Ok(());
        }
        let k = (1..)
            .find(|k| !rec.path.join(format!("joint.interrupted-{k}.csv")).exists())
            .unwrap_or(1);
        for stem in ["joint", "signal"] {
            let from = rec.path.join(format!("{stem}.csv"));
            if from.exists() {
                std::fs::rename(&from, rec.path.join(format!("{stem}.interrupted-{k}.csv")))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folders_follow_the_session_contract() {
        let l = SessionLayout::new(Path::new("/s"), 3);
        assert_eq!(l.tube_dir(2), Path::new("/s/tube2"));
        let r = l.recording(2, 3, Approach::FromAbove);
        assert_eq!(r.path, Path::new("/s/tube2/round3/from-above"));
        assert_eq!(r.name, "round3/from-above");
        assert_eq!(l.recording(1, 1, Approach::Preliminary).name, "round1");
        assert_eq!(
            l.final_recording(1, Approach::FromBelow).path,
            Path::new("/s/tube1")
        );
        assert_eq!(l.final_recording(1, Approach::FromAbove).name, "from-above");
        assert_eq!(l.round(1, 1).len(), 1);
        assert_eq!(l.round(1, 2).len(), 2);
        // One tube: one round, recorded in tubeN itself.
        let one = SessionLayout::new(Path::new("/s"), 1);
        assert_eq!(
            one.recording(1, 1, Approach::FromBelow).path,
            Path::new("/s/tube1")
        );
    }

    #[test]
    fn only_marked_recordings_are_complete_and_cut_ones_are_set_aside() {
        let tmp = std::env::temp_dir().join(format!("ctcr-layout-{}", std::process::id()));
        let l = SessionLayout::new(&tmp, 2);
        let r = l.recording(1, 1, Approach::Preliminary);
        std::fs::create_dir_all(&r.path).unwrap();
        std::fs::write(r.path.join(JOINT_FILE), "time_s,alpha_deg\n").unwrap();
        std::fs::write(r.path.join(SIGNAL_FILE), "time_s,value\n").unwrap();
        assert!(r.has_streams() && !r.is_complete());
        assert!(l.round_started(1, 1) && !l.round_complete(1, 1));
        assert_eq!(l.rounds_on_disk(1), vec![1]);
        l.set_aside(&r).unwrap();
        assert!(!r.has_streams());
        assert!(r.path.join("joint.interrupted-1.csv").exists());
        std::fs::write(r.path.join(JOINT_FILE), "x").unwrap();
        std::fs::write(r.path.join(SIGNAL_FILE), "x").unwrap();
        l.set_aside(&r).unwrap();
        assert!(r.path.join("signal.interrupted-2.csv").exists());
        std::fs::write(r.path.join(JOINT_FILE), "x").unwrap();
        std::fs::write(r.path.join(SIGNAL_FILE), "x").unwrap();
        std::fs::write(r.path.join(COMPLETE_MARKER), "{}").unwrap();
        assert!(l.round_complete(1, 1));
        std::fs::remove_dir_all(&tmp).unwrap();
    }
}
