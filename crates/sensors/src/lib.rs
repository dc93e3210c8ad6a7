//! Sensor physics and the per-pass fit models of the calibration paper.
//!
//! * [`RingMagnet`]: the on-axis flux density of an axially magnetised ring
//!   magnet (paper eq. 7), used both to simulate the Hall sensor and in its fit.
//! * [`PassModel`]: a sensor signal as a function of the joint angle α during
//!   one pass, symmetric about the angle `α0` (always parameter 0) at which the
//!   target passes the sensor. Implementations: [`InductiveModel`] (eq. 6),
//!   [`HallModel`] (eq. 6 + 7) and [`EmModel`] (eq. 8).
//!
//! All quantities are SI inside (radians, metres); the signal is in the
//! sensor's own unit.

use serde::{Deserialize, Serialize};

mod defaults;
mod models;
pub mod physics;
pub use defaults::{
    SensorDefaults, AURORA_STEP_MM, MCP3008_CODES, MCP3008_FULL_SCALE_V, TLE493D_FULL_SCALE_MT,
    TLE493D_LSB_PER_MT,
};
pub use models::{EmModel, HallModel, InductiveModel, PassModel};

/// The three sensing principles of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash)]
#[serde(rename_all = "lowercase")]
pub enum SensorKind {
    /// Eddy-current sensor, voltage ≈ linear in the axial distance (MCP3008 ADC).
    Inductive,
    /// 3D Hall sensor (TLE493D) measuring a ring magnet on the tip; magnitude used.
    Hall,
    /// Electromagnetic tracker (NDI Aurora); the y coordinate in the reference frame.
    Em,
}

impl SensorKind {
    /// All kinds, in the paper's order.
    pub const ALL: [SensorKind; 3] = [SensorKind::Inductive, SensorKind::Hall, SensorKind::Em];

    /// The unit of the scalar signal the calibration fits.
    pub fn unit(self) -> &'static str {
        match self {
            SensorKind::Inductive => "V",
            SensorKind::Hall => "mT",
            SensorKind::Em => "mm",
        }
    }

    /// Lower-case name used in files and flags.
    pub fn as_str(self) -> &'static str {
        match self {
            SensorKind::Inductive => "inductive",
            SensorKind::Hall => "hall",
            SensorKind::Em => "em",
        }
    }
}

impl std::fmt::Display for SensorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Error for an unknown sensor name.
#[derive(Debug, thiserror::Error)]
#[error("unknown sensor kind '{0}': use inductive, hall or em")]
pub struct UnknownSensor(pub String);

impl std::str::FromStr for SensorKind {
    type Err = UnknownSensor;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "inductive" | "ind" => Ok(SensorKind::Inductive),
            "hall" | "magnetic" | "mag" => Ok(SensorKind::Hall),
            "em" | "electromagnetic" => Ok(SensorKind::Em),
            _ => Err(UnknownSensor(s.to_string())),
        }
    }
}

/// An axially magnetised ring magnet (a stack of rings counts as one of the
/// total height). Lengths in metres, remanence in tesla.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RingMagnet {
    /// Outer radius R_o (m).
    pub outer_radius_m: f64,
    /// Inner radius R_i (m).
    pub inner_radius_m: f64,
    /// Height H (m).
    pub height_m: f64,
    /// Remanence B_r (T).
    pub remanence_t: f64,
}

impl Default for RingMagnet {
    /// The paper's target: four stacked N45 rings, OD 5 mm, ID 1.5 mm, 1 mm each.
    fn default() -> Self {
        let [od, id, h] = Self::PAPER_MM;
        Self::from_mm(od, id, h, Self::PAPER_REMANENCE_T)
    }
}

impl RingMagnet {
    /// The paper's target as users give it: outer diameter, inner diameter
    /// and total height (mm) of four stacked 1 mm rings.
    pub const PAPER_MM: [f64; 3] = [5.0, 1.5, 4.0];
    /// Remanence of the paper's N45 rings (T).
    pub const PAPER_REMANENCE_T: f64 = 1.33;

    /// From the dimensions users know: diameters and height in millimetres.
    pub fn from_mm(od_mm: f64, id_mm: f64, height_mm: f64, remanence_t: f64) -> Self {
        Self {
            outer_radius_m: 0.5e-3 * od_mm,
            inner_radius_m: 0.5e-3 * id_mm,
            height_m: 1e-3 * height_mm,
            remanence_t,
        }
    }

    /// Flux density B(s) (T) on the roll axis at distance s (m) from the
    /// magnet's face (paper eq. 7), and dB/ds (T/m).
    pub fn on_axis(&self, s: f64) -> (f64, f64) {
        let (ro, ri, h) = (self.outer_radius_m, self.inner_radius_m, self.height_m);
        // Four terms x/√(R²+x²), with derivatives R²/(R²+x²)^{3/2}. The
        // four reciprocal roots come from one division (each is the
        // reciprocal of the product times the other three roots): the fits
        // evaluate this at every sample and iteration, and a division
        // costs several multiplications. For a ring (R_inner > 0) the
        // product lies within [R_inner⁴, (R_outer² + (h + s)²)²], far from
        // under- and overflow at any distance in metres; a disc at s = 0
        // gives 0/0 here as it does in two divisions per term.
        let (far, near) = (h + s, s);
        let roots = [
            (ro * ro + far * far).sqrt(),
            (ro * ro + near * near).sqrt(),
            (ri * ri + far * far).sqrt(),
            (ri * ri + near * near).sqrt(),
        ];
        let (p01, p23) = (roots[0] * roots[1], roots[2] * roots[3]);
        let inv = 1.0 / (p01 * p23);
        let inv_roots = [
            inv * roots[1] * p23,
            inv * roots[0] * p23,
            inv * roots[3] * p01,
            inv * roots[2] * p01,
        ];
        let term =
            |r: f64, x: f64, inv_root: f64| (x * inv_root, r * r * inv_root * inv_root * inv_root);
        let (a, da) = term(ro, far, inv_roots[0]);
        let (b, db) = term(ro, near, inv_roots[1]);
        let (c, dc) = term(ri, far, inv_roots[2]);
        let (d, dd) = term(ri, near, inv_roots[3]);
        let k = 0.5 * self.remanence_t;
        (k * (a - b - c + d), k * (da - db - dc + dd))
    }
}

/// The fit models' angle argument (see [`PassModel::eval_half`]).
pub use models::HalfAngle;

#[cfg(test)]
mod tests {
    use super::*;

    /// The default magnet is the paper's target in SI units, to the bit:
    /// OD 5 mm, ID 1.5 mm, 4 mm high, N45 (1.33 T).
    #[test]
    fn default_magnet_is_the_papers_target() {
        let m = RingMagnet::default();
        assert_eq!(
            [
                m.outer_radius_m,
                m.inner_radius_m,
                m.height_m,
                m.remanence_t
            ],
            [2.5e-3, 0.75e-3, 4.0e-3, 1.33]
        );
    }

    #[test]
    fn ring_magnet_field_matches_a_hand_evaluation_of_eq7() {
        // Paper target at 3 mm: Br/2 [7/√55.25 − 3/√15.25 − (7/√49.5625 − 3/√9.5625)].
        let m = RingMagnet::default();
        let expect = 0.5
            * 1.33
            * (7.0 / 55.25f64.sqrt()
                - 3.0 / 15.25f64.sqrt()
                - (7.0 / 49.5625f64.sqrt() - 3.0 / 9.5625f64.sqrt()));
        let (b, _) = m.on_axis(3e-3);
        assert!((b - expect).abs() < 1e-12, "{b} vs {expect}");
    }

    #[test]
    fn ring_magnet_derivative_matches_finite_difference() {
        let m = RingMagnet::default();
        for s in [0.5e-3, 3e-3, 12e-3, 30e-3] {
            let h = 1e-7;
            let fd = (m.on_axis(s + h).0 - m.on_axis(s - h).0) / (2.0 * h);
            let (_, d) = m.on_axis(s);
            assert!(
                (fd - d).abs() < 1e-6 * d.abs().max(1e-9),
                "s = {s}: {fd} vs {d}"
            );
        }
    }

    /// The four reciprocal roots from one division agree with two divisions
    /// per term to rounding: within a few ulps of the terms' magnitude (the
    /// field is their difference, which cancels in the far field), from
    /// contact to a metre, for the paper's magnet and a larger one.
    #[test]
    fn one_shared_division_gives_the_four_terms_of_eq7_to_rounding() {
        for m in [
            RingMagnet::default(),
            RingMagnet::from_mm(6.0, 2.0, 3.0, 1.2),
        ] {
            let (ro, ri, h) = (m.outer_radius_m, m.inner_radius_m, m.height_m);
            for i in 0..=400 {
                let s = 1e-6 * 10f64.powf(6.0 * i as f64 / 400.0);
                let term = |r: f64, x: f64| {
                    let q = r * r + x * x;
                    (x / q.sqrt(), r * r / (q * q.sqrt()))
                };
                let t = [term(ro, h + s), term(ro, s), term(ri, h + s), term(ri, s)];
                let k = 0.5 * m.remanence_t;
                let b = k * (t[0].0 - t[1].0 - t[2].0 + t[3].0);
                let db = k * (t[0].1 - t[1].1 - t[2].1 + t[3].1);
                let size_b = k * t.iter().map(|x| x.0.abs()).sum::<f64>();
                let size_db = k * t.iter().map(|x| x.1.abs()).sum::<f64>();
                let (got_b, got_db) = m.on_axis(s);
                assert!(
                    (got_b - b).abs() <= 8.0 * f64::EPSILON * size_b,
                    "B at {s} m"
                );
                assert!(
                    (got_db - db).abs() <= 8.0 * f64::EPSILON * size_db,
                    "dB/ds at {s} m"
                );
            }
        }
    }

    #[test]
    fn far_field_falls_off_like_a_dipole() {
        let m = RingMagnet::default();
        let r = m.on_axis(80e-3).0 / m.on_axis(160e-3).0;
        assert!((r - 8.0).abs() < 0.3, "ratio {r}");
    }
}
