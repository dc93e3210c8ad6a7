//! Tubes, robots and joint values, with validation.

use serde::Deserialize;

use crate::{ModelError, RobotFileError};

/// The most tubes a robot may have (fixed-size state in the solver).
pub const MAX_TUBES: usize = 4;

/// One precurved tube. SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tube {
    /// Outer diameter (m).
    pub od_m: f64,
    /// Inner diameter (m).
    pub id_m: f64,
    /// Length of the straight part (m).
    pub straight_m: f64,
    /// Length of the curved part (m).
    pub curved_m: f64,
    /// Precurvature of the curved part (1/m), in the tube's x-z plane.
    pub kappa_per_m: f64,
    /// Young's modulus (Pa).
    pub youngs_pa: f64,
    /// Poisson's ratio.
    pub poisson: f64,
    /// Translational offset of the joint (m): the translation joint's
    /// reading minus the tube's true translation β (0 when uncalibrated).
    /// The model subtracts it from every reading before solving.
    pub beta_offset_m: f64,
}

impl Tube {
    /// Total length L = straight + curved (m).
    pub fn length_m(&self) -> f64 {
        self.straight_m + self.curved_m
    }
    /// Second moment of area I = π (r_o⁴ − r_i⁴)/4 (m⁴).
    pub fn second_moment_m4(&self) -> f64 {
        let (ro, ri) = (0.5 * self.od_m, 0.5 * self.id_m);
        std::f64::consts::PI * (ro.powi(4) - ri.powi(4)) / 4.0
    }
    /// Bending stiffness K = E I (N m²).
    pub fn bending_stiffness(&self) -> f64 {
        self.youngs_pa * self.second_moment_m4()
    }
    /// Torsional stiffness k = G J with G = E/(2(1+ν)), J = 2I (N m²).
    pub fn torsional_stiffness(&self) -> f64 {
        self.youngs_pa / (2.0 * (1.0 + self.poisson)) * 2.0 * self.second_moment_m4()
    }
}

/// `robot.toml` as written by users (mm, 1/m, GPa).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotFile {
    name: Option<String>,
    tube: Vec<TubeFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TubeFile {
    od_mm: f64,
    id_mm: f64,
    straight_mm: f64,
    curved_mm: f64,
    kappa_per_m: f64,
    youngs_gpa: f64,
    poisson: f64,
    /// Absent in files written before Level-2 calibration: no offset.
    #[serde(default)]
    beta_offset_mm: f64,
}

/// A concentric tube robot: tubes innermost first.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// Name (from the file, or "robot").
    pub name: String,
    /// Tubes, innermost (tube 1) first.
    pub tubes: Vec<Tube>,
}

/// The paper's three-tube robot (section I-B), embedded.
pub const PAPER_ROBOT_TOML: &str = include_str!("paper-3tube.toml");

impl Robot {
    /// The reference paper's robot.
    pub fn paper() -> Self {
        Self::from_toml_str(PAPER_ROBOT_TOML).expect("embedded robot is valid")
    }

    /// Parses and validates `robot.toml` text.
    pub fn from_toml_str(text: &str) -> Result<Self, ModelError> {
        let file: RobotFile = toml::from_str(text).map_err(|e| {
            // The position lets the user find the mistake in the file.
            let at = e
                .span()
                .and_then(|span| text.get(..span.start))
                .map(|before| {
                    let line = before.matches('\n').count() + 1;
                    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
                    format!("line {line}, column {column}: ")
                });
            ModelError::RobotFile(format!("{}{}", at.unwrap_or_default(), e.message()))
        })?;
        let tubes = file
            .tube
            .iter()
            .map(|t| Tube {
                od_m: t.od_mm * 1e-3,
                id_m: t.id_mm * 1e-3,
                straight_m: t.straight_mm * 1e-3,
                curved_m: t.curved_mm * 1e-3,
                kappa_per_m: t.kappa_per_m,
                youngs_pa: t.youngs_gpa * 1e9,
                poisson: t.poisson,
                beta_offset_m: t.beta_offset_mm * 1e-3,
            })
            .collect();
        let robot = Robot {
            name: file.name.unwrap_or_else(|| "robot".into()),
            tubes,
        };
        robot.validate()?;
        Ok(robot)
    }

    /// `robot.toml` text for this robot (mm, 1/m, GPa; shortest round-trip
    /// decimals), `beta_offset_mm` written only where it is non-zero, so that
    /// [`Robot::from_toml_str`] gives the same robot back.
    pub fn to_toml_string(&self) -> String {
        let mut out = format!("name = {}\n", toml::Value::String(self.name.clone()));
        for t in &self.tubes {
            out.push_str("\n[[tube]]\n");
            let mut key = |k: &str, v: f64| out.push_str(&format!("{k} = {v:?}\n"));
            key("od_mm", t.od_m * 1e3);
            key("id_mm", t.id_m * 1e3);
            key("straight_mm", t.straight_m * 1e3);
            key("curved_mm", t.curved_m * 1e3);
            key("kappa_per_m", t.kappa_per_m);
            key("youngs_gpa", t.youngs_pa * 1e-9);
            key("poisson", t.poisson);
            if t.beta_offset_m != 0.0 {
                key("beta_offset_mm", t.beta_offset_m * 1e3);
            }
        }
        out
    }

    /// Reads and validates a robot file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, RobotFileError> {
        Self::read(path).map(|(robot, _)| robot)
    }

    /// Reads and validates a robot file: the robot and the file's text (a
    /// session keeps the text, so that it can be resumed and reprocessed).
    pub fn read(path: &std::path::Path) -> Result<(Self, String), RobotFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| RobotFileError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let robot = Self::from_toml_str(&text).map_err(|source| RobotFileError::Invalid {
            path: path.to_path_buf(),
            source,
        })?;
        Ok((robot, text))
    }

    /// The robot in `path` with its text, or the embedded paper robot
    /// ([`PAPER_ROBOT_TOML`]) when there is no file.
    pub fn load(path: Option<&std::path::Path>) -> Result<(Self, String), RobotFileError> {
        match path {
            Some(p) => Self::read(p),
            None => Ok((Self::paper(), PAPER_ROBOT_TOML.to_string())),
        }
    }

    /// Checks geometry and material of every tube.
    pub fn validate(&self) -> Result<(), ModelError> {
        let n = self.tubes.len();
        if n == 0 || n > MAX_TUBES {
            return Err(ModelError::InvalidRobot(format!(
                "a robot needs 1 to {MAX_TUBES} tubes, this one has {n}"
            )));
        }
        for (i, t) in self.tubes.iter().enumerate() {
            let name = format!("tube {}", i + 1);
            let all_finite = [
                t.od_m,
                t.id_m,
                t.straight_m,
                t.curved_m,
                t.kappa_per_m,
                t.youngs_pa,
                t.poisson,
                t.beta_offset_m,
            ]
            .iter()
            .all(|v| v.is_finite());
            if !all_finite {
                return Err(ModelError::InvalidRobot(format!(
                    "{name}: every value must be a finite number"
                )));
            }
            if !(t.id_m > 0.0 && t.od_m > t.id_m) {
                return Err(ModelError::InvalidRobot(format!(
                    "{name}: needs od > id > 0 (od {} mm, id {} mm)",
                    t.od_m * 1e3,
                    t.id_m * 1e3
                )));
            }
            if t.straight_m < 0.0 || t.curved_m < 0.0 || t.length_m() <= 0.0 {
                return Err(ModelError::InvalidRobot(format!(
                    "{name}: lengths must be ≥ 0 with a positive total"
                )));
            }
            // Beyond these a tube is not a CTCR tube, and the fixed-step
            // integrator would be wrong (tight curvature) or endless (length).
            if t.length_m() > 10.0 {
                return Err(ModelError::InvalidRobot(format!(
                    "{name}: longer than 10 m"
                )));
            }
            if t.kappa_per_m.abs() > 1000.0 {
                return Err(ModelError::InvalidRobot(format!(
                    "{name}: precurvature {} /m is tighter than a 1 mm radius",
                    t.kappa_per_m
                )));
            }
            if t.youngs_pa <= 0.0 {
                return Err(ModelError::InvalidRobot(format!(
                    "{name}: Young's modulus must be > 0"
                )));
            }
            if !(0.0..0.5).contains(&t.poisson) {
                return Err(ModelError::InvalidRobot(format!(
                    "{name}: Poisson's ratio must be in [0, 0.5)"
                )));
            }
            if i + 1 < n && t.od_m >= self.tubes[i + 1].id_m {
                return Err(ModelError::InvalidRobot(format!(
                    "tube {} (od {} mm) does not fit inside tube {} (id {} mm)",
                    i + 1,
                    t.od_m * 1e3,
                    i + 2,
                    self.tubes[i + 1].id_m * 1e3
                )));
            }
        }
        Ok(())
    }

    /// Number of tubes.
    pub fn len(&self) -> usize {
        self.tubes.len()
    }

    /// Whether the robot has no tubes (never true for a validated robot).
    pub fn is_empty(&self) -> bool {
        self.tubes.is_empty()
    }

    /// The true translations β_i (m) of joint readings `beta_reading_m`:
    /// reading minus the tube's `beta_offset_m`. This is the one place joint
    /// readings become the model's β.
    pub fn true_beta_m(&self, beta_reading_m: &[f64]) -> Vec<f64> {
        beta_reading_m
            .iter()
            .zip(&self.tubes)
            .map(|(b, t)| b - t.beta_offset_m)
            .collect()
    }

    /// Joint readings (m) that put the tubes at the true translations
    /// `beta_true_m`: the inverse of [`Robot::true_beta_m`].
    pub fn reading_beta_m(&self, beta_true_m: &[f64]) -> Vec<f64> {
        beta_true_m
            .iter()
            .zip(&self.tubes)
            .map(|(b, t)| b + t.beta_offset_m)
            .collect()
    }

    /// Checks the translation constraints of a configuration of joint
    /// readings, on the true translations (readings minus `beta_offset_m`):
    /// β_1 ≤ β_2 ≤ … ≤ β_n ≤ 0 and β_n + L_n ≤ … ≤ β_1 + L_1, every tube
    /// reaching out of the base plate (β_i + L_i > 0).
    pub fn check_joints(&self, q: &Joints) -> Result<(), ModelError> {
        let n = self.len();
        if q.alpha_rad.len() != n || q.beta_m.len() != n {
            return Err(ModelError::Joints(format!(
                "the robot has {n} tubes but {} rotations and {} translations were given",
                q.alpha_rad.len(),
                q.beta_m.len()
            )));
        }
        if q.alpha_rad.iter().chain(&q.beta_m).any(|v| !v.is_finite()) {
            return Err(ModelError::Joints(
                "joint values must be finite numbers".into(),
            ));
        }
        if self.tubes.iter().all(|t| t.beta_offset_m == 0.0) {
            return self.check_true_beta(&q.beta_m);
        }
        self.check_true_beta(&self.true_beta_m(&q.beta_m))
            .map_err(|e| match e {
                ModelError::Joints(m) => ModelError::Joints(format!(
                    "{m} (β here is the joint reading minus the robot's beta_offset_mm)"
                )),
                other => other,
            })
    }

    /// The translation constraints on true translations `b` (m).
    fn check_true_beta(&self, b: &[f64]) -> Result<(), ModelError> {
        let n = self.len();
        // Flush tubes are legal; allow 1 nm of rounding in the orderings.
        const TOL: f64 = 1e-9;
        if let Some(i) = (0..n).find(|&i| b[i] > TOL) {
            return Err(ModelError::Joints(format!(
                "β_{} = {:.3} mm > 0: a tube's proximal end cannot pass the base plate",
                i + 1,
                b[i] * 1e3
            )));
        }
        for i in 0..n {
            let end = b[i] + self.tubes[i].length_m();
            if end <= 0.0 {
                return Err(ModelError::Joints(format!(
                    "tube {} ends {:.3} mm behind the base plate (β_{} + L_{} ≤ 0)",
                    i + 1,
                    -end * 1e3,
                    i + 1,
                    i + 1
                )));
            }
            if i + 1 < n {
                if b[i] > b[i + 1] + TOL {
                    return Err(ModelError::Joints(format!(
                        "β_{} = {:.3} mm > β_{} = {:.3} mm: inner tubes must start behind outer ones (β_{} ≤ β_{})",
                        i + 1,
                        b[i] * 1e3,
                        i + 2,
                        b[i + 1] * 1e3,
                        i + 1,
                        i + 2
                    )));
                }
                let next_end = b[i + 1] + self.tubes[i + 1].length_m();
                if next_end > end + TOL {
                    return Err(ModelError::Joints(format!(
                        "tube {} ends {:.3} mm beyond tube {} (β_{} + L_{} ≤ β_{} + L_{} violated)",
                        i + 2,
                        (next_end - end) * 1e3,
                        i + 1,
                        i + 2,
                        i + 2,
                        i + 1,
                        i + 1
                    )));
                }
            }
        }
        Ok(())
    }
}

/// Joint values: rotation α_i (rad) and translation β_i (m) per tube.
#[derive(Debug, Clone, PartialEq)]
pub struct Joints {
    /// Rotations (rad), innermost first.
    pub alpha_rad: Vec<f64>,
    /// Translations (m, ≤ 0), innermost first.
    pub beta_m: Vec<f64>,
}

impl Joints {
    /// A feasible configuration from 2n numbers in [0, 1) (e.g. a random or
    /// Sobol sample): α_i uniform in [−π, π); the outermost tube exposed
    /// between min(20 mm, L_n/2) and min(150 mm, L_n); each inner tube
    /// extending beyond the next by 5 mm up to min(100 mm, L_i − L_{i+1})
    /// (less when the tubes' lengths leave less room). Every translation
    /// constraint holds by construction; the translations returned are joint
    /// readings (the tubes' `beta_offset_m` added).
    pub fn feasible_from_unit(robot: &Robot, u: &[f64]) -> Self {
        let n = robot.len();
        let l: Vec<f64> = robot.tubes.iter().map(|t| t.length_m()).collect();
        let at = |k: usize| u.get(k).copied().unwrap_or(0.5).clamp(0.0, 1.0);
        let alpha_rad = (0..n)
            .map(|i| -std::f64::consts::PI + std::f64::consts::TAU * at(i))
            .collect();
        let mut exposed = vec![0.0; n];
        let (lo, hi) = ((0.02f64).min(0.5 * l[n - 1]), (0.15f64).min(l[n - 1]));
        exposed[n - 1] = lo + at(n + n - 1) * (hi - lo);
        for i in (0..n - 1).rev() {
            let room = (0.1f64).min(l[i] - l[i + 1]).max(0.0);
            let min_gap = (0.005f64).min(room);
            exposed[i] = exposed[i + 1] + min_gap + at(n + i) * (room - min_gap);
        }
        let beta_true: Vec<f64> = (0..n).map(|i| (exposed[i] - l[i]).min(0.0)).collect();
        let beta_m = robot.reading_beta_m(&beta_true);
        Self { alpha_rad, beta_m }
    }

    /// From boundary units (degrees, millimetres).
    pub fn from_deg_mm(alpha_deg: &[f64], beta_mm: &[f64]) -> Self {
        Self {
            alpha_rad: alpha_deg.iter().map(|a| a.to_radians()).collect(),
            beta_m: beta_mm.iter().map(|b| b * 1e-3).collect(),
        }
    }
}
