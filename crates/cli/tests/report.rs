//! `ctcr report DIR`: a session, a reproducibility study, a sensitivity
//! study and a single recording each give one self-contained HTML file
//! (sections present, one inline SVG per figure, nothing referenced outside
//! the file, text from files escaped), checked again in a real headless
//! browser (Debian's Chromium): its DOM holds the sections and figures and
//! its screenshot is not blank. Every child process is bounded in time.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

/// What a bounded child process left behind.
struct Ran {
    success: bool,
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

/// Runs `cmd` with its output in files under `scratch`, killed after
/// `limit` (a failure of the test, with what it printed).
fn run_bounded(cmd: &mut Command, scratch: &Path, limit: Duration) -> Ran {
    let id = format!(
        "{}-{}",
        std::process::id(),
        SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    );
    let out_path = scratch.join(format!("stdout-{id}"));
    let err_path = scratch.join(format!("stderr-{id}"));
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"));
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "{cmd:?} did not finish within {limit:?}; stderr: {}",
                std::fs::read_to_string(&err_path).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    Ran {
        success: status.success(),
        code: status.code(),
        stdout: String::from_utf8_lossy(&std::fs::read(&out_path).unwrap()).into_owned(),
        stderr: String::from_utf8_lossy(&std::fs::read(&err_path).unwrap()).into_owned(),
    }
}

static SEQ: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// `ctcr ARGS`, bounded, asserted to succeed.
fn ctcr(args: &[&str], scratch: &Path, limit: Duration) -> Ran {
    let r = run_bounded(
        Command::new(env!("CARGO_BIN_EXE_ctcr")).args(args),
        scratch,
        limit,
    );
    assert!(r.success, "ctcr {args:?} failed: {}", r.stderr);
    r
}

/// The contract of every report file: one HTML document that references
/// nothing outside itself (no URL, no `src=`, no stylesheet link, no
/// script), with one inline SVG per drawn figure and `sections` present.
/// Returns the number of figures.
fn assert_self_contained(html: &str, sections: &[&str]) -> usize {
    assert!(html.starts_with("<!DOCTYPE html>"));
    for banned in [
        "http://", "https://", "src=", "<link", "<script", "url(", "@import",
    ] {
        assert!(!html.contains(banned), "the report contains '{banned}'");
    }
    for s in sections {
        assert!(
            html.contains(&format!("<section id=\"{s}\">")),
            "section {s} missing"
        );
    }
    let figures = html.matches("<figure>").count();
    assert_eq!(
        html.matches("<svg").count(),
        figures,
        "one inline SVG per drawn figure"
    );
    assert_eq!(html.matches("</svg>").count(), figures);
    figures
}

/// Chromium on PATH, by Debian's name or the older one.
fn browser() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    for dir in std::env::split_paths(&path) {
        for name in ["chromium", "chromium-browser"] {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Opens `report` in headless Chromium: the DOM it built must hold the
/// sections and `figures` SVG elements, and a 1200 × 3000 screenshot must
/// show a page, not a blank one. Skipped, with the reason printed, where no
/// browser is installed (`.ci/run` installs Debian's `chromium`).
fn check_in_browser(report: &Path, sections: &[&str], figures: usize, scratch: &Path) {
    let Some(chromium) = browser() else {
        eprintln!(
            "SKIPPED browser check of {}: neither chromium nor chromium-browser is on PATH (apt-get install chromium)",
            report.display()
        );
        return;
    };
    let url = format!("file://{}", report.canonicalize().unwrap().display());
    // Each run its own profile: parallel tests must not share a profile lock.
    let profile = tempfile::tempdir_in(scratch).unwrap();
    let common = [
        "--headless".to_string(),
        "--no-sandbox".to_string(),
        "--disable-gpu".to_string(),
        "--hide-scrollbars".to_string(),
        "--no-first-run".to_string(),
        format!("--user-data-dir={}", profile.path().display()),
    ];
    let dom = run_bounded(
        Command::new(&chromium)
            .args(&common)
            .arg("--dump-dom")
            .arg(&url),
        scratch,
        Duration::from_secs(120),
    );
    assert!(dom.success, "chromium --dump-dom failed: {}", dom.stderr);
    for s in sections {
        assert!(
            dom.stdout.contains(&format!("<section id=\"{s}\">")),
            "the browser's DOM lacks section {s}"
        );
    }
    assert_eq!(
        dom.stdout.matches("<svg").count(),
        figures,
        "the browser's DOM holds one SVG per figure"
    );
    assert!(
        dom.stdout.contains("<table"),
        "the browser's DOM holds tables"
    );
    let shot = scratch.join(format!(
        "shot-{}.png",
        report
            .parent()
            .unwrap()
            .file_name()
            .unwrap()
            .to_string_lossy()
    ));
    let r = run_bounded(
        Command::new(&chromium)
            .args(&common)
            .arg(format!("--screenshot={}", shot.display()))
            .arg("--window-size=1200,3000")
            .arg(&url),
        scratch,
        Duration::from_secs(120),
    );
    assert!(r.success, "chromium --screenshot failed: {}", r.stderr);
    let png = std::fs::read(&shot).unwrap();
    let img = resvg::tiny_skia::Pixmap::decode_png(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1200, 3000));
    // A page of text, tables and figures: a few percent of its pixels are
    // not background, in many colours (a blank or failed render has one).
    let px = img.pixels();
    let inked = px
        .iter()
        .filter(|p| p.red() < 200 || p.green() < 200 || p.blue() < 200)
        .count();
    let mut colours: Vec<u32> = px
        .iter()
        .map(|p| u32::from_be_bytes([p.red(), p.green(), p.blue(), 0]))
        .collect();
    colours.sort_unstable();
    colours.dedup();
    assert!(
        inked * 100 > px.len() && colours.len() > 50,
        "the screenshot {} looks blank: {inked} of {} pixels inked, {} colours",
        shot.display(),
        px.len(),
        colours.len()
    );
}

/// Session: `ctcr run` then `ctcr report` writes report.html with the
/// summary, plan, a section per tube, convergence and provenance; two
/// figures per recording plus convergence; every input file listed with
/// its SHA-256; a robot name with markup in it is escaped; a recording
/// folder inside the session gets its own report; and Chromium renders it.
#[test]
fn session_report_holds_every_section_and_renders_in_a_browser() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("session");
    let d = dir.to_str().unwrap();
    ctcr(
        &["--quiet", "run", "--out", d],
        tmp.path(),
        Duration::from_secs(300),
    );
    // Text from files must be escaped: give the robot a name with markup.
    let info = std::fs::read_to_string(dir.join("session.toml")).unwrap();
    assert!(info.contains("name = \"paper-3tube\""));
    std::fs::write(
        dir.join("session.toml"),
        info.replace(
            "name = \"paper-3tube\"",
            "name = \"<script>alert(1)</script> & co\"",
        ),
    )
    .unwrap();
    let r = ctcr(&["report", d], tmp.path(), Duration::from_secs(120));
    assert!(r.stdout.contains("session report"), "{}", r.stdout);
    let report = dir.join("report.html");
    let html = std::fs::read_to_string(&report).unwrap();
    let sections = [
        "summary",
        "plan",
        "tube1",
        "tube2",
        "tube3",
        "convergence",
        "provenance",
    ];
    let figures = assert_self_contained(&html, &sections);
    // Three tubes: round 1 one recording, rounds 2 and 3 two each, two
    // figures per recording, plus the convergence figure.
    let recordings = 3 * (1 + 2 + 2);
    assert_eq!(figures, 2 * recordings + 1);
    assert!(html.contains("&lt;script&gt;alert(1)&lt;/script&gt; &amp; co"));
    assert!(html.contains("simulated bench"));
    assert!(html.contains("complete: 3 rounds"));
    for t in 1..=3 {
        assert!(html.contains(&format!("id=\"tube{t}-round3\"")));
    }
    // Provenance: every file of the session, each with a 64-digit digest.
    let mut files = Vec::new();
    let mut stack = vec![dir.clone()];
    while let Some(p) = stack.pop() {
        for e in std::fs::read_dir(&p).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().unwrap() != "report.html" {
                files.push(p.strip_prefix(&dir).unwrap().display().to_string());
            }
        }
    }
    assert!(files.len() > 40);
    for f in &files {
        assert!(html.contains(&format!("<td>{f}</td>")), "{f} not listed");
    }
    let digests = html.matches("<span class=\"hash\">").count();
    assert_eq!(digests, files.len());
    check_in_browser(&report, &sections, figures, tmp.path());

    // One recording of the session, its sensor from session.toml.
    let rec = dir.join("tube2").join("round2").join("from-above");
    let r = ctcr(
        &["report", rec.to_str().unwrap()],
        tmp.path(),
        Duration::from_secs(60),
    );
    assert!(r.stdout.contains("recording report"), "{}", r.stdout);
    let html = std::fs::read_to_string(rec.join("report.html")).unwrap();
    let n = assert_self_contained(&html, &["summary", "recording", "provenance"]);
    assert_eq!(n, 2);
    assert!(html.contains("calibrated: α_c ="));

    // A cut recording with a garbled signal: the report is still written,
    // says so at the top, and draws what it can.
    let cut = dir.join("tube3").join("round3").join("from-above");
    std::fs::remove_file(cut.join("complete.json")).unwrap();
    std::fs::write(cut.join("signal.csv"), "time_s,value\n1,\u{0}garbage\n").unwrap();
    ctcr(&["report", d], tmp.path(), Duration::from_secs(120));
    let html = std::fs::read_to_string(&report).unwrap();
    assert_self_contained(&html, &sections);
    assert!(html.contains("Cut recording"));
    assert!(html.contains("<div class=\"callout error\""));
    assert!(html.contains("tube 3, round 3, others from above: cannot be read"));
}

/// Studies: `ctcr repro` and `ctcr sensitivity` folders give reports with
/// Figs. 8 and 9 and the σ/CI table, Fig. 3 and the S1/S_T tables, each
/// rendered in the browser.
#[test]
fn study_reports_hold_their_figures_and_tables_and_render_in_a_browser() {
    let tmp = tempfile::tempdir().unwrap();
    let repro = tmp.path().join("repro");
    ctcr(
        &[
            "--quiet",
            "repro",
            "--runs",
            "2",
            "--sensors",
            "inductive",
            "--out",
            repro.to_str().unwrap(),
        ],
        tmp.path(),
        Duration::from_secs(300),
    );
    let r = ctcr(
        &["report", repro.to_str().unwrap()],
        tmp.path(),
        Duration::from_secs(60),
    );
    assert!(r.stdout.contains("reproducibility study report"));
    let html = std::fs::read_to_string(repro.join("report.html")).unwrap();
    let sections = ["summary", "figures", "table", "provenance"];
    assert_eq!(assert_self_contained(&html, &sections), 2);
    assert!(html.contains("Fig. 8") && html.contains("Fig. 9"));
    assert!(html.contains("CI of σ (deg)") && html.contains("F-test p-values, tube 1"));
    check_in_browser(&repro.join("report.html"), &sections, 2, tmp.path());

    let sens = tmp.path().join("sens");
    let mut study = vec!["--quiet"];
    study.extend(common::SMALL_SENSITIVITY);
    study.extend(["--out", sens.to_str().unwrap()]);
    ctcr(&study, tmp.path(), Duration::from_secs(300));
    ctcr(
        &["report", sens.to_str().unwrap()],
        tmp.path(),
        Duration::from_secs(60),
    );
    let html = std::fs::read_to_string(sens.join("report.html")).unwrap();
    let sections = [
        "summary",
        "figure",
        "indices-position",
        "indices-orientation",
        "configurations",
        "provenance",
    ];
    assert_eq!(assert_self_contained(&html, &sections), 1);
    assert!(html.contains("S1 (first order) ± confidence half-width"));
    assert!(html.contains("S_T (total effect) ± confidence half-width"));
    check_in_browser(&sens.join("report.html"), &sections, 1, tmp.path());
}

/// A folder of no known kind, and a lone recording without its sensor, are
/// refused with one `error:` line and exit status 2; nothing is written.
#[test]
fn unknown_folders_and_unnamed_sensors_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let r = run_bounded(
        Command::new(env!("CARGO_BIN_EXE_ctcr")).args(["report", empty.to_str().unwrap()]),
        tmp.path(),
        Duration::from_secs(30),
    );
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.starts_with("error: ") && r.stderr.contains("session.toml"));
    assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
    assert!(!empty.join("report.html").exists());
    let rec = tmp.path().join("rec");
    std::fs::create_dir(&rec).unwrap();
    std::fs::write(rec.join("joint.csv"), "time_s,alpha_deg\n").unwrap();
    std::fs::write(rec.join("signal.csv"), "time_s,value\n").unwrap();
    let r = run_bounded(
        Command::new(env!("CARGO_BIN_EXE_ctcr")).args(["report", rec.to_str().unwrap()]),
        tmp.path(),
        Duration::from_secs(30),
    );
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("--sensor"), "{}", r.stderr);
}

/// A study or identification file that does not parse is refused with one
/// `error:` line (exit 2) naming the file and the command that writes it;
/// the library's part of the message names no command.
#[test]
fn unparsable_study_files_name_the_command_that_writes_them() {
    let tmp = tempfile::tempdir().unwrap();
    for (file, writer) in [
        ("repro.json", "ctcr repro"),
        ("sensitivity.json", "ctcr sensitivity"),
        ("identify.json", "ctcr identify or ctcr run --level2"),
    ] {
        let dir = tmp.path().join(file);
        std::fs::create_dir(&dir).unwrap();
        std::fs::write(dir.join(file), "{\"runs\": \"x\"}").unwrap();
        let r = run_bounded(
            Command::new(env!("CARGO_BIN_EXE_ctcr")).args(["report", dir.to_str().unwrap()]),
            tmp.path(),
            Duration::from_secs(30),
        );
        assert_eq!(r.code, Some(2), "{file}: {}", r.stderr);
        assert_eq!(r.stderr.lines().count(), 1, "{file}: {}", r.stderr);
        let (library, hint) = r.stderr.trim_end().split_once("; ").unwrap();
        assert!(library.contains(file), "{file}: {library}");
        // The library's part names no command (the temporary path may
        // hold "ctcr", so look for the commands themselves).
        for command in [
            "ctcr repro",
            "ctcr sensitivity",
            "ctcr identify",
            "ctcr run",
        ] {
            assert!(!library.contains(command), "{file}: {library}");
        }
        assert_eq!(hint, format!("{writer} writes it"), "{file}");
    }
}
