//! The workflow on the simulated bench: one call from a [`Session`] to a
//! finished session folder.

use std::sync::atomic::AtomicBool;

use ctcr_model::Robot;
use ctcr_sim::bench::{SimActuators, SimClock, SimSensor, World, WorldRef};
use ctcr_workflow::session::{SessionResult, SimulationInfo};
use ctcr_workflow::{run, Bench, Operator, RunSpec, Step, TubePlan, WorkflowError};

use crate::session::{
    aligned_sensor_pose, completed_rounds, level2_phase, limits, max_rounds, motion, true_robot,
};
use crate::Session;

pub use crate::session::plan_settings;

/// The simulated operator: places the simulated sensor where the plan
/// says, lined up with the actual tip when the world's robot differs from
/// the planned one.
struct SimOperator {
    world: WorldRef,
    planned: Robot,
}

impl Operator for SimOperator {
    fn place_sensor(&mut self, _tube: usize, tp: &TubePlan) -> Result<(), WorkflowError> {
        let mut w = self.world.borrow_mut();
        let pose = aligned_sensor_pose(&self.planned, w.robot(), w.config().sensor, tp);
        w.place_sensor(pose);
        Ok(())
    }
}

/// The simulated bench's devices on one world.
pub struct SimulatedDevices {
    world: WorldRef,
    actuators: SimActuators,
    sensor: SimSensor,
    clock: SimClock,
    operator: SimOperator,
}

impl SimulatedDevices {
    /// A world for `session`'s robot and settings, at the plan's S-5 pose
    /// with the sensor where the plan puts it for the first tube.
    pub fn new(session: &Session, the_plan: &ctcr_workflow::Plan) -> Result<Self, WorkflowError> {
        let world = World::new(
            true_robot(&session.robot, &session.bench.sim),
            session.bench.sim.clone(),
            &the_plan.retract_beta_mm,
            the_plan.first_sensor_pose(),
        )
        .map_err(|e| WorkflowError::World(Box::new(e)))?;
        Ok(Self {
            actuators: SimActuators(world.clone()),
            sensor: SimSensor(world.clone()),
            clock: SimClock(world.clone()),
            operator: SimOperator {
                world: world.clone(),
                planned: session.robot.clone(),
            },
            world,
        })
    }

    /// The true homes (deg).
    pub fn true_home_deg(&self) -> Vec<f64> {
        self.world.borrow().true_home_deg().to_vec()
    }

    /// The devices as the workflow's bench.
    pub fn bench(&mut self) -> Bench<'_> {
        Bench {
            actuators: &mut self.actuators,
            sensor: &mut self.sensor,
            clock: &self.clock,
            operator: &mut self.operator,
        }
    }
}

/// The session's plan, as a workflow error if it cannot be made.
pub(crate) fn plan_of(session: &Session) -> Result<ctcr_workflow::Plan, WorkflowError> {
    session.plan().map_err(|e| match e {
        crate::BenchError::Workflow(w) => w,
        other => WorkflowError::PlanSettings(Box::new(other)),
    })
}

/// Runs the whole workflow on the simulated bench (the session's
/// `bench.sim` settings), writing the session to its folder.
pub fn run_simulated(
    session: &Session,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Step),
) -> Result<SessionResult, WorkflowError> {
    let cfg = &session.bench.sim;
    let the_plan = plan_of(session)?;
    let mut devices = SimulatedDevices::new(session, &the_plan)?;
    let mut info = session.info(&the_plan);
    info.simulation = Some(SimulationInfo {
        seed: cfg.seed,
        true_home_deg: devices.true_home_deg(),
        true_robot_seed: cfg.true_robot_seed,
    });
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
    let mut result = match completed_rounds(session, &info)? {
        Some(done) => done,
        None => run(&spec, &mut devices.bench(), stop, progress)?,
    };
    let truth = devices.world.borrow().robot().clone();
    let truth = (truth != session.robot).then_some(truth);
    level2_phase(
        session,
        &mut result,
        &the_plan,
        &mut devices.bench(),
        stop,
        progress,
        truth.as_ref(),
    )?;
    Ok(result)
}
