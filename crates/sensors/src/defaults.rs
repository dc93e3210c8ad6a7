//! The reference bench's figures per sensor kind (paper III-D): each
//! device's sample period, noise, quantisation and range, the gap the target
//! passes at, and the sweep. The recording simulator, the simulated bench,
//! the planner and the tests all read them from here.

use crate::SensorKind;

/// MCP3008 reference voltage: the inductive sensor's ADC full scale (V).
pub const MCP3008_FULL_SCALE_V: f64 = 3.3;
/// MCP3008 output codes (10 bit).
pub const MCP3008_CODES: f64 = 1024.0;
/// TLE493D-W2B6 resolution on its ×1 range (LSB/mT).
pub const TLE493D_LSB_PER_MT: f64 = 7.7;
/// TLE493D-W2B6 full scale per axis on its ×1 range (mT).
pub const TLE493D_FULL_SCALE_MT: f64 = 160.0;
/// Resolution of the positions an NDI Aurora reports (mm).
pub const AURORA_STEP_MM: f64 = 0.01;

/// Defaults of one sensor kind on the reference bench.
///
/// The gap comes twice because it means two things. A single recording
/// (`recording_gap_mm`) puts the sensor at an exact distance below a tip
/// circle it knows, so the gap at home is exactly that. On the bench the
/// planner places the sensor from the nominal model's predicted tip, and
/// when one pose serves several tubes it is the smallest of their gaps
/// (`planned_gap_mm`): for the inductive sensor it is 0.8 mm, 0.5 mm clear
/// of the planner's 0.3 mm minimum, so a tip the model predicts slightly
/// high still stays off the sensor face, where the reading saturates.
/// Both values are the ones every pinned result was computed with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorDefaults {
    /// The sensor kind these are for.
    pub kind: SensorKind,
    /// Sample period (s): MCP3008 4 ms, TLE493D 32 ms, Aurora 128 ms.
    pub period_s: f64,
    /// Noise σ in the sensor's unit: 2 mV, 0.05 mT per axis, 0.04 mm per axis.
    pub noise_sigma: f64,
    /// Quantisation step of the readout in the sensor's unit: the MCP3008's
    /// LSB (3.3 V / 1024), the TLE493D's (1/7.7 mT), the Aurora's 0.01 mm.
    pub quantum: f64,
    /// The device's range per column in the sensor's unit, where it has
    /// one: MCP3008 0..3.3 V, TLE493D ±160 mT per axis; the Aurora none.
    pub range: Option<[f64; 2]>,
    /// Target–sensor gap at home of a simulated recording (mm; 0 for EM).
    pub recording_gap_mm: f64,
    /// Target–sensor gap at home the planner aims for on the bench (mm; 0
    /// for EM).
    pub planned_gap_mm: f64,
    /// Sweep half-range about the preliminary home (deg): the inductive
    /// signal saturates well inside ±60°; the slow EM tracker needs a wide
    /// sweep to collect enough samples.
    pub half_range_deg: f64,
}

impl SensorDefaults {
    /// The reference bench's defaults for `kind`.
    pub const fn for_kind(kind: SensorKind) -> Self {
        match kind {
            SensorKind::Inductive => Self {
                kind,
                period_s: 0.004,
                noise_sigma: 0.002,
                quantum: MCP3008_FULL_SCALE_V / MCP3008_CODES,
                range: Some([0.0, MCP3008_FULL_SCALE_V]),
                recording_gap_mm: 0.5,
                planned_gap_mm: 0.8,
                half_range_deg: 60.0,
            },
            SensorKind::Hall => Self {
                kind,
                period_s: 0.032,
                noise_sigma: 0.05,
                quantum: 1.0 / TLE493D_LSB_PER_MT,
                range: Some([-TLE493D_FULL_SCALE_MT, TLE493D_FULL_SCALE_MT]),
                recording_gap_mm: 3.0,
                planned_gap_mm: 3.0,
                half_range_deg: 60.0,
            },
            SensorKind::Em => Self {
                kind,
                period_s: 0.128,
                noise_sigma: 0.04,
                quantum: AURORA_STEP_MM,
                range: None,
                recording_gap_mm: 0.0,
                planned_gap_mm: 0.0,
                half_range_deg: 90.0,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quantisation steps are the devices' LSBs: 10 bits over the
    /// MCP3008's 3.3 V reference, 7.7 LSB/mT on the TLE493D.
    #[test]
    fn quanta_are_the_device_lsbs() {
        let ind = SensorDefaults::for_kind(SensorKind::Inductive);
        assert_eq!(ind.quantum * 1024.0, 3.3);
        let hall = SensorDefaults::for_kind(SensorKind::Hall);
        assert!((hall.quantum * 7.7 - 1.0).abs() < 1e-15);
        assert_eq!(SensorDefaults::for_kind(SensorKind::Em).quantum, 0.01);
    }

    /// A planned gap is never tighter than a recording's: the planner works
    /// from a predicted tip, a recording from an exact one; EM has no gap.
    #[test]
    fn planned_gaps_keep_a_margin() {
        for kind in SensorKind::ALL {
            let d = SensorDefaults::for_kind(kind);
            assert_eq!(d.kind, kind);
            assert!(d.planned_gap_mm >= d.recording_gap_mm, "{kind}");
            assert_eq!(d.recording_gap_mm == 0.0, kind == SensorKind::Em);
        }
    }
}
