//! End to end through the real drivers and protocols: `ctcr emulate`
//! serves the simulated world over Galil TCP, an Aurora pty or a
//! serial-lines pty (loopback and ptys only, ports chosen free), and
//! `ctcr run --bench` calibrates through them. Every child process is
//! bounded in time and killed on the way out.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{read_json, sole_error_line};

const CTCR: &str = env!("CARGO_BIN_EXE_ctcr");

/// One emulated bench at a time: each runs in real time, and a machine
/// busy with two would add its own scheduling delays to the streams.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The emulated bench of one sensor: fast enough for CI (one round, the
/// paper's procedure; quick moves), ports chosen by the emulator.
///
/// Moves between poses are quick: positioning at 360°/s, translation at
/// 400 mm/s, accelerations five to twenty times the reference bench's
/// (200°/s², 100 mm/s²), in the controller's settings and in the world the
/// emulators and the simulated bench move. At the reference ones a move to
/// a pose takes seconds: the EM session took 93 s, 67 s at these, and this
/// file 185 s, 126 s at these. The sweeps keep their speeds (they set the
/// sensors' sample spacing).
fn template(sensor: &str, seed: u64) -> String {
    template_with(sensor, seed, "")
}

/// [`template`] with extra top-level keys.
fn template_with(sensor: &str, seed: u64, top: &str) -> String {
    let (sensor_table, speed) = match sensor {
        "em" => (
            "[sensor]\ndriver = \"ndi-aurora\"\nport = \"/dev/ttyUSB0\"\ntool = \"TIPCOIL1\"\nreference = \"REFTOOL1\"\nreference_to_base = { rotation = [[0, -1, 0], [1, 0, 0], [0, 0, 1]], translation_mm = [5, -30, 2] }\n".to_string(),
            30,
        ),
        kind => (
            format!("[sensor]\ndriver = \"serial-lines\"\nport = \"/dev/ttyACM0\"\nkind = \"{kind}\"\n"),
            60,
        ),
    };
    format!(
        "seed = {seed}\n{}{top}\n[actuators]\ndriver = \"galil\"\naddress = \"127.0.0.1:0\"\n{}\n{sensor_table}\n[operator]\ndriver = \"emulator\"\naddress = \"127.0.0.1:0\"\n\n{}",
        world_motion(),
        controller_motion(),
        workflow(speed)
    )
}

/// Accelerations of the emulated benches' moves (deg/s², mm/s²): the
/// world's and the controller's settings are one number each.
const ROTATION_ACCEL_DEG_S2: u32 = 1000;
const TRANSLATION_ACCEL_MM_S2: u32 = 2000;

/// The world's translation speed and accelerations (top-level keys of the
/// emulators' template and of the simulated bench compared with them).
fn world_motion() -> String {
    format!("translation_speed_mm_s = 400\nrotation_accel_deg_s2 = {ROTATION_ACCEL_DEG_S2}\ntranslation_accel_mm_s2 = {TRANSLATION_ACCEL_MM_S2}\n")
}

/// The same accelerations as the Galil driver's `[actuators]` keys.
fn controller_motion() -> String {
    format!("accel_deg_s2 = {ROTATION_ACCEL_DEG_S2}\ntranslation_accel_mm_s2 = {TRANSLATION_ACCEL_MM_S2}\n")
}

fn workflow(speed: u32) -> String {
    format!(
        "[workflow]\nrotation_speed_deg_s = {speed}\npositioning_speed_deg_s = 360\nmax_rounds = 1\nrest_s = 0.3\n"
    )
}

/// A child killed when dropped.
struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `ctcr args…` to completion within `limit` (killed past it).
fn ctcr(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(CTCR)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("ctcr {args:?} took longer than {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

/// The CLI's strict failure contract ([`common::sole_error_line`]: exit
/// `code`, standard error one `error: …` line and nothing else) with that
/// line mentioning `needle` (any case).
fn sole_error_line_with(o: &Output, code: i32, needle: &str) {
    let line = sole_error_line(o, code);
    assert!(
        line.to_lowercase().contains(&needle.to_lowercase()),
        "'{needle}' in {line}"
    );
}

/// The arguments of `ctcr run --bench` on the emulators' bench file into
/// `out`, unattended.
fn run_args<'a>(em: &'a Emulation, out: &'a Path) -> [&'a str; 6] {
    [
        "run",
        "--bench",
        em.bench.to_str().unwrap(),
        "--yes",
        "--out",
        out.to_str().unwrap(),
    ]
}

/// `ctcr run --bench` on the emulators' bench file into `out`, unattended.
fn run_session(em: &Emulation, out: &Path, limit: Duration) -> Output {
    ctcr(&run_args(em, out), limit)
}

/// [`ctcr`] that must succeed.
fn ctcr_ok(args: &[&str], limit: Duration) -> Output {
    let o = ctcr(args, limit);
    assert!(
        o.status.success(),
        "ctcr {args:?}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

struct Emulation {
    _child: Guard,
    bench: PathBuf,
    truth: Vec<f64>,
    log: PathBuf,
}

/// Starts `ctcr emulate` and waits until it has written its bench file.
fn emulate(dir: &Path, devices: &[&str], template: &str, faults: &[&str]) -> Emulation {
    std::fs::create_dir_all(dir).unwrap();
    let tpl = dir.join("template.toml");
    std::fs::write(&tpl, template).unwrap();
    let (bench, truth, log) = (
        dir.join("bench.toml"),
        dir.join("truth.json"),
        dir.join("galil.log"),
    );
    let mut args: Vec<String> = devices.iter().map(|s| s.to_string()).collect();
    for (k, v) in [
        ("--bench", &tpl),
        ("--write-bench", &bench),
        ("--truth", &truth),
        ("--log", &log),
    ] {
        args.push(k.into());
        args.push(v.display().to_string());
    }
    args.extend(["--duration-s".into(), "300".into()]);
    args.extend(faults.iter().map(|s| s.to_string()));
    let child = Command::new(CTCR)
        .arg("emulate")
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let g = Guard(child);
    let start = Instant::now();
    while !bench.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the emulator did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let t = read_json(&truth);
    let truth = t["true_home_deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    Emulation {
        _child: g,
        bench,
        truth,
        log,
    }
}

/// An emulated bench in a temporary folder of its own: the emulator's
/// files in `emu/`, the run's session to be written to `out`. The
/// emulator is stopped before the folder is removed (fields drop in order).
struct EmulatedBench {
    em: Emulation,
    out: PathBuf,
    _tmp: tempfile::TempDir,
}

/// [`emulate`] on [`template`]`(sensor, seed)` in a fresh temporary folder.
fn emulated_bench(sensor: &str, seed: u64, devices: &[&str], faults: &[&str]) -> EmulatedBench {
    let tmp = tempfile::tempdir().unwrap();
    let em = emulate(
        &tmp.path().join("emu"),
        devices,
        &template(sensor, seed),
        faults,
    );
    EmulatedBench {
        em,
        out: tmp.path().join("session"),
        _tmp: tmp,
    }
}

fn result(dir: &Path) -> serde_json::Value {
    read_json(&dir.join("result.json"))
}

fn homes(r: &serde_json::Value) -> Vec<(f64, f64)> {
    r["tubes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["alpha_c_deg"].as_f64().unwrap(),
                t["alpha_c_std_err_deg"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// Every `PA` the controller received, in counts, per axis letter.
fn pa_targets(log: &Path) -> Vec<Vec<Option<i64>>> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .flat_map(|l| l.split(';'))
        .filter_map(|c| c.trim().strip_prefix("PA"))
        .map(|args| {
            args.trim()
                .split(',')
                .map(|v| v.trim().parse::<i64>().ok())
                .collect()
        })
        .collect()
}

/// The paper robot's ranges in counts: ±180° at 150 counts/deg; β of tube
/// k in [−L_k, 0] at 8960 counts/mm (axes A..F: α1 β1 α2 β2 α3 β3).
fn assert_within_joint_limits(log: &Path, alpha_limit_deg: f64) {
    let lengths_mm = [505.0, 342.0, 175.0];
    let targets = pa_targets(log);
    assert!(!targets.is_empty(), "the controller received moves");
    for t in &targets {
        for (axis, v) in t.iter().enumerate() {
            let Some(c) = v else { continue };
            let ok = if axis % 2 == 0 {
                (*c as f64 / 150.0).abs() <= alpha_limit_deg + 1e-9
            } else {
                let beta = *c as f64 / 8960.0;
                beta <= 1e-9 && beta >= -lengths_mm[axis / 2] - 1e-9
            };
            assert!(ok, "PA {t:?}: axis {} beyond the joint limits", axis);
        }
    }
}

/// How far the real-time emulators' sample instants may wander on a busy
/// 2-core host (s).
const EMULATOR_SCHEDULING_S: f64 = 1e-3;

/// The whole workflow through the emulators for one sensor, compared with
/// the simulated bench on the same settings and seed (same physics, same
/// true homes): every tube's home about as close to the truth as the
/// simulated bench's (its one-round bias plus a quarter, plus 4 combined
/// standard errors).
fn end_to_end(sensor: &str, devices: &[&str], seed: u64, alpha_limit_deg: f64) {
    end_to_end_then(sensor, devices, seed, alpha_limit_deg, &[]);
}

/// [`end_to_end`] with `extra` flags for `ctcr run`; returns the temporary
/// folder and the session in it, for further checks.
fn end_to_end_then(
    sensor: &str,
    devices: &[&str],
    seed: u64,
    alpha_limit_deg: f64,
    extra: &[&str],
) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let top = format!("alpha_limit_deg = {alpha_limit_deg}\n");
    let em = emulate(
        &tmp.path().join("emu"),
        devices,
        &template_with(sensor, seed, &top),
        &[],
    );
    let out = tmp.path().join("session");
    let mut args = run_args(&em, &out).to_vec();
    args.extend_from_slice(extra);
    let o = ctcr(&args, Duration::from_secs(240));
    assert!(
        o.status.success(),
        "{sensor}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r = result(&out);
    assert_eq!(r["complete"], true);
    for t in 1..=3 {
        for f in [
            "joint.csv",
            "signal.csv",
            "complete.json",
            "round1/signal.csv",
        ] {
            assert!(out.join(format!("tube{t}/{f}")).is_file(), "tube{t}/{f}");
        }
    }
    // The simulated bench with the same world settings.
    let sim_bench = tmp.path().join("sim.toml");
    let speed = if sensor == "em" { 30 } else { 60 };
    std::fs::write(
        &sim_bench,
        format!(
            "seed = {seed}\nsensor = \"{sensor}\"\n{}{top}{}",
            world_motion(),
            workflow(speed)
        ),
    )
    .unwrap();
    let sim_out = tmp.path().join("sim");
    ctcr_ok(
        &[
            "run",
            "--bench",
            sim_bench.to_str().unwrap(),
            "--out",
            sim_out.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let sim = result(&sim_out);
    for (k, ((a, sa), (b, sb))) in homes(&r).into_iter().zip(homes(&sim)).enumerate() {
        let sd = (sa * sa + sb * sb).sqrt();
        // One round (the paper's procedure) keeps the tubes' coupling bias,
        // up to a few tenths of a degree for Hall (see the workflow README).
        // It is a misfit of the pass model, so where each pass's samples
        // fall moves it in proportion to its size: the controller's
        // integer-count targets and ramps and the polled encoder stream
        // place them differently from the simulated actuators, and from run
        // to run in real time. What the drivers and protocols must not do is
        // add error of their own: the emulated home is no farther from the
        // truth than the simulated bench's bias plus a quarter of it, plus
        // 4 combined standard errors, plus what a millisecond of the
        // emulators' own scheduling on this shared host (they, the drivers
        // and ctcr share two cores; real devices latch on their own clocks)
        // does to one pass at the sweep speed: the inductive tube 1 home
        // varies by ±0.008° from run to run against 0.001° of noise.
        let truth = em.truth[k];
        let bias = (b - truth).abs();
        let scheduling_deg = 0.5 * f64::from(speed) * EMULATOR_SCHEDULING_S;
        assert!(
            (a - truth).abs() <= 1.25 * bias + 4.0 * sd + scheduling_deg,
            "{sensor} tube {}: emulated {a:.5} ± {sa:.5} is farther from the truth {truth:.5} than the simulated bench's {b:.5} ± {sb:.5} allows",
            k + 1
        );
        assert!(
            (a - truth).abs() < 1.0,
            "{sensor} tube {}: {a:.4} vs true {truth:.4}",
            k + 1
        );
    }
    // Reprocessing the session reproduces its homes.
    let json = tmp.path().join("again.json");
    ctcr_ok(
        &[
            "calibrate",
            "--session",
            out.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let again = read_json(&json);
    assert_eq!(
        homes(&again),
        homes(&r),
        "reprocessed homes equal the run's"
    );
    assert_within_joint_limits(&em.log, alpha_limit_deg);
    (tmp, out)
}

#[test]
fn inductive_through_galil_and_serial_lines() {
    let _serial = one_at_a_time();
    // A tighter rotation limit than the planner's ±60° sweep: the sweeps
    // shrink, and no command beyond ±45° ever reaches the controller.
    end_to_end("inductive", &["galil", "serial-lines"], 3, 45.0);
}

#[test]
fn hall_through_galil_and_serial_lines() {
    let _serial = one_at_a_time();
    end_to_end("hall", &["galil", "serial-lines"], 4, 180.0);
}

/// The EM session also runs Level 2 through the real drivers: after the
/// homes, 4 designed poses driven through the Galil and the tip read
/// through the Aurora driver (mapped into the base frame by its
/// `reference_to_base`). The world's robot is the robot file, so the
/// recorded tips must agree with the model at the encoder readings (a
/// wrong frame, unit or home would put them millimetres off) and the
/// identified offsets stay near zero; the joint-limit check covers the
/// Level-2 moves too.
#[test]
fn em_through_galil_and_the_aurora() {
    let _serial = one_at_a_time();
    let level2 = ["--level2", "4", "--level2-params", "offsets"];
    let (_tmp, out) = end_to_end_then("em", &["galil", "aurora"], 5, 180.0, &level2);
    let poses = std::fs::read_to_string(out.join("level2/poses.csv")).unwrap();
    assert_eq!(poses.lines().count(), 1 + 4, "{poses}");
    let v = read_json(&out.join("level2/identify.json"));
    let before = v["tip_rms_before_mm"].as_f64().unwrap();
    assert!(
        before < 0.25,
        "recorded tips {before} mm RMS from the model"
    );
    for p in v["params"].as_array().unwrap() {
        let b = p["value"].as_f64().unwrap();
        assert!(b.abs() < 0.15, "{}: {b} mm", p["name"]);
    }
}

/// An injected fault ends the run cleanly: one `error:` line, exit 1,
/// motion stopped (`ST` after the last `BG`), the recording on disk and
/// the error in `result.json`.
fn fault(sensor: &str, devices: &[&str], faults: &[&str], expect: &str) {
    let bench = emulated_bench(sensor, 7, devices, faults);
    let (em, out) = (&bench.em, &bench.out);
    let o = run_session(em, out, Duration::from_secs(120));
    sole_error_line_with(&o, 1, expect);
    let log = std::fs::read_to_string(&em.log).unwrap_or_default();
    let commands: Vec<&str> = log
        .lines()
        .flat_map(|l| l.split(';'))
        .map(str::trim)
        .collect();
    if let Some(last_bg) = commands.iter().rposition(|c| c.starts_with("BG")) {
        assert!(
            commands[last_bg..]
                .iter()
                .any(|c| *c == "ST" || c.starts_with("ST ")),
            "{faults:?}: no ST after the last BG"
        );
    }
    let r = result(out);
    assert!(
        r["error"].as_str().is_some(),
        "{faults:?}: error in result.json"
    );
    let rec = out.join("tube1/round1");
    let joint = std::fs::read_to_string(rec.join("joint.csv")).unwrap();
    assert!(
        joint.lines().count() > 10,
        "{faults:?}: the recording is on disk"
    );
    assert!(
        !rec.join("complete.json").exists(),
        "{faults:?}: a cut recording is marked as such"
    );
}

#[test]
fn a_dropped_controller_connection_mid_sweep_ends_the_run_cleanly() {
    let _serial = one_at_a_time();
    // BG 1 retracts, 2-3 bring tube 1 to its pose, 4 starts the first sweep.
    fault(
        "inductive",
        &["galil", "serial-lines"],
        &["--drop-connection-after-bg", "4"],
        "galil",
    );
}

#[test]
fn a_rejected_controller_command_ends_the_run_cleanly() {
    let _serial = one_at_a_time();
    fault(
        "inductive",
        &["galil", "serial-lines"],
        &["--reject-command-after-bg", "400"],
        "refused",
    );
}

#[test]
fn a_serial_sensor_that_stops_ends_the_run_cleanly() {
    let _serial = one_at_a_time();
    fault(
        "inductive",
        &["galil", "serial-lines"],
        &["--sensor-stops-after-s", "1.5"],
        "timed out",
    );
}

#[test]
fn corrupt_tracker_replies_or_a_tool_out_of_volume_end_the_run_cleanly() {
    let _serial = one_at_a_time();
    fault(
        "em",
        &["galil", "aurora"],
        &["--corrupt-crc-every", "1"],
        "timed out",
    );
    fault(
        "em",
        &["galil", "aurora"],
        &["--tool-missing-after-s", "2"],
        "timed out",
    );
}

#[test]
fn slow_controller_replies_are_a_timeout_before_anything_moves() {
    let _serial = one_at_a_time();
    let bench = emulated_bench(
        "inductive",
        7,
        &["galil", "serial-lines"],
        &["--reply-delay-s", "2.5"],
    );
    let (em, out) = (&bench.em, &bench.out);
    let o = run_session(em, out, Duration::from_secs(120));
    sole_error_line_with(&o, 1, "timed out");
    assert!(pa_targets(&em.log).is_empty(), "nothing moved");
}

#[test]
fn devices_check_identifies_the_emulated_controller_and_tracker() {
    let _serial = one_at_a_time();
    let bench = emulated_bench("em", 8, &["galil", "aurora"], &[]);
    let em = &bench.em;
    let o = ctcr_ok(
        &["devices", "check", "--bench", em.bench.to_str().unwrap()],
        Duration::from_secs(60),
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("Galil controller serial"), "{out}");
    assert!(out.contains("QR data record"), "{out}");
    assert!(out.contains("TIPCOIL1"), "{out}");
    assert!(out.contains("all devices answered"), "{out}");
    // Nothing moved.
    assert!(pa_targets(&em.log).is_empty());
}

#[test]
fn a_real_bench_moves_only_after_confirmation() {
    let _serial = one_at_a_time();
    let bench = emulated_bench("hall", 9, &["galil", "serial-lines"], &[]);
    let (em, out) = (&bench.em, &bench.out);
    // No terminal to ask and no --yes: refused before connecting.
    let o = ctcr(
        &[
            "run",
            "--bench",
            em.bench.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(30),
    );
    sole_error_line_with(&o, 2, "--yes");
    assert!(
        !em.log.exists() || pa_targets(&em.log).is_empty(),
        "nothing moved"
    );
}

#[test]
fn sigterm_stops_the_motion_and_keeps_the_data() {
    let _serial = one_at_a_time();
    let bench = emulated_bench("inductive", 10, &["galil", "serial-lines"], &[]);
    let (em, out) = (&bench.em, &bench.out);
    let mut child = Command::new(CTCR)
        .args(run_args(em, out))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until tube 1's sweep is being recorded, then SIGTERM.
    let start = Instant::now();
    let signal = out.join("tube1/round1/signal.csv");
    while std::fs::metadata(&signal).map(|m| m.len()).unwrap_or(0) < 2000 {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("the sweep did not start");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let st_before = std::fs::read_to_string(&em.log)
        .unwrap()
        .matches("ST")
        .count();
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("ctcr run did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    sole_error_line_with(&o, 1, "stopped by the user");
    let log = std::fs::read_to_string(&em.log).unwrap();
    assert!(log.matches("ST").count() > st_before, "ST after the signal");
    let r = result(out);
    assert!(r["error"].as_str().unwrap().contains("stopped"));
    assert!(std::fs::read_to_string(&signal).unwrap().lines().count() > 20);
}

#[test]
fn align_sweeps_through_the_drivers_and_finds_the_extremum_near_the_home() {
    let _serial = one_at_a_time();
    let bench = emulated_bench("hall", 11, &["galil", "serial-lines"], &[]);
    let em = &bench.em;
    let o = ctcr_ok(
        &[
            "align",
            "--bench",
            em.bench.to_str().unwrap(),
            "--tube",
            "1",
            "--sweeps",
            "1",
            "--yes",
        ],
        Duration::from_secs(90),
    );
    let out = String::from_utf8_lossy(&o.stdout);
    let at: f64 = out
        .split("extremum at ")
        .nth(1)
        .and_then(|r| r.split('°').next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{out}"));
    // The Hall peak sits at the tube's true home, within backlash and lag.
    assert!((at - em.truth[0]).abs() < 2.0, "{at} vs {}", em.truth[0]);
    assert!(out.contains("placement accepted"), "{out}");
}
