//! One simulated session, printing the plan and the result (dev aid).
use std::sync::atomic::AtomicBool;
fn main() {
    let kind: ctcr_sensors::SensorKind = std::env::args()
        .nth(1)
        .unwrap_or("inductive".into())
        .parse()
        .unwrap();
    let seed: u64 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let robot = ctcr_model::Robot::paper();
    let mut cfg = ctcr_sim::bench::BenchConfig {
        sensor: kind,
        seed,
        ..Default::default()
    };
    if let Ok(b) = std::env::var("BACKLASH") {
        cfg.backlash_deg = b.parse().unwrap();
    }
    if let Ok(b) = std::env::var("SPREAD") {
        cfg.home_spread_deg = b.parse().unwrap();
    }
    if let Ok(b) = std::env::var("LATENCY") {
        cfg.sensor_latency_s = b.parse().unwrap();
    }
    if let Ok(b) = std::env::var("NOISE") {
        cfg.sensor_noise = Some(b.parse().unwrap());
    }
    let p = ctcr_workflow::plan(&robot, &ctcr_workflow::simulated::plan_settings(&cfg)).unwrap();
    if std::env::var("PLAN").is_ok() {
        println!("{}", serde_json::to_string_pretty(&p).unwrap());
    }
    let dir = std::env::temp_dir().join(format!("ctcr-quick-{kind}-{seed}"));
    let t = std::time::Instant::now();
    let r = ctcr_workflow::simulated::run_simulated(
        &robot,
        ctcr_model::PAPER_ROBOT_TOML,
        &cfg,
        None,
        None,
        &dir,
        &AtomicBool::new(false),
        &mut |_| {},
    );
    println!(
        "{:?} in {:?}",
        r.map(|r| r
            .tubes
            .iter()
            .map(|t| (t.alpha_c_deg, t.alpha_c_std_err_deg, t.error_deg))
            .collect::<Vec<_>>()),
        t.elapsed()
    );
}
