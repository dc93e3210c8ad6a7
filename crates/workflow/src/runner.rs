//! S-4..S-12 over the device traits, round by round, with the session's
//! records kept current on disk.

use std::sync::atomic::AtomicBool;

use ctcr_calib::Settings;
use ctcr_devices::Move;

use crate::layout::{approaches, RecordingDir, SessionLayout};
use crate::plan::TubePlan;
use crate::recorder::Recorder;
use crate::session::{self, combine, process_recording, scan_tube, SessionResult, TubeResult};
use crate::{Approach, Bench, ResumeError, RunSpec, Step, WorkflowError, CONVERGED_SIGMA};

/// Other tubes overshoot their home by this much before settling on it, so
/// that their backlash is taken up from a known side.
pub const APPROACH_OVERSHOOT_DEG: f64 = 3.0;

/// One run of the workflow: the devices, the plan, and what has been
/// calibrated so far.
pub(crate) struct Runner<'a, 's, 'b> {
    spec: &'a RunSpec<'s>,
    bench: &'a mut Bench<'b>,
    stop: &'a AtomicBool,
    progress: &'a mut dyn FnMut(&Step),
    layout: SessionLayout,
    settings: Settings,
    /// Per tube (0-based), its combined result of every completed round.
    history: Vec<Vec<TubeResult>>,
    /// Per tube, a round started but not completed.
    cut: Vec<Option<usize>>,
    /// The settled tubes with their final recordings, once the rounds end.
    finals: Option<Vec<TubeResult>>,
    notes: Vec<String>,
    /// The rotation command of every tube.
    alpha_cmd: Vec<f64>,
}

impl<'a, 's, 'b> Runner<'a, 's, 'b> {
    /// Checks the plan against the robot, limits and sensor, and writes
    /// `session.toml` (a new session) or reads what is complete (resume).
    pub(crate) fn new(
        spec: &'a RunSpec<'s>,
        bench: &'a mut Bench<'b>,
        stop: &'a AtomicBool,
        progress: &'a mut dyn FnMut(&Step),
    ) -> Result<Self, WorkflowError> {
        let n = spec.robot.len();
        spec.plan.check(spec.robot, spec.limits)?;
        if bench.sensor.kind() != spec.plan.sensor {
            return Err(WorkflowError::SensorMismatch {
                planned: spec.plan.sensor,
                bench: bench.sensor.kind(),
            });
        }
        if spec.max_rounds == 0 {
            return Err(WorkflowError::NoRounds);
        }
        let layout = SessionLayout::new(spec.dir, n);
        let settings = spec.info.settings();
        let mut runner = Self {
            spec,
            bench,
            stop,
            progress,
            layout,
            settings,
            history: vec![Vec::new(); n],
            cut: vec![None; n],
            finals: None,
            notes: Vec::new(),
            alpha_cmd: vec![0.0; n],
        };
        if spec.resume {
            runner.load_completed()?;
        } else {
            session::write_info(spec.dir, spec.info)?;
        }
        Ok(runner)
    }

    /// `--resume`: the rounds complete on disk become the history.
    fn load_completed(&mut self) -> Result<(), WorkflowError> {
        let dir = self.spec.dir;
        let resume_err = |problem: ResumeError| WorkflowError::Resume {
            path: dir.to_path_buf(),
            problem,
        };
        let recorded = session::read_info(dir)
            .map_err(|e| resume_err(ResumeError::Unreadable(Box::new(e))))?;
        if let Some(why) = recorded.resume_mismatch(self.spec.info) {
            return Err(resume_err(ResumeError::Mismatch { why }));
        }
        for tp in &self.spec.plan.tubes {
            let h = scan_tube(&self.layout, tp.tube, &self.settings);
            if let Some((k, why)) = &h.unusable {
                self.notes.push(format!(
                    "resumed: tube {}: round {k} recorded again ({why})",
                    tp.tube
                ));
            }
            self.history[tp.tube - 1] = h.rounds;
        }
        if self
            .spec
            .plan
            .tubes
            .iter()
            .all(|t| self.layout.final_complete(t.tube))
        {
            return Err(resume_err(ResumeError::Complete));
        }
        Ok(())
    }

    /// Runs to the end, or to the first failure, and writes `result.json`.
    pub(crate) fn run(mut self) -> Result<SessionResult, WorkflowError> {
        let outcome = self.run_rounds();
        if outcome.is_err() {
            // Halt everything; the data is already on disk.
            let _ = self.bench.actuators.stop();
            let _ = self.bench.actuators.stop_stream();
            let _ = self.bench.sensor.stop();
        }
        let result = self.result(outcome.as_ref().err().map(|e| e.to_string()));
        session::write_result(self.spec.dir, &result)?;
        outcome.map(|()| result)
    }

    /// `result.json` as things stand.
    fn result(&self, error: Option<String>) -> SessionResult {
        let mut r = SessionResult::new(self.spec.plan.sensor);
        r.rounds = self.history.iter().map(Vec::len).max().unwrap_or(0);
        r.notes = self.notes.clone();
        match &self.finals {
            Some(f) => {
                r.tubes = f.clone();
                r.complete = true;
            }
            None => {
                for tp in &self.spec.plan.tubes {
                    let i = tp.tube - 1;
                    let Some(t) = session::latest_round(&self.history[i], self.cut[i]) else {
                        continue;
                    };
                    if let Some(k) = self.cut[i] {
                        r.notes.push(format!(
                            "tube {}: round {} kept; round {k} was cut",
                            tp.tube, t.round
                        ));
                    }
                    r.tubes.push(t);
                }
            }
        }
        r.error = error;
        if let Some(sim) = &self.spec.info.simulation {
            r.attach_truth(sim);
        }
        r
    }

    fn write_progress(&self) -> Result<(), WorkflowError> {
        session::write_result(self.spec.dir, &self.result(None))
    }

    fn run_rounds(&mut self) -> Result<(), WorkflowError> {
        let n = self.spec.robot.len();
        // S-4: the current zero is the preliminary home; S-5: retract all tubes.
        (self.progress)(&Step::Retract);
        let retract = self.spec.plan.retract_beta_mm.clone();
        self.alpha_cmd = vec![0.0; n];
        let zero = self.alpha_cmd.clone();
        self.move_and_wait(&zero, &retract)?;
        // Round 1 is the paper's procedure: each tube with the inner ones at
        // their new homes and the outer ones at the preliminary zero. The
        // tubes couple (the outer tubes' curved parts are always exposed),
        // so later rounds repeat it with every other tube at its latest
        // home, approached from below and from above so that their backlash
        // offsets cancel in the mean, until no home moves by more than
        // CONVERGED_SIGMA from one round to the next.
        let last_round = if n > 1 { self.spec.max_rounds } else { 1 };
        // A resumed session carries on in the first round some tube lacks;
        // if its last round is complete for every tube, that round decides.
        let done = self.history.iter().map(Vec::len).min().unwrap_or(0);
        if done >= 1 && self.round_settles(done, last_round) {
            return self.settle();
        }
        for round in done + 1..=last_round {
            let tubes: Vec<TubePlan> = self.spec.plan.tubes.clone();
            for tp in &tubes {
                if self.history[tp.tube - 1].len() >= round {
                    continue;
                }
                self.cut[tp.tube - 1] = Some(round);
                let t = self.calibrate_tube(tp, round)?;
                self.cut[tp.tube - 1] = None;
                self.history[tp.tube - 1].push(t);
                self.write_progress()?;
            }
            if self.round_settles(round, last_round) {
                return self.settle();
            }
        }
        Ok(())
    }

    /// Whether the rounds end with `round` (reported as a step): the last
    /// allowed, or no home moved by more than CONVERGED_SIGMA since the
    /// round before (round 1 has no predecessor: change = ∞).
    fn round_settles(&mut self, round: usize, last_round: usize) -> bool {
        let change = self.largest_change(round);
        let converged =
            self.spec.robot.len() == 1 || round >= last_round || change <= CONVERGED_SIGMA;
        (self.progress)(&Step::RoundDone {
            round,
            largest_change_sigma: change,
            converged,
        });
        converged
    }

    /// The change of each home from round − 1 to round, in standard
    /// deviations of the difference of two independent estimates; ∞ when a
    /// tube has no earlier round.
    fn largest_change(&self, round: usize) -> f64 {
        self.history
            .iter()
            .map(|h| {
                match (
                    round.checked_sub(2).and_then(|k| h.get(k)),
                    h.get(round - 1),
                ) {
                    (Some(p), Some(t)) => {
                        let sd =
                            (t.alpha_c_std_err_deg.powi(2) + p.alpha_c_std_err_deg.powi(2)).sqrt();
                        (t.alpha_c_deg - p.alpha_c_deg).abs() / sd.max(1e-12)
                    }
                    _ => f64::INFINITY,
                }
            })
            .fold(0.0, f64::max)
    }

    /// The rounds settled: copy every tube's last round to its final folders.
    fn settle(&mut self) -> Result<(), WorkflowError> {
        let mut finals = Vec::new();
        for tp in &self.spec.plan.tubes {
            let Some(mut t) = session::latest_round(&self.history[tp.tube - 1], None) else {
                continue;
            };
            session::promote(&self.layout, &mut t)?;
            finals.push(t);
        }
        self.finals = Some(finals);
        Ok(())
    }

    /// S-1..S-3, S-6, S-7 and S-8..S-10 for one tube in one round, then S-11.
    fn calibrate_tube(&mut self, tp: &TubePlan, round: usize) -> Result<TubeResult, WorkflowError> {
        let n = self.spec.robot.len();
        let i = tp.tube - 1;
        (self.progress)(&Step::PlaceSensor { tube: tp.tube });
        self.bench.operator.place_sensor(tp.tube, tp)?;
        let mut recs = Vec::new();
        for &approach in approaches(round, n) {
            (self.progress)(&Step::Extend {
                round,
                tube: tp.tube,
                approach,
            });
            // The other tubes to their homes (zero if not yet calibrated),
            // tube i to its sweep start, all tubes to the S-6 pose.
            let side = if approach == Approach::FromAbove {
                1.0
            } else {
                -1.0
            };
            let mut pre = self.alpha_cmd.clone();
            for k in (0..n).filter(|&k| k != i) {
                self.alpha_cmd[k] = self.history[k].last().map_or(0.0, |t| t.alpha_c_deg);
                pre[k] = self.alpha_cmd[k] + side * APPROACH_OVERSHOOT_DEG;
            }
            self.alpha_cmd[i] = tp.alpha_start_deg;
            pre[i] = tp.alpha_start_deg;
            self.move_and_wait(&pre, &tp.beta_mm)?;
            let cmd = self.alpha_cmd.clone();
            self.move_and_wait(&cmd, &tp.beta_mm)?;
            let rec = self.layout.recording(tp.tube, round, approach);
            self.record_sweep(tp, round, approach, &rec)?;
            (self.progress)(&Step::Process {
                round,
                tube: tp.tube,
                approach,
            });
            recs.push(process_recording(
                &rec.path,
                tp.tube,
                &rec.name,
                &self.settings,
            )?);
        }
        let combined = combine(tp.tube, round, &recs, Vec::new());
        let (ac, se) = (combined.alpha_c_deg, combined.alpha_c_std_err_deg);
        // S-11: tube i to its home; S-12: next tube.
        if ac < tp.alpha_start_deg || ac > tp.alpha_end_deg {
            return Err(WorkflowError::HomeOutsideSweep {
                tube: tp.tube,
                home_deg: ac,
            });
        }
        self.alpha_cmd[i] = ac;
        let cmd = self.alpha_cmd.clone();
        self.move_and_wait(&cmd, &tp.beta_mm)?;
        (self.progress)(&Step::Home {
            round,
            tube: tp.tube,
            alpha_c_deg: ac,
            std_err_deg: se,
        });
        Ok(combined)
    }

    /// S-7 for one tube: record both streams over rest / sweep / rest /
    /// sweep back / rest into `rec` (kept also when recording fails; marked
    /// complete only when the whole motion was recorded).
    fn record_sweep(
        &mut self,
        tp: &TubePlan,
        round: usize,
        approach: Approach,
        rec: &RecordingDir,
    ) -> Result<(), WorkflowError> {
        let i = tp.tube - 1;
        let columns = self.bench.sensor.columns();
        let layout = self.layout.clone();
        let mut recorder = Recorder::create(i, &columns, rec, self.bench.clock.now_s(), |r| {
            layout.set_aside(r)
        })?;
        let recorded = (|| -> Result<(), WorkflowError> {
            self.bench
                .actuators
                .start_stream(self.spec.motion.encoder_period_s)?;
            self.bench.sensor.start()?;
            self.rest(&mut recorder)?;
            for (pass, target) in [(1, tp.alpha_end_deg), (2, tp.alpha_start_deg)] {
                (self.progress)(&Step::Sweep {
                    round,
                    tube: tp.tube,
                    pass,
                    approach,
                });
                self.alpha_cmd[i] = target;
                self.sweep(tp, &mut recorder)?;
                self.rest(&mut recorder)?;
            }
            Ok(())
        })();
        let _ = self.bench.sensor.stop();
        let _ = self.bench.actuators.stop_stream();
        // What arrived between the last poll and the stop is kept too.
        let tail = recorder.drain(self.bench);
        let complete = recorded.is_ok() && tail.is_ok();
        recorder.finish(complete, self.bench.clock.now_s())?;
        recorded.and(tail)
    }

    fn rest(&mut self, rec: &mut Recorder) -> Result<(), WorkflowError> {
        let motion = self.spec.motion;
        crate::rest(
            self.bench,
            motion.rest_s,
            motion.poll_s,
            self.stop,
            &mut |b| rec.drain(b),
        )
    }

    fn sweep(&mut self, tp: &TubePlan, rec: &mut Recorder) -> Result<(), WorkflowError> {
        let i = tp.tube - 1;
        let a = self.alpha_cmd[i];
        if a < tp.alpha_start_deg - 1e-9 || a > tp.alpha_end_deg + 1e-9 {
            return Err(WorkflowError::RotationOutsideSweep { tube: tp.tube });
        }
        let m = Move {
            alpha_deg: self.alpha_cmd.iter().map(|&a| Some(a)).collect(),
            beta_mm: vec![None; self.alpha_cmd.len()],
            rotation_speed_deg_s: self.spec.motion.rotation_speed_deg_s,
            translation_speed_mm_s: self.spec.motion.translation_speed_mm_s,
        };
        self.execute(&m, Some(rec))
    }

    fn move_and_wait(&mut self, alpha: &[f64], beta: &[f64]) -> Result<(), WorkflowError> {
        let m = Move {
            alpha_deg: alpha.iter().map(|&a| Some(a)).collect(),
            beta_mm: beta.iter().map(|&b| Some(b)).collect(),
            rotation_speed_deg_s: self.spec.motion.positioning_speed_deg_s,
            translation_speed_mm_s: self.spec.motion.translation_speed_mm_s,
        };
        self.execute(&m, None)
    }

    /// Sends one move (after checking it against the limits) and waits for
    /// it, draining the streams into `rec` while it runs.
    fn execute(&mut self, m: &Move, mut rec: Option<&mut Recorder>) -> Result<(), WorkflowError> {
        crate::execute_move(
            self.bench,
            m,
            self.spec.limits,
            self.spec.motion.poll_s,
            self.stop,
            &mut |bench| match rec.as_deref_mut() {
                Some(r) => r.drain(bench),
                None => Ok(()),
            },
        )
    }
}
