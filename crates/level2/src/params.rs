//! The Level-2 parameters: what may be identified, their names, units,
//! physical bounds, finite-difference steps, and how a parameter vector
//! becomes a robot and a tracker registration.

use ctcr_model::Robot;
use nalgebra::{Rotation3, Vector3};

use crate::Level2Error;

/// One identifiable quantity. Tube indices are 0-based (innermost first).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// Translational offset of tube i's joint (mm): reading minus true β.
    /// A straight-length error is indistinguishable from it at the tip and
    /// is absorbed into it.
    BetaOffset(usize),
    /// Precurvature κ_i of tube i's curved part (1/m).
    Kappa(usize),
    /// Young's modulus of tube i relative to the outermost tube's (E_i/E_n);
    /// in free space only stiffness ratios shape the robot.
    YoungsRatio(usize),
    /// Length of tube i's curved part (mm); the straight part is kept, so
    /// the tube's end moves with it.
    CurvedLength(usize),
    /// Tracker-to-base registration: translation along axis k (mm).
    RegistrationTranslation(usize),
    /// Tracker-to-base registration: rotation vector component k (deg).
    RegistrationRotation(usize),
}

const AXES: [&str; 3] = ["x", "y", "z"];

impl ParamKind {
    /// The stable name used in `--params`, JSON and messages
    /// (`tube1.beta_offset_mm`, `registration.rx_deg`).
    pub fn name(self) -> String {
        match self {
            ParamKind::BetaOffset(i) => format!("tube{}.beta_offset_mm", i + 1),
            ParamKind::Kappa(i) => format!("tube{}.kappa_per_m", i + 1),
            ParamKind::YoungsRatio(i) => format!("tube{}.youngs_ratio", i + 1),
            ParamKind::CurvedLength(i) => format!("tube{}.curved_mm", i + 1),
            ParamKind::RegistrationTranslation(k) => format!("registration.t{}_mm", AXES[k]),
            ParamKind::RegistrationRotation(k) => format!("registration.r{}_deg", AXES[k]),
        }
    }

    /// Whether the parameter is a registration component (it does not change
    /// the robot, so no model solve is needed to differentiate it).
    pub fn is_registration(self) -> bool {
        matches!(
            self,
            ParamKind::RegistrationTranslation(_) | ParamKind::RegistrationRotation(_)
        )
    }

    /// The parameter's value for a robot (registration components: 0, the
    /// identity registration).
    pub fn value_of(self, robot: &Robot) -> f64 {
        let n = robot.len();
        match self {
            ParamKind::BetaOffset(i) => robot.tubes[i].beta_offset_m * 1e3,
            ParamKind::Kappa(i) => robot.tubes[i].kappa_per_m,
            ParamKind::YoungsRatio(i) => robot.tubes[i].youngs_pa / robot.tubes[n - 1].youngs_pa,
            ParamKind::CurvedLength(i) => robot.tubes[i].curved_m * 1e3,
            ParamKind::RegistrationTranslation(_) | ParamKind::RegistrationRotation(_) => 0.0,
        }
    }

    /// Physical bounds: κ ≥ 0 (a precurvature points along the tube's own
    /// x axis; its sign is the rotational home's business), E ratio > 0,
    /// curved length in [0, L]; offsets and registration are unbounded.
    pub fn bounds(self, nominal: &Robot) -> (f64, f64) {
        match self {
            ParamKind::Kappa(_) => (0.0, 1000.0),
            ParamKind::YoungsRatio(_) => (1e-3, 1e3),
            ParamKind::CurvedLength(i) => (0.0, nominal.tubes[i].length_m() * 1e3),
            _ => (f64::NEG_INFINITY, f64::INFINITY),
        }
    }

    /// Central-difference step. The tip from [`crate::model_solver`] is
    /// accurate to ε = 1e-5 mm (its integration tolerance; the RK4 step
    /// counts change with the parameters, so ε is also the size of the
    /// jumps a difference sees) and varies on length scales of the tubes'
    /// radii of curvature (≥ 100 mm), so the truncation error h² f‴/6 and
    /// the error ε/h are both small at 0.01 mm for lengths and offsets (a
    /// tip change ~0.01 mm, error ~1e-3 relative), 0.1 % of κ (≥ 1e-3 /m)
    /// and 1e-3 for stiffness ratios; the registration (no model solve)
    /// takes 1e-3 mm and 1e-3°.
    pub fn fd_step(self, value: f64) -> f64 {
        match self {
            ParamKind::BetaOffset(_) | ParamKind::CurvedLength(_) => 1e-2,
            ParamKind::Kappa(_) => (1e-3 * value.abs()).max(1e-3),
            ParamKind::YoungsRatio(_) => 1e-3 * value.abs().max(1e-2),
            ParamKind::RegistrationTranslation(_) => 1e-3,
            ParamKind::RegistrationRotation(_) => 1e-3,
        }
    }

    /// The accuracy a calibration aims at, the unit in which experiment
    /// design measures each parameter's predicted error: 0.1 mm for offsets
    /// and lengths, 1 % of κ and of a stiffness ratio, 0.1 mm and 0.05° for
    /// the registration.
    pub fn target_accuracy(self, nominal_value: f64) -> f64 {
        match self {
            ParamKind::BetaOffset(_) | ParamKind::CurvedLength(_) => 0.1,
            ParamKind::Kappa(_) | ParamKind::YoungsRatio(_) => {
                (0.01 * nominal_value.abs()).max(1e-3)
            }
            ParamKind::RegistrationTranslation(_) => 0.1,
            ParamKind::RegistrationRotation(_) => 0.05,
        }
    }

    /// Typical size of the parameter's uncertainty before calibration, the
    /// prior experiment design starts from: 2 mm for offsets,
    /// 5 % of κ, 10 % of a stiffness ratio, 1 mm for lengths and the
    /// registration's translation, 1° for its rotation.
    pub fn prior_scale(self, nominal_value: f64) -> f64 {
        match self {
            ParamKind::BetaOffset(_) => 2.0,
            ParamKind::Kappa(_) => (0.05 * nominal_value.abs()).max(0.05),
            ParamKind::YoungsRatio(_) => (0.1 * nominal_value.abs()).max(0.01),
            ParamKind::CurvedLength(_) | ParamKind::RegistrationTranslation(_) => 1.0,
            ParamKind::RegistrationRotation(_) => 1.0,
        }
    }
}

/// The tracker-to-base registration: measured = R · tip_base + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// Rotation (from a rotation vector in degrees).
    pub rotation: Rotation3<f64>,
    /// Translation (mm).
    pub translation_mm: Vector3<f64>,
}

impl Default for Registration {
    fn default() -> Self {
        Self {
            rotation: Rotation3::identity(),
            translation_mm: Vector3::zeros(),
        }
    }
}

impl Registration {
    /// Maps a tip in the base frame (mm) to the tracker's frame (mm).
    pub fn apply(&self, tip_mm: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * tip_mm + self.translation_mm
    }
}

/// An ordered list of parameters for one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSet {
    /// The parameters, in the order of the parameter vector.
    pub kinds: Vec<ParamKind>,
}

/// The default selection: offsets and curvatures of every tube.
pub const DEFAULT_PARAMS: &str = "offsets,curvatures";

impl ParamSet {
    /// Parses a comma-separated list: groups `offsets`, `curvatures`,
    /// `stiffness` (E_i/E_n of every tube but the outermost), `curved`
    /// (curved lengths), `registration` (6 DOF), or single names such as
    /// `tube2.kappa_per_m`. Duplicates are dropped; the order is canonical
    /// (offsets, curvatures, stiffness, curved lengths, registration; tubes
    /// innermost first), whatever the order of the list.
    pub fn parse(list: &str, robot: &Robot) -> Result<Self, Level2Error> {
        let n = robot.len();
        let all = Self::all(n);
        let mut chosen = vec![false; all.len()];
        for token in list.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            let group: Box<dyn Fn(&ParamKind) -> bool> = match token {
                "offsets" => Box::new(|k| matches!(k, ParamKind::BetaOffset(_))),
                "curvatures" => Box::new(|k| matches!(k, ParamKind::Kappa(_))),
                "stiffness" => Box::new(|k| matches!(k, ParamKind::YoungsRatio(_))),
                "curved" => Box::new(|k| matches!(k, ParamKind::CurvedLength(_))),
                "registration" => Box::new(|k: &ParamKind| k.is_registration()),
                name => {
                    let name = name.to_string();
                    Box::new(move |k: &ParamKind| k.name() == name)
                }
            };
            let mut any = false;
            for (c, k) in chosen.iter_mut().zip(&all) {
                if group(k) {
                    *c = true;
                    any = true;
                }
            }
            if !any {
                return Err(Level2Error::UnknownParam(token.to_string()));
            }
        }
        let kinds: Vec<ParamKind> = all
            .into_iter()
            .zip(chosen)
            .filter_map(|(k, c)| c.then_some(k))
            .collect();
        if kinds.is_empty() {
            return Err(Level2Error::NoParams);
        }
        Ok(Self { kinds })
    }

    /// Every parameter of an n-tube robot, in canonical order.
    fn all(n: usize) -> Vec<ParamKind> {
        let mut v: Vec<ParamKind> = (0..n).map(ParamKind::BetaOffset).collect();
        v.extend((0..n).map(ParamKind::Kappa));
        v.extend((0..n.saturating_sub(1)).map(ParamKind::YoungsRatio));
        v.extend((0..n).map(ParamKind::CurvedLength));
        v.extend((0..3).map(ParamKind::RegistrationTranslation));
        v.extend((0..3).map(ParamKind::RegistrationRotation));
        v
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.kinds.len()
    }

    /// Whether the tracker-to-base registration is among the parameters.
    pub fn has_registration(&self) -> bool {
        self.kinds.iter().any(|k| k.is_registration())
    }

    /// Whether the set is empty (never for a parsed set).
    pub fn is_empty(&self) -> bool {
        self.kinds.is_empty()
    }

    /// The parameter values of `robot` (registration: identity).
    pub fn values(&self, robot: &Robot) -> Vec<f64> {
        self.kinds.iter().map(|k| k.value_of(robot)).collect()
    }

    /// The names, in order.
    pub fn names(&self) -> Vec<String> {
        self.kinds.iter().map(|k| k.name()).collect()
    }

    /// `nominal` with the parameters set to `values` (same order as
    /// `kinds`); stiffness ratios are taken relative to the nominal
    /// outermost tube's modulus, which is kept.
    pub fn apply(&self, nominal: &Robot, values: &[f64]) -> (Robot, Registration) {
        let mut robot = nominal.clone();
        let n = robot.len();
        let e_outer = nominal.tubes[n - 1].youngs_pa;
        let mut t = Vector3::zeros();
        let mut r = Vector3::zeros();
        for (k, &v) in self.kinds.iter().zip(values) {
            match *k {
                ParamKind::BetaOffset(i) => robot.tubes[i].beta_offset_m = v * 1e-3,
                ParamKind::Kappa(i) => robot.tubes[i].kappa_per_m = v,
                ParamKind::YoungsRatio(i) => robot.tubes[i].youngs_pa = v * e_outer,
                ParamKind::CurvedLength(i) => robot.tubes[i].curved_m = v * 1e-3,
                ParamKind::RegistrationTranslation(a) => t[a] = v,
                ParamKind::RegistrationRotation(a) => r[a] = v.to_radians(),
            }
        }
        let reg = Registration {
            rotation: Rotation3::new(r),
            translation_mm: t,
        };
        (robot, reg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_and_names_parse_in_canonical_order() {
        let r = Robot::paper();
        let p = ParamSet::parse("curvatures, tube2.beta_offset_mm,offsets", &r).unwrap();
        assert_eq!(
            p.names(),
            [
                "tube1.beta_offset_mm",
                "tube2.beta_offset_mm",
                "tube3.beta_offset_mm",
                "tube1.kappa_per_m",
                "tube2.kappa_per_m",
                "tube3.kappa_per_m"
            ]
        );
        // The outermost tube is the stiffness reference: no ratio of its own.
        let s = ParamSet::parse("stiffness", &r).unwrap();
        assert_eq!(s.names(), ["tube1.youngs_ratio", "tube2.youngs_ratio"]);
        assert_eq!(ParamSet::parse("registration", &r).unwrap().len(), 6);
        assert!(matches!(
            ParamSet::parse("tube4.kappa_per_m", &r),
            Err(Level2Error::UnknownParam(_))
        ));
        assert!(matches!(
            ParamSet::parse(" , ", &r),
            Err(Level2Error::NoParams)
        ));
    }

    #[test]
    fn apply_then_values_round_trips() {
        let r = Robot::paper();
        let p = ParamSet::parse("offsets,curvatures,stiffness,curved", &r).unwrap();
        let v0 = p.values(&r);
        let v: Vec<f64> = v0
            .iter()
            .enumerate()
            .map(|(k, x)| x + 0.01 * (k + 1) as f64)
            .collect();
        let (robot, reg) = p.apply(&r, &v);
        assert_eq!(reg, Registration::default());
        let back = p.values(&robot);
        for (a, b) in v.iter().zip(&back) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }
}
