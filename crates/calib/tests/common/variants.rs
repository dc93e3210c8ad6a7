//! Recordings unlike our defaults, one tweak of the simulated recording
//! each: shared by `examples/variants.rs` (robustness),
//! `benches/pipeline.rs` (speed in-library) and the CLI's
//! `benches/process.rs` (speed of the whole process), so all cover the
//! same set.
use ctcr_sim::RecordingConfig;

/// A change to a recording's configuration.
pub type Tweak = fn(&mut RecordingConfig);

/// Every variant, by name.
pub fn variants() -> Vec<(&'static str, Tweak)> {
    vec![
        ("rest 0.2 s", |c| c.rest_s = 0.2),
        ("rest 3 s", |c| c.rest_s = 3.0),
        ("no rest", |c| c.rest_s = 0.0),
        ("speed 8", |c| c.speed_deg_s = 8.0),
        ("speed 40", |c| c.speed_deg_s = 40.0),
        ("sweep 30", |c| c.half_range_deg = Some(30.0)),
        ("sweep 120", |c| c.half_range_deg = Some(120.0)),
        ("joint 10 ms", |c| c.joint_period_s = 0.010),
        ("noise x5", |c| c.noise = Some(5.0 * c.noise_sigma())),
        ("radius 8", |c| c.radius_mm = 8.0),
        ("radius 40", |c| c.radius_mm = 40.0),
        ("gap x2", |c| c.gap_mm = 2.0 * c.gap()),
        ("latency 100 ms", |c| c.latency_s = 0.1),
        ("backlash 2", |c| c.backlash_deg = 2.0),
        ("hall dipole", |c| c.hall_dipole = true),
        ("dipole gap 6", |c| {
            c.hall_dipole = true;
            c.gap_mm = 6.0;
        }),
    ]
}
