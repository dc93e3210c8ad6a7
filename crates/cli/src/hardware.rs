//! `ctcr run` on a real bench (or on the protocol emulators): the operator
//! at the terminal, confirmation before the first motion.

use std::sync::atomic::AtomicBool;

use ctcr_bench::Session;
use ctcr_workflow::{SessionResult, Step, WorkflowError};

use crate::Failure;

/// Runs the session on the bench's drivers.
pub fn run(
    _session: &Session,
    _yes: bool,
    _stop: &AtomicBool,
    _progress: &mut dyn FnMut(&Step),
) -> Result<Result<SessionResult, WorkflowError>, Failure> {
    Err(Failure::input("the real bench is being wired"))
}
