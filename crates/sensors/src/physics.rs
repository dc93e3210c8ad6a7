//! Ideal sensor readouts from a target position (noise, rates and
//! quantisation are the simulator's business). Positions in metres in the
//! robot base frame.

use crate::RingMagnet;

/// Inductive sensor looking along +y at the target from below: output
/// `offset_v + volts_per_m · d` with d the axial distance, saturating at the
/// end of its range.
#[derive(Debug, Clone, Copy)]
pub struct InductivePhysics {
    /// Sensor face position (m).
    pub face_m: [f64; 3],
    /// Output at zero distance (V).
    pub offset_v: f64,
    /// Sensitivity (V/m).
    pub volts_per_m: f64,
    /// Measuring range (m); the output saturates beyond it.
    pub range_m: f64,
}

impl Default for InductivePhysics {
    /// 0.25 V at contact, 0.6 V/mm, 5 mm range (0.25..3.25 V, inside a 3.3 V ADC).
    fn default() -> Self {
        Self {
            face_m: [0.0; 3],
            offset_v: 0.25,
            volts_per_m: 600.0,
            range_m: 5e-3,
        }
    }
}

impl InductivePhysics {
    /// Output voltage for a target at `p` (m).
    pub fn volts(&self, p: [f64; 3]) -> f64 {
        let d = (p[1] - self.face_m[1]).clamp(0.0, self.range_m);
        self.offset_v + self.volts_per_m * d
    }
}

/// 3D Hall sensor at `position_m` measuring a ring magnet on the target.
///
/// The field is the magnet's on-axis magnitude at the Euclidean distance,
/// directed from the sensor to the magnet, plus a constant background.
#[derive(Debug, Clone, Copy)]
pub struct HallPhysics {
    /// Sensor position (m).
    pub position_m: [f64; 3],
    /// Target magnet.
    pub magnet: RingMagnet,
    /// Background field (T), e.g. the Earth's.
    pub background_t: [f64; 3],
    /// Field model: `None`, the magnet's on-axis field at the Euclidean
    /// distance, directed along the displacement (the fit model's own
    /// assumption); `Some(n)`, a point dipole of the magnet's moment
    /// (B_r·V/μ0) along the unit vector `n`, a different physics.
    pub dipole_axis: Option<[f64; 3]>,
}

impl HallPhysics {
    /// Flux density vector (T) at the sensor for a magnet at `p` (m).
    pub fn field_t(&self, p: [f64; 3]) -> [f64; 3] {
        let d = [
            p[0] - self.position_m[0],
            p[1] - self.position_m[1],
            p[2] - self.position_m[2],
        ];
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
        if let Some(n) = self.dipole_axis {
            // B = (B_r V / 4π r³)(3 (n·r̂) r̂ − n).
            let m = &self.magnet;
            let volume = std::f64::consts::PI
                * (m.outer_radius_m.powi(2) - m.inner_radius_m.powi(2))
                * m.height_m;
            let k = m.remanence_t * volume / (4.0 * std::f64::consts::PI * r.powi(3));
            let u = [d[0] / r, d[1] / r, d[2] / r];
            let nu = n[0] * u[0] + n[1] * u[1] + n[2] * u[2];
            return [
                self.background_t[0] + k * (3.0 * nu * u[0] - n[0]),
                self.background_t[1] + k * (3.0 * nu * u[1] - n[1]),
                self.background_t[2] + k * (3.0 * nu * u[2] - n[2]),
            ];
        }
        let (b, _) = self.magnet.on_axis(r);
        [
            self.background_t[0] + b * d[0] / r,
            self.background_t[1] + b * d[1] / r,
            self.background_t[2] + b * d[2] / r,
        ]
    }
}

/// Electromagnetic tracker: the coil position in a reference frame that is
/// the robot base frame shifted by `reference_origin_m`.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmPhysics {
    /// Reference-frame origin in the base frame (m).
    pub reference_origin_m: [f64; 3],
}

impl EmPhysics {
    /// Coil position in the reference frame (m).
    pub fn position_m(&self, p: [f64; 3]) -> [f64; 3] {
        [
            p[0] - self.reference_origin_m[0],
            p[1] - self.reference_origin_m[1],
            p[2] - self.reference_origin_m[2],
        ]
    }
}
