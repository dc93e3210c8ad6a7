//! The workflow on the simulated bench: one call from a [`Session`] to a
//! finished session folder.

use std::sync::atomic::AtomicBool;

use ctcr_devices::SensorPose;
use ctcr_sim::bench::{SimActuators, SimClock, SimSensor, World, WorldRef};
use ctcr_workflow::session::{SessionResult, SimulationInfo};
use ctcr_workflow::{run, Bench, Operator, RunSpec, Step, TubePlan, WorkflowError};

use crate::session::{limits, max_rounds, motion};
use crate::Session;

pub use crate::session::plan_settings;

/// The simulated operator: places the simulated sensor where the plan says.
struct SimOperator(WorldRef);

impl Operator for SimOperator {
    fn place_sensor(&mut self, _tube: usize, tp: &TubePlan) -> Result<(), WorkflowError> {
        self.0.borrow_mut().place_sensor(tp.sensor_pose);
        Ok(())
    }
}

/// Runs the whole workflow on the simulated bench (the session's
/// `bench.sim` settings), writing the session to its folder.
pub fn run_simulated(
    session: &Session,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<SessionResult, WorkflowError> {
    let cfg = &session.bench.sim;
    let the_plan = session.plan().map_err(|e| match e {
        crate::BenchError::Workflow(w) => w,
        other => WorkflowError::Plan(other.to_string()),
    })?;
    let start_pose = the_plan.retract_beta_mm.clone();
    let first_pose = the_plan
        .tubes
        .first()
        .map(|t| t.sensor_pose)
        .unwrap_or(SensorPose {
            position_mm: [0.0; 3],
        });
    let world = World::new(session.robot.clone(), cfg.clone(), &start_pose, first_pose)
        .map_err(|e| WorkflowError::Plan(e.to_string()))?;
    let truth = world.borrow().true_home_deg().to_vec();
    let mut info = session.info(&the_plan);
    info.simulation = Some(SimulationInfo {
        seed: cfg.seed,
        true_home_deg: truth,
    });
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
        robot: &session.robot,
        plan: &the_plan,
        limits: &limits(cfg),
        motion: &motion(&session.bench),
        max_rounds: max_rounds(&session.bench),
        dir: &session.dir,
        info: &info,
        resume: session.resume,
    };
    run(&spec, &mut bench, stop, progress)
}
