//! The report of a session folder written by `ctcr run`: summary, plan,
//! every tube's rounds with their recordings drawn, the convergence of the
//! rounds, and provenance.

use std::path::{Path, PathBuf};

use ctcr_calib::Settings;
use ctcr_workflow::layout::{approaches, RecordingDir, SessionLayout, COMPLETE_MARKER};
use ctcr_workflow::session::{combine, read_info, read_result, reprocess, RecordingResult};
use ctcr_workflow::{Approach, SessionInfo, SessionResult, TubeResult};

use super::doc::{self, callout, num, page, pre, signed, Html, Level, Section, Table};
use super::figures::{convergence_svg, TubeRounds};
use super::provenance;
use super::recording::{self, Outcome, Processed};
use super::{write_into, ReportError};

/// Most files listed in the provenance table (a session of five rounds of
/// four tubes has about 150).
const MAX_FILES: usize = 5000;

/// α_c of the report's reprocessing and of `result.json` may differ by
/// this much (deg) before the report says so: both come from the same
/// files and code, so any larger difference means another ctcr version or
/// edited files.
const REPROCESS_TOLERANCE_DEG: f64 = 1e-9;

/// One recording of a round.
struct RecView {
    /// Its folder's name relative to `tubeN/` ("round2/from-above").
    name: String,
    /// How the other tubes were approached.
    approach: Approach,
    /// Whether its S-7 motion was recorded whole.
    complete: bool,
    /// Its streams read and processed, or why not.
    processed: Result<Processed, String>,
}

/// One round of one tube.
struct RoundView {
    /// Round number.
    round: usize,
    /// Its recordings, in order.
    recordings: Vec<RecView>,
    /// The round's home, when every recording is complete and calibrated.
    home: Option<TubeResult>,
}

/// One tube.
struct TubeView {
    /// Tube number.
    tube: usize,
    /// Rounds on disk.
    rounds: Vec<RoundView>,
}

/// Everything the report is built from.
struct Model {
    dir: PathBuf,
    info: SessionInfo,
    settings: Settings,
    result: Option<SessionResult>,
    tubes: Vec<TubeView>,
    errors: Vec<String>,
    warnings: Vec<String>,
    notes: Vec<String>,
}

/// The report of the session in `dir` as one HTML document. The session's
/// recordings are processed again (S-8..S-10, with the settings of its
/// `session.toml`) to draw them; `result.json` gives the summary, and a
/// session without a readable one is reprocessed whole.
///
/// Refused when `session.toml` is missing or unreadable; anything wrong
/// further in (a cut recording, a file that does not parse, a fit that
/// fails) is shown in the report instead.
pub fn session_report(dir: &Path) -> Result<String, ReportError> {
    let m = load(dir)?;
    let mut sections = vec![
        Section::new("summary", "Summary", summary(&m)),
        Section::new("plan", "Plan", plan(&m)),
    ];
    for t in &m.tubes {
        sections.push(Section::new(
            &format!("tube{}", t.tube),
            format!("Tube {}", t.tube),
            tube_body(&m, t),
        ));
    }
    sections.push(Section::new(
        "convergence",
        "Convergence of the rounds",
        convergence(&m),
    ));
    let level2 = m.dir.join(ctcr_workflow::layout::LEVEL2_DIR);
    if level2.join(super::level2::IDENTIFY_JSON).is_file() {
        sections.push(super::level2::section(&level2));
    } else if level2.is_dir() {
        sections.push(Section::new(
            "level2",
            "Level 2: geometric calibration",
            doc::callout(
                doc::Level::Warning,
                "Poses recorded, not identified",
                &[format!(
                    "{} holds Level-2 poses but no identify.json: Level 2 stopped or failed (see the notes); identify what was recorded with ctcr identify --robot ROBOT.toml --poses {} --out {}",
                    level2.display(),
                    SessionLayout::new(&m.dir, m.info.plan.tubes.len()).level2_poses().display(),
                    level2.display()
                )],
            ),
        ));
    }
    sections.push(Section::new(
        "provenance",
        "Provenance",
        provenance_body(&m),
    ));
    let title = format!("Calibration session: {}", robot_name(&m.info));
    let subtitle = format!(
        "{} sensor · {} · folder {}",
        m.settings.sensor,
        bench_kind(&m.info).0,
        m.dir.display()
    );
    Ok(page(&title, &subtitle, &sections))
}

/// Writes [`session_report`] to `dir/report.html` and returns its path.
pub fn write_session_report(dir: &Path) -> Result<PathBuf, ReportError> {
    write_into(dir, &session_report(dir)?)
}

/// Reads the session and processes every recording on disk.
fn load(dir: &Path) -> Result<Model, ReportError> {
    let info = read_info(dir).map_err(|e| ReportError::Invalid {
        path: dir.join("session.toml"),
        detail: e.to_string(),
    })?;
    let settings = info.settings();
    let (mut errors, mut warnings, mut notes) = (Vec::new(), Vec::new(), Vec::new());
    let result = match read_result(dir) {
        Ok(r) => Some(r),
        Err(e) => {
            warnings.push(format!(
                "result.json is missing or unreadable ({e}); the summary is reprocessed from the raw data"
            ));
            match reprocess(dir) {
                Ok(r) => Some(r),
                Err(e) => {
                    errors.push(format!("the session cannot be reprocessed: {e}"));
                    None
                }
            }
        }
    };
    let n = info.plan.tubes.len();
    let layout = SessionLayout::new(dir, n);
    let mut tubes = Vec::new();
    for tp in &info.plan.tubes {
        let tube = tp.tube;
        let mut rounds = Vec::new();
        for k in layout.rounds_on_disk(tube) {
            let recs: Vec<RecView> = layout
                .round(tube, k)
                .into_iter()
                .zip(approaches(k, n))
                .map(|(rd, &approach)| rec_view(&rd, approach, &settings))
                .collect();
            let home = round_home(tube, k, &recs);
            rounds.push(RoundView {
                round: k,
                recordings: recs,
                home,
            });
        }
        tubes.push(TubeView { tube, rounds });
    }
    let mut m = Model {
        dir: dir.to_path_buf(),
        info,
        settings,
        result,
        tubes,
        errors: Vec::new(),
        warnings: Vec::new(),
        notes: Vec::new(),
    };
    collect_messages(&m, &mut errors, &mut warnings, &mut notes);
    m.errors = errors;
    m.warnings = warnings;
    m.notes = notes;
    Ok(m)
}

/// Reads and processes one recording folder.
fn rec_view(rd: &RecordingDir, approach: Approach, settings: &Settings) -> RecView {
    let processed = if rd.has_streams() {
        recording::process_dir(&rd.path, settings)
    } else {
        Err("its joint.csv and signal.csv are missing".into())
    };
    RecView {
        name: rd.name.clone(),
        approach,
        complete: rd.is_complete(),
        processed,
    }
}

/// The round's home as the workflow combines it, when every recording is
/// complete and calibrated.
fn round_home(tube: usize, round: usize, recs: &[RecView]) -> Option<TubeResult> {
    let mut results = Vec::new();
    for r in recs {
        if !r.complete {
            return None;
        }
        let p = r.processed.as_ref().ok()?;
        let c = p.calibration()?;
        results.push(RecordingResult::from_calibration(
            &r.name,
            c,
            [p.signal.series.len(), p.joint.series.len()],
        ));
    }
    (!results.is_empty()).then(|| combine(tube, round, &results, Vec::new()))
}

/// "tube 2, round 3, others from above".
fn rec_label(tube: usize, round: usize, r: &RecView) -> String {
    let side = match r.approach {
        Approach::Preliminary => "",
        Approach::FromBelow => ", others from below",
        Approach::FromAbove => ", others from above",
    };
    format!("tube {tube}, round {round}{side}")
}

/// The errors, warnings and notes shown at the top.
fn collect_messages(
    m: &Model,
    errors: &mut Vec<String>,
    warnings: &mut Vec<String>,
    notes: &mut Vec<String>,
) {
    if let Some(r) = &m.result {
        if let Some(e) = &r.error {
            errors.push(format!("the session ended early: {e}"));
        }
        if !r.complete && r.error.is_none() {
            warnings.push(
                "the session is not complete: its rounds did not settle or its final recordings were not written"
                    .into(),
            );
        }
        notes.extend(r.notes.iter().cloned());
    }
    notes.extend(m.info.plan.notes.iter().map(|n| format!("plan: {n}")));
    for t in &m.tubes {
        for round in &t.rounds {
            for r in &round.recordings {
                let what = rec_label(t.tube, round.round, r);
                if !r.complete {
                    warnings.push(format!(
                        "{what}: cut before its recording ended (no {COMPLETE_MARKER}); it gives no home"
                    ));
                }
                match &r.processed {
                    Err(e) => errors.push(format!("{what}: cannot be read: {e}")),
                    Ok(p) => {
                        if let Outcome::Failed(f) = &p.outcome {
                            errors.push(format!("{what}: S-8..S-10 failed: {}", f.error));
                        }
                        warnings.extend(p.warnings().iter().map(|w| format!("{what}: {w}")));
                    }
                }
            }
        }
        if let (Some(res), Some(mine)) = (tube_result(m, t.tube), latest_home(t)) {
            if res.round == mine.round {
                let d = res.alpha_c_deg - mine.alpha_c_deg;
                if d.abs() > REPROCESS_TOLERANCE_DEG || d.is_nan() {
                    warnings.push(format!(
                        "tube {}: result.json gives α_c = {:+.6}°, processing its recordings again gives {:+.6}° (recorded by another ctcr version, or files changed since)",
                        t.tube, res.alpha_c_deg, mine.alpha_c_deg
                    ));
                }
            }
        }
    }
}

/// The tube's entry in `result.json`.
fn tube_result(m: &Model, tube: usize) -> Option<&TubeResult> {
    m.result.as_ref()?.tubes.iter().find(|t| t.tube == tube)
}

/// The last round of the tube that gives a home.
fn latest_home(t: &TubeView) -> Option<&TubeResult> {
    t.rounds.iter().rev().find_map(|r| r.home.as_ref())
}

/// The robot's name from its file text.
fn robot_name(info: &SessionInfo) -> String {
    info.robot_toml
        .parse::<toml::Table>()
        .ok()
        .and_then(|t| t.get("name").and_then(|n| n.as_str()).map(str::to_string))
        .unwrap_or_else(|| "unnamed robot".into())
}

/// The driver named in a `[table]` of the bench file, if any.
fn driver(bench: &toml::Table, table: &str) -> Option<String> {
    bench
        .get(table)?
        .get("driver")?
        .as_str()
        .map(str::to_string)
}

/// What bench recorded the session: (simulated | emulated | real, detail).
/// Emulated: real drivers against the protocol emulators, whose operator
/// is the emulator's fixture channel.
fn bench_kind(info: &SessionInfo) -> (&'static str, String) {
    let seed = info
        .simulation
        .as_ref()
        .map(|s| format!(" (seed {})", s.seed))
        .unwrap_or_default();
    let Some(text) = &info.bench_toml else {
        return (
            "simulated bench",
            format!("the default simulated paper bench, no bench file{seed}"),
        );
    };
    let bench = match text.parse::<toml::Table>() {
        Ok(t) => t,
        Err(e) => {
            return (
                "unknown bench",
                format!("its bench text does not parse: {}", e.message()),
            )
        }
    };
    let act = driver(&bench, "actuators").unwrap_or_else(|| "sim".into());
    let sen = driver(&bench, "sensor").unwrap_or_else(|| "sim".into());
    let op = driver(&bench, "operator");
    if op.as_deref() == Some("emulator") {
        (
            "emulated bench",
            format!(
                "real drivers ({act} actuators, {sen} sensor) against the protocol emulators{seed}"
            ),
        )
    } else if act == "sim" && sen == "sim" {
        (
            "simulated bench",
            format!("simulated from its bench file{seed}"),
        )
    } else {
        (
            "real bench",
            format!(
                "{act} actuators, {sen} sensor, operator {}",
                op.as_deref().unwrap_or("terminal")
            ),
        )
    }
}

/// Start and end (s) of the session: the earliest start and latest end in
/// the recordings' `complete.json`, else their joint streams.
fn time_span(m: &Model) -> Option<(f64, f64)> {
    let layout = SessionLayout::new(&m.dir, m.info.plan.tubes.len());
    let mut span: Option<(f64, f64)> = None;
    let mut widen = |a: f64, b: f64| {
        if a.is_finite() && b.is_finite() {
            span = Some(match span {
                None => (a, b),
                Some((x, y)) => (x.min(a), y.max(b)),
            });
        }
    };
    for t in &m.tubes {
        for round in &t.rounds {
            for (r, rd) in round
                .recordings
                .iter()
                .zip(layout.round(t.tube, round.round))
            {
                let marker = std::fs::read_to_string(rd.path.join(COMPLETE_MARKER))
                    .ok()
                    .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok());
                let stamps = marker.and_then(|v| {
                    Some((v.get("started_s")?.as_f64()?, v.get("ended_s")?.as_f64()?))
                });
                if let Some((a, b)) = stamps {
                    widen(a, b);
                } else if let Some((a, b)) = r.processed.as_ref().ok().and_then(|p| p.time_span_s())
                {
                    widen(a, b);
                }
            }
        }
    }
    span
}

/// The summary: what, when, status, the homes, and the messages.
fn summary(m: &Model) -> Html {
    let mut out = Html::default();
    out.push(callout(Level::Error, "Errors", &m.errors));
    out.push(callout(Level::Warning, "Warnings", &m.warnings));
    out.push(callout(Level::Note, "Notes", &m.notes));
    let mut k = Table::keys();
    k.kv(
        "robot",
        format!(
            "{} ({} tubes)",
            robot_name(&m.info),
            m.info.plan.tubes.len()
        ),
    );
    let mut sensor = format!(
        "{}; signal delay applied {} s",
        m.settings.sensor, m.info.signal_delay_s
    );
    if m.settings.sensor == ctcr_calib::SensorKind::Hall {
        let [od, id, h] = m.info.magnet_mm;
        sensor.push_str(&format!(
            "; ring magnet OD {od} mm, ID {id} mm, height {h} mm"
        ));
    }
    k.kv("sensor", sensor);
    let (kind, detail) = bench_kind(&m.info);
    k.kv("bench", format!("{kind}: {detail}"));
    if let Some(c) = &m.info.command_line {
        k.kv("command line", c.clone());
    }
    k.kv(
        "ctcr version",
        format!(
            "{} recorded the session; {} wrote this report",
            m.info.software_version,
            env!("CARGO_PKG_VERSION")
        ),
    );
    match time_span(m) {
        Some((a, b)) => {
            let start = doc::utc(a).unwrap_or_else(|| format!("t = {a:.3} s on the bench clock"));
            k.kv("started", start);
            k.kv(
                "duration",
                format!(
                    "{} (first recording's start to last one's end)",
                    doc::duration(b - a)
                ),
            );
        }
        None => {
            k.kv("started", "unknown: no recording holds time stamps");
        }
    }
    let status = match &m.result {
        Some(r) if r.complete => Html::raw(format!(
            "<span class=\"status-ok\">complete: {} round{}, every tube settled</span>",
            r.rounds,
            if r.rounds == 1 { "" } else { "s" }
        )),
        Some(r) => Html::raw(format!(
            "<span class=\"status-bad\">incomplete after {} round{}{}</span>",
            r.rounds,
            if r.rounds == 1 { "" } else { "s" },
            r.error
                .as_ref()
                .map(|e| format!(": {}", doc::escape(e)))
                .unwrap_or_default()
        )),
        None => Html::raw("<span class=\"status-bad\">no result</span>"),
    };
    k.kv("status", status);
    out.push(k.html());
    out.push(Html::raw("<h3>Homes</h3>"));
    out.push(homes_table(m));
    out
}

/// α_c per tube from `result.json` (truth and error in simulation).
fn homes_table(m: &Model) -> Html {
    let sim = m.info.simulation.is_some();
    let mut head = vec![
        "tube",
        "α_c (deg)",
        "std err (deg)",
        "round",
        "cut round",
        "recordings",
    ];
    if sim {
        head.extend(["true home (deg)", "error (deg)"]);
    }
    let mut t = Table::new(&head);
    let Some(r) = &m.result else {
        return Html::para("No result: see the errors above.");
    };
    if r.tubes.is_empty() {
        return Html::para("No tube has a complete calibration.");
    }
    for tr in &r.tubes {
        let mut row = vec![
            Html::raw(format!("<a href=\"#tube{0}\">{0}</a>", tr.tube)),
            signed(tr.alpha_c_deg, 5),
            num(tr.alpha_c_std_err_deg, 5),
            Html::text(tr.round.to_string()),
            Html::text(
                tr.cut_round
                    .map(|k| k.to_string())
                    .unwrap_or_else(|| "–".into()),
            ),
            Html::text(
                tr.recordings
                    .iter()
                    .map(|r| {
                        if r.folder.is_empty() {
                            format!("tube{}/", tr.tube)
                        } else {
                            format!("tube{}/{}/", tr.tube, r.folder)
                        }
                    })
                    .collect::<Vec<_>>()
                    .join(", "),
            ),
        ];
        if sim {
            row.push(doc::opt(tr.true_home_deg, |v| signed(v, 5)));
            row.push(doc::opt(tr.error_deg, |v| signed(v, 5)));
        }
        t.row(row);
    }
    t.html()
}

/// Sensor placement, per-tube pose and sweep, and the planner's notes.
fn plan(m: &Model) -> Html {
    let p = &m.info.plan;
    let mut out = Html::default();
    let mut k = Table::keys();
    k.kv("sensor", p.sensor.to_string());
    k.kv(
        "sensor placement",
        if p.common_sensor_pose {
            "one sensor pose serves every tube"
        } else {
            "the sensor is re-placed before each tube (S-1..S-3)"
        },
    );
    k.kv("S-5 retract, β (mm)", fmt_list(&p.retract_beta_mm, 3));
    out.push(k.html());
    let mut t = Table::new(&[
        "tube",
        "S-6 β (mm)",
        "S-7 sweep α (deg)",
        "sensor at (mm)",
        "tip at home (mm)",
        "tip path radius (mm)",
        "gap at home (mm)",
        "stability σ_min",
    ]);
    for tp in &p.tubes {
        t.row(vec![
            Html::text(tp.tube.to_string()),
            Html::text(fmt_list(&tp.beta_mm, 3)),
            Html::text(format!(
                "{:+.1} → {:+.1}",
                tp.alpha_start_deg, tp.alpha_end_deg
            )),
            Html::text(fmt_list(&tp.sensor_pose.position_mm, 2)),
            Html::text(fmt_list(&tp.tip_home_mm, 2)),
            num(tp.tip_radius_mm, 1),
            num(tp.gap_mm, 2),
            num(tp.min_singular_value, 3),
        ]);
    }
    out.push(t.html());
    out.push(Html::para(
        "σ_min is the smallest singular value of the model's shooting Jacobian over the sweep: near 0 the robot is close to snapping, 1 is far from it.",
    ));
    out.push(callout(Level::Note, "Why (the planner's notes)", &p.notes));
    out
}

/// "[-337.000, -337.000, -170.000]".
fn fmt_list(v: &[f64], decimals: usize) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:.decimals$}")).collect();
    format!("[{}]", items.join(", "))
}

/// One tube: every round and recording.
fn tube_body(m: &Model, t: &TubeView) -> Html {
    let mut out = Html::default();
    if t.rounds.is_empty() {
        out.push(Html::para("Nothing was recorded for this tube."));
        return out;
    }
    let n = m.info.plan.tubes.len();
    let layout = SessionLayout::new(&m.dir, n);
    if n > 1 && layout.final_complete(t.tube) {
        if let Some(res) = tube_result(m, t.tube) {
            out.push(Html::para(format!(
                "The final recordings tube{0}/ and tube{0}/from-above/ copy round {1}'s (the provenance table shows the same SHA-256).",
                t.tube, res.round
            )));
        }
    }
    for round in &t.rounds {
        out.push(Html::raw(format!(
            "<h3 id=\"tube{}-round{}\">Round {}</h3>",
            t.tube, round.round, round.round
        )));
        match &round.home {
            Some(h) => out.push(Html::para(format!(
                "Round {} home: α_c = {:+.5}° ± {:.5}° (mean of its {} recording{}).",
                round.round,
                h.alpha_c_deg,
                h.alpha_c_std_err_deg,
                h.recordings.len(),
                if h.recordings.len() == 1 { "" } else { "s" }
            ))),
            None => out.push(Html::para(format!(
                "Round {} gives no home: a recording was cut or did not calibrate.",
                round.round
            ))),
        }
        for r in &round.recordings {
            let folder = if r.name.is_empty() {
                format!("tube{}/", t.tube)
            } else {
                format!("tube{}/{}/", t.tube, r.name)
            };
            let what = rec_label(t.tube, round.round, r);
            out.push(Html::raw(format!(
                "<h4>{} <code>{}</code></h4>",
                doc::escape(&what),
                doc::escape(&folder)
            )));
            if !r.complete {
                out.push(callout(
                    Level::Warning,
                    "Cut recording",
                    &[format!(
                        "no {COMPLETE_MARKER}: the S-7 motion was not recorded whole, so this recording gives no home"
                    )],
                ));
            }
            match &r.processed {
                Ok(p) => out.push(recording::body(p, &m.settings, &what)),
                Err(e) => out.push(callout(
                    Level::Error,
                    "Unreadable recording",
                    std::slice::from_ref(e),
                )),
            }
        }
    }
    out
}

/// Home per round with error bars, and the changes between rounds.
fn convergence(m: &Model) -> Html {
    let mut out = Html::default();
    let truth = |tube: usize| {
        m.info
            .simulation
            .as_ref()
            .and_then(|s| s.true_home_deg.get(tube.wrapping_sub(1)).copied())
    };
    let series: Vec<TubeRounds> = m
        .tubes
        .iter()
        .map(|t| TubeRounds {
            tube: t.tube,
            points: t
                .rounds
                .iter()
                .filter_map(|r| {
                    r.home
                        .as_ref()
                        .map(|h| (r.round, h.alpha_c_deg, h.alpha_c_std_err_deg))
                })
                .collect(),
            truth: truth(t.tube),
        })
        .collect();
    let caption = "Home α_c of each tube per round (whiskers: ± 1 standard error; dashed: the true home in simulation). Rounds after the first record with the other tubes at their homes, approached from below and from above.";
    out.push(
        match convergence_svg(&series, Path::new("the convergence figure")) {
            Ok(svg) => doc::figure(&svg, caption),
            Err(e) => doc::missing_figure(caption, &e.to_string()),
        },
    );
    let mut t = Table::new(&[
        "tube",
        "round",
        "α_c (deg)",
        "std err (deg)",
        "change since the previous round (deg)",
        "change (σ of the difference)",
    ]);
    for s in &series {
        let mut prev: Option<(f64, f64)> = None;
        for &(round, a, se) in &s.points {
            let (d, sig) = match prev {
                Some((pa, pse)) => {
                    let d = a - pa;
                    let sd = (se * se + pse * pse).sqrt();
                    (Some(d), (sd > 0.0).then(|| d.abs() / sd))
                }
                None => (None, None),
            };
            t.row(vec![
                Html::text(s.tube.to_string()),
                Html::text(round.to_string()),
                signed(a, 5),
                num(se, 5),
                doc::opt(d, |v| signed(v, 5)),
                doc::opt(sig, |v| num(v, 1)),
            ]);
            prev = Some((a, se));
        }
    }
    out.push(t.html());
    out
}

/// Every input file with size and SHA-256, then the bench and robot text.
fn provenance_body(m: &Model) -> Html {
    let mut out = Html::default();
    let files = provenance::files_under(&m.dir, MAX_FILES);
    out.push(Html::para(format!(
        "{} files in {} (the report itself not included).",
        files.len(),
        m.dir.display()
    )));
    out.push(provenance::table(&provenance::entries(&m.dir, &files)));
    out.push(Html::raw("<h3>Bench</h3>"));
    match &m.info.bench_toml {
        Some(text) => out.push(pre(text)),
        None => out.push(Html::para(
            "No bench file: the default simulated paper bench.",
        )),
    }
    out.push(Html::raw("<h3>Robot</h3>"));
    out.push(pre(&m.info.robot_toml));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bench text tells simulated, emulated and real benches apart.
    #[test]
    fn bench_text_names_simulated_emulated_and_real_benches() {
        let info = |bench: Option<&str>| SessionInfo {
            software_version: "0".into(),
            sensor: ctcr_calib::SensorKind::Inductive,
            signal_delay_s: 0.0,
            magnet_mm: ctcr_calib::RingMagnet::PAPER_MM,
            robot_toml: "name = \"<b>r</b>\"\n".into(),
            bench_toml: bench.map(str::to_string),
            command_line: None,
            plan: ctcr_workflow::Plan {
                sensor: ctcr_calib::SensorKind::Inductive,
                common_sensor_pose: true,
                retract_beta_mm: vec![],
                tubes: vec![],
                notes: vec![],
            },
            simulation: None,
        };
        assert_eq!(bench_kind(&info(None)).0, "simulated bench");
        assert_eq!(bench_kind(&info(Some("seed = 3\n"))).0, "simulated bench");
        let emulated = "[actuators]\ndriver = \"galil\"\n[sensor]\ndriver = \"ndi-aurora\"\n[operator]\ndriver = \"emulator\"\naddress = \"127.0.0.1:1\"\n";
        assert_eq!(bench_kind(&info(Some(emulated))).0, "emulated bench");
        let real = "[actuators]\ndriver = \"galil\"\n[sensor]\ndriver = \"ndi-aurora\"\n";
        let (kind, detail) = bench_kind(&info(Some(real)));
        assert_eq!(kind, "real bench");
        assert!(
            detail.contains("galil") && detail.contains("terminal"),
            "{detail}"
        );
        assert_eq!(bench_kind(&info(Some("[[["))).0, "unknown bench");
        assert_eq!(robot_name(&info(None)), "<b>r</b>");
    }

    /// A folder without session.toml is refused with the path.
    #[test]
    fn a_folder_without_session_toml_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let e = session_report(d.path()).unwrap_err();
        assert!(e.to_string().contains("session.toml"), "{e}");
    }
}
