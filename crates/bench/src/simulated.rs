//! The workflow on the simulated bench: one call from robot and bench
//! settings to a finished session folder.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use ctcr_model::Robot;
use ctcr_sim::bench::{
    BenchConfig, SensorPose, SimActuators, SimClock, SimSensor, World, WorldRef,
};

use ctcr_workflow::session::{SessionInfo, SessionResult, SimulationInfo};
use ctcr_workflow::{
    plan, run, Bench, JointLimits, MotionSettings, Operator, Plan, PlanSettings, RunSpec, Step,
    TubePlan, WorkflowError,
};

/// Planner settings for a simulated bench.
pub fn plan_settings(cfg: &BenchConfig) -> PlanSettings {
    PlanSettings {
        sensor: cfg.sensor,
        gap_mm: cfg.gap(),
        home_uncertainty_deg: cfg.home_spread_deg,
        limits: limits(cfg),
        em_reference_mm: [0.0, cfg.em_reference_y_mm, 0.0],
        retract_end_mm: 5.0,
        fixed_sensor_pose_mm: cfg.sensor_pose_mm,
    }
}

/// Joint limits of a simulated bench.
pub fn limits(cfg: &BenchConfig) -> JointLimits {
    JointLimits {
        alpha_limit_deg: cfg.alpha_limit_deg,
    }
}

/// The simulated operator: places the simulated sensor where the plan says.
struct SimOperator(WorldRef);

impl Operator for SimOperator {
    fn place_sensor(&mut self, _tube: usize, tp: &TubePlan) -> Result<(), WorkflowError> {
        self.0.borrow_mut().place_sensor(tp.sensor_pose);
        Ok(())
    }
}

/// Runs the whole workflow on the simulated bench, writing the session to `dir`.
#[allow(clippy::too_many_arguments)]
pub fn run_simulated(
    robot: &Robot,
    robot_toml: &str,
    cfg: &BenchConfig,
    bench_toml: Option<String>,
    the_plan: Option<Plan>,
    dir: &Path,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<SessionResult, WorkflowError> {
    let the_plan = match the_plan {
        Some(p) => p,
        None => plan(robot, &plan_settings(cfg))?,
    };
    let start_pose = the_plan.retract_beta_mm.clone();
    let first_pose = the_plan
        .tubes
        .first()
        .map(|t| t.sensor_pose)
        .unwrap_or(SensorPose {
            position_mm: [0.0; 3],
        });
    let world = World::new(robot.clone(), cfg.clone(), &start_pose, first_pose)
        .map_err(|e| WorkflowError::Plan(e.to_string()))?;
    let truth = world.borrow().true_home_deg().to_vec();
    let info = SessionInfo {
        software_version: env!("CARGO_PKG_VERSION").to_string(),
        sensor: cfg.sensor,
        signal_delay_s: 0.0,
        magnet_mm: [5.0, 1.5, 4.0],
        robot_toml: robot_toml.to_string(),
        bench_toml,
        plan: the_plan.clone(),
        simulation: Some(SimulationInfo {
            seed: cfg.seed,
            true_home_deg: truth,
        }),
    };
    let motion = MotionSettings {
        rotation_speed_deg_s: cfg.rotation_speed_deg_s,
        translation_speed_mm_s: cfg.translation_speed_mm_s,
        encoder_period_s: cfg.encoder_period_s,
        ..MotionSettings::default()
    };
    let mut actuators = SimActuators(world.clone());
    let mut sensor = SimSensor(world.clone());
    let clock = SimClock(world.clone());
    let mut operator = SimOperator(world.clone());
    let mut bench = Bench {
        actuators: &mut actuators,
        sensor: &mut sensor,
        clock: &clock,
        operator: &mut operator,
    };
    let spec = RunSpec {
        robot,
        plan: &the_plan,
        limits: &limits(cfg),
        motion: &motion,
        dir,
        info: &info,
    };
    run(&spec, &mut bench, stop, progress)
}
