//! S-1..S-3 and the choice of each tube's S-6 pose and S-7 sweep.

use ctcr_devices::SensorPose;
use ctcr_model::{follow_path, FkSolver, Joints, Robot};
use ctcr_sensors::{SensorDefaults, SensorKind};
use serde::{Deserialize, Serialize};

use crate::WorkflowError;

/// Joint limits of the actuation unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// |α_i| ≤ this (deg).
    pub alpha_limit_deg: f64,
}

/// Planner settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanSettings {
    /// Sensor kind.
    pub sensor: SensorKind,
    /// Target–sensor gap at home (mm; inductive and Hall).
    pub gap_mm: f64,
    /// How far the true home may lie from the preliminary one (deg).
    pub home_uncertainty_deg: f64,
    /// Joint limits.
    pub limits: JointLimits,
    /// EM reference frame origin (mm).
    pub em_reference_mm: [f64; 3],
    /// How far outer tubes end beyond the base plate when retracted (mm).
    pub retract_end_mm: f64,
    /// Clearance kept between tube ends and between proximal ends where
    /// the joint constraints would otherwise hold with equality (mm): 0 for
    /// a robot whose translational offsets are known; with unknown offsets
    /// (before Level 2) flush tubes may in truth be the wrong way round.
    #[serde(default)]
    pub tube_margin_mm: f64,
    /// A sensor pose fixed by the user (mm) instead of the planner's.
    pub fixed_sensor_pose_mm: Option<[f64; 3]>,
}

/// The plan for one tube.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TubePlan {
    /// Tube number (1 = innermost).
    pub tube: usize,
    /// S-6 translations of all tubes (mm).
    pub beta_mm: Vec<f64>,
    /// S-7 sweep start (deg, joint reading).
    pub alpha_start_deg: f64,
    /// S-7 sweep end (deg).
    pub alpha_end_deg: f64,
    /// Sensor pose for this tube.
    pub sensor_pose: SensorPose,
    /// Predicted tip at the preliminary home (mm).
    pub tip_home_mm: [f64; 3],
    /// Predicted radius of the tip's path (mm).
    pub tip_radius_mm: f64,
    /// Predicted gap at home (mm; 0 for EM).
    pub gap_mm: f64,
    /// Smallest singular value of the shooting Jacobian over the sweep
    /// (the snapping indicator; 1 is far from any bifurcation).
    pub min_singular_value: f64,
}

/// The whole plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Sensor kind.
    pub sensor: SensorKind,
    /// Whether one sensor pose serves every tube.
    pub common_sensor_pose: bool,
    /// S-5: every tube retracted (mm).
    pub retract_beta_mm: Vec<f64>,
    /// Per tube, innermost first.
    pub tubes: Vec<TubePlan>,
    /// Remarks for the operator (e.g. a re-placement is needed).
    pub notes: Vec<String>,
}

impl Plan {
    /// Where the sensor stands for the first tube: where a world starts
    /// (the origin for a plan without tubes).
    pub fn first_sensor_pose(&self) -> SensorPose {
        self.tubes.first().map_or(
            SensorPose {
                position_mm: [0.0; 3],
            },
            |t| t.sensor_pose,
        )
    }
}

/// Acceptable gap at home (mm): inductive within its 5 mm range with room to
/// fall; Hall close enough for a strong peak, not so close it saturates.
fn gap_range(kind: SensorKind) -> (f64, f64) {
    match kind {
        SensorKind::Inductive => (0.3, 2.0),
        SensorKind::Hall => (2.0, 8.0),
        SensorKind::Em => (0.0, f64::INFINITY),
    }
}

/// Whether a target–sensor gap at home suits the sensor, and if not, what
/// to set instead (the inductive sensor reads up to 5 mm and the tip must
/// fall away within it; a Hall sensor closer than 2 mm saturates the
/// TLE493D's ±160 mT, and beyond 8 mm the peak is weak against its noise).
pub fn check_gap(kind: SensorKind, gap_mm: f64) -> Result<(), String> {
    let (lo, hi) = gap_range(kind);
    if kind == SensorKind::Em || (gap_mm.is_finite() && (lo..=hi).contains(&gap_mm)) {
        return Ok(());
    }
    let why = match kind {
        SensorKind::Inductive => "the inductive sensor reads up to 5 mm, and the target must stay in range while it passes",
        _ => "closer, the TLE493D saturates at ±160 mT; farther, the peak is weak against its noise",
    };
    Err(format!(
        "a gap of {gap_mm} mm does not suit the {kind} sensor ({why}): set gap_mm in the bench file between {lo} and {hi} mm"
    ))
}

/// Smallest predicted tip-path radius the planner accepts (mm).
const MIN_TIP_RADIUS_MM: f64 = 3.0;

/// S-6 pose for tube `i` (0-based), tube i pulled back by `back_mm` from as
/// far out as it goes: outer tubes retracted, inner tubes flush with it, or
/// protruding `lever_mm` beyond it (see [`plan`]).
fn s6_pose(
    robot: &Robot,
    i: usize,
    settings: &PlanSettings,
    back_mm: f64,
    lever_mm: f64,
) -> Vec<f64> {
    let l: Vec<f64> = robot.tubes.iter().map(|t| t.length_m() * 1e3).collect();
    let n = l.len();
    let m = settings.tube_margin_mm;
    let mut beta = vec![0.0; n];
    for k in i + 1..n {
        beta[k] = retracted_end_mm(settings, k, n) - l[k];
    }
    beta[i] = if i + 1 < n { beta[i + 1] } else { 0.0 } - m - back_mm;
    let end = beta[i] + l[i] + lever_mm;
    for j in 0..i {
        beta[j] = end + m * (i - j) as f64 - l[j];
    }
    // Joint readings: the true translations plus the tubes' offsets.
    let beta_m: Vec<f64> = beta.iter().map(|b| b * 1e-3).collect();
    robot
        .reading_beta_m(&beta_m)
        .iter()
        .map(|b| b * 1e3)
        .collect()
}

/// Where tube `k` (0-based, of `n`) ends beyond the base plate when
/// retracted (mm): `retract_end_mm`, each inner tube a margin further.
fn retracted_end_mm(settings: &PlanSettings, k: usize, n: usize) -> f64 {
    settings.retract_end_mm + settings.tube_margin_mm * (n - 1 - k) as f64
}

/// Radius of the tip's path when tube `i` turns ±`reach_deg` (mm), from the
/// chord between the two ends: 2 r sin(reach).
fn tip_radius(
    solver: &FkSolver,
    robot: &Robot,
    beta: &[f64],
    i: usize,
    reach_deg: f64,
) -> Result<f64, WorkflowError> {
    let n = robot.len();
    let mut a = vec![0.0; n];
    a[i] = -reach_deg;
    let p = tip_mm(solver, robot, beta, &a)?;
    a[i] = reach_deg;
    let q = tip_mm(solver, robot, beta, &a)?;
    let chord = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
    Ok(chord / (2.0 * reach_deg.to_radians().sin()))
}

fn tip_mm(
    solver: &FkSolver,
    robot: &Robot,
    beta_mm: &[f64],
    alpha_deg: &[f64],
) -> Result<[f64; 3], WorkflowError> {
    let q = Joints::from_deg_mm(alpha_deg, beta_mm);
    let s = solver.solve(robot, &q)?;
    Ok([s.tip_m.x * 1e3, s.tip_m.y * 1e3, s.tip_m.z * 1e3])
}

/// Plans S-1..S-3, S-5, S-6 and S-7 for every tube.
pub fn plan(robot: &Robot, settings: &PlanSettings) -> Result<Plan, WorkflowError> {
    let solver = FkSolver::default();
    let n = robot.len();
    let zero = vec![0.0; n];
    let l: Vec<f64> = robot.tubes.iter().map(|t| t.length_m() * 1e3).collect();
    let retract_m: Vec<f64> = l
        .iter()
        .enumerate()
        .map(|(k, li)| (retracted_end_mm(settings, k, n) - li) * 1e-3)
        .collect();
    let retract: Vec<f64> = robot
        .reading_beta_m(&retract_m)
        .iter()
        .map(|b| b * 1e3)
        .collect();
    robot
        .check_joints(&Joints::from_deg_mm(&zero, &retract))
        .map_err(|source| WorkflowError::InfeasiblePose {
            pose: "the retracted pose (S-5)".into(),
            source,
        })?;
    let mut notes = Vec::new();
    // Largest pull-back keeping tube i's curved part out of the next tube.
    let max_back = |i: usize| -> f64 {
        if i + 1 < n {
            (l[i] - l[i + 1] - robot.tubes[i].curved_m * 1e3).max(0.0)
        } else {
            (l[i] - robot.tubes[i].curved_m * 1e3 - settings.retract_end_mm).max(0.0)
        }
    };
    // Inner tubes flush with the tube under calibration, unless the tip then
    // barely moves (a thin outer tube inside stiffer, curved inner tubes):
    // then let them protrude beyond it, so its bend swings a lever.
    let mut levers = vec![0.0; n];
    for i in 1..n {
        let max_lever = l[i - 1] - l[i];
        let mut lever = 0.0;
        loop {
            let beta = s6_pose(robot, i, settings, 0.0, lever);
            if tip_radius(&solver, robot, &beta, i, 30.0)? >= MIN_TIP_RADIUS_MM
                || lever + 20.0 > max_lever
            {
                break;
            }
            lever += 20.0;
        }
        if lever > 0.0 {
            notes.push(format!(
                "tube {}: inner tubes protrude {lever:.0} mm beyond it (flush, its tip would move less than {MIN_TIP_RADIUS_MM} mm)",
                i + 1
            ));
        }
        levers[i] = lever;
    }
    let mut backs = vec![0.0; n];
    let mut tips = Vec::with_capacity(n);
    for i in 0..n {
        let beta = s6_pose(robot, i, settings, 0.0, levers[i]);
        robot
            .check_joints(&Joints::from_deg_mm(&zero, &beta))
            .map_err(|source| WorkflowError::InfeasiblePose {
                pose: format!("tube {}: the S-6 pose", i + 1),
                source,
            })?;
        tips.push(tip_mm(&solver, robot, &beta, &zero)?);
    }
    check_gap(settings.sensor, settings.gap_mm).map_err(WorkflowError::Plan)?;
    let (gmin, gmax) = gap_range(settings.sensor);
    let mut common = settings.sensor == SensorKind::Em;
    let mut poses = vec![
        SensorPose {
            position_mm: settings.em_reference_mm
        };
        n
    ];
    if let (Some(fixed), true) = (
        settings.fixed_sensor_pose_mm,
        settings.sensor != SensorKind::Em,
    ) {
        common = true;
        for p in poses.iter_mut() {
            p.position_mm = fixed;
        }
        for (i, t) in tips.iter().enumerate() {
            let g = t[1] - fixed[1];
            if !(gmin..=gmax).contains(&g) || (t[2] - fixed[2]).abs() > 2.0 || t[0].abs() > 1.0 {
                notes.push(format!(
                    "tube {}: with the sensor at the fixed pose its home tip is {g:.2} mm above it (the {} sensor needs {gmin}-{gmax} mm) and {:.2} mm off in z: expect a weak or saturated signal",
                    i + 1,
                    settings.sensor,
                    t[2] - fixed[2]
                ));
            }
        }
    } else if settings.sensor != SensorKind::Em {
        // One pose for all tubes: bring every tip to the shortest reach by
        // pulling the longer-reaching tubes back, then put the sensor below
        // the lowest tip; it works if every gap stays in range.
        let z_target = tips.iter().map(|t| t[2]).fold(f64::INFINITY, f64::min);
        let mut matched = true;
        let mut common_tips = tips.clone();
        for i in 0..n {
            if tips[i][2] - z_target < 1e-3 {
                continue;
            }
            let (mut lo, mut hi) = (0.0, max_back(i));
            let z_at = |b: f64| {
                tip_mm(
                    &solver,
                    robot,
                    &s6_pose(robot, i, settings, b, levers[i]),
                    &zero,
                )
                .map(|t| t[2])
            };
            if z_at(hi)? > z_target {
                matched = false;
                break;
            }
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if z_at(mid)? > z_target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            backs[i] = 0.5 * (lo + hi);
            common_tips[i] = tip_mm(
                &solver,
                robot,
                &s6_pose(robot, i, settings, backs[i], levers[i]),
                &zero,
            )?;
        }
        let y_sensor = common_tips
            .iter()
            .map(|t| t[1])
            .fold(f64::INFINITY, f64::min)
            - settings.gap_mm;
        let gaps_ok = common_tips.iter().all(|t| {
            let g = t[1] - y_sensor;
            (gmin..=gmax).contains(&g)
        });
        if matched && gaps_ok {
            common = true;
            tips = common_tips;
            for p in poses.iter_mut() {
                p.position_mm = [0.0, y_sensor, z_target];
            }
        } else {
            backs = vec![0.0; n];
            let spread = common_tips.iter().map(|t| t[1]).fold(f64::MIN, f64::max)
                - common_tips
                    .iter()
                    .map(|t| t[1])
                    .fold(f64::INFINITY, f64::min);
            notes.push(format!(
                "one sensor pose cannot serve every tube (their home tips differ by {spread:.1} mm in y at equal reach, the {} sensor needs a gap of {gmin}-{gmax} mm): re-place the sensor before each tube as planned",
                settings.sensor
            ));
            for i in 0..n {
                poses[i].position_mm = [0.0, tips[i][1] - settings.gap_mm, tips[i][2]];
            }
        }
    }
    let mut tubes = Vec::with_capacity(n);
    for i in 0..n {
        let beta = s6_pose(robot, i, settings, backs[i], levers[i]);
        let mut half = SensorDefaults::for_kind(settings.sensor)
            .half_range_deg
            .min(settings.limits.alpha_limit_deg - settings.home_uncertainty_deg);
        if half < 20.0 {
            return Err(WorkflowError::Plan(format!(
                "the rotation limit ±{}° leaves no room for a sweep of at least ±20° around a home known to ±{}°",
                settings.limits.alpha_limit_deg, settings.home_uncertainty_deg
            )));
        }
        // Shrink the sweep until it is clear of snapping over the whole
        // range the tube may really turn through.
        let (sv, radius) = loop {
            let reach = half + settings.home_uncertainty_deg;
            let path: Vec<Joints> = (-(reach.ceil() as i64)..=(reach.ceil() as i64))
                .map(|k| {
                    let mut a = vec![0.0; n];
                    a[i] = k as f64;
                    Joints::from_deg_mm(&a, &beta)
                })
                .collect();
            let report = follow_path(&solver, robot, &path)?;
            let sv = report
                .points
                .iter()
                .map(|p| p.min_singular_value)
                .fold(f64::INFINITY, f64::min);
            if report.jumps.is_empty() && sv > 0.05 {
                // Chord between the sweep's ends: 2 r sin(reach).
                let (a, b) = (
                    &report.points[0].solution.tip_m,
                    &report.points[report.points.len() - 1].solution.tip_m,
                );
                let r = (b - a).norm() * 1e3 / (2.0 * reach.to_radians().sin()).max(1e-9);
                break (sv, r);
            }
            half -= 10.0;
            if half < 20.0 {
                return Err(WorkflowError::Plan(format!(
                    "tube {}: no sweep of at least ±20° is clear of snapping in its S-6 pose",
                    i + 1
                )));
            }
        };
        let gap = if settings.sensor == SensorKind::Em {
            0.0
        } else {
            tips[i][1] - poses[i].position_mm[1]
        };
        tubes.push(TubePlan {
            tube: i + 1,
            beta_mm: beta,
            alpha_start_deg: -half,
            alpha_end_deg: half,
            sensor_pose: poses[i],
            tip_home_mm: tips[i],
            tip_radius_mm: radius,
            gap_mm: gap,
            min_singular_value: sv,
        });
    }
    Ok(Plan {
        sensor: settings.sensor,
        common_sensor_pose: common,
        retract_beta_mm: retract,
        tubes,
        notes,
    })
}

impl Plan {
    /// Refuses a plan whose sweeps or poses leave the joint limits or the
    /// robot's translation constraints: nothing is commanded before this passes.
    pub fn check(&self, robot: &Robot, limits: &JointLimits) -> Result<(), WorkflowError> {
        let n = robot.len();
        if self.tubes.len() != n || self.retract_beta_mm.len() != n {
            return Err(WorkflowError::Plan(format!(
                "the plan covers {} tubes, the robot has {n}",
                self.tubes.len()
            )));
        }
        robot.check_joints(&Joints::from_deg_mm(&vec![0.0; n], &self.retract_beta_mm))?;
        for t in &self.tubes {
            for a in [t.alpha_start_deg, t.alpha_end_deg] {
                if !a.is_finite() || a.abs() > limits.alpha_limit_deg {
                    return Err(WorkflowError::Plan(format!(
                        "tube {}: the planned sweep {:.1}°..{:.1}° leaves the rotation limit ±{}°",
                        t.tube, t.alpha_start_deg, t.alpha_end_deg, limits.alpha_limit_deg
                    )));
                }
            }
            if t.alpha_start_deg >= t.alpha_end_deg {
                return Err(WorkflowError::Plan(format!(
                    "tube {}: the sweep must run from a lower to a higher angle",
                    t.tube
                )));
            }
            robot
                .check_joints(&Joints::from_deg_mm(&vec![0.0; n], &t.beta_mm))
                .map_err(|source| WorkflowError::InfeasiblePose {
                    pose: format!("tube {}: the planned S-6 pose", t.tube),
                    source,
                })?;
        }
        Ok(())
    }
}
