//! The bench described by `bench.toml`, in the manner of ros2_control:
//! each device's implementation (the simulated bench, a real driver) is
//! chosen by configuration ([`config`]), and the workflow runs on whatever
//! was chosen. The simulated world can also run in real time behind the
//! protocol emulators ([`realtime`]), so the real drivers are exercised
//! end to end without hardware.

pub mod align;
pub mod config;
pub mod emulator;
pub mod hardware;
pub mod realtime;
pub mod session;
pub mod simulated;

pub use config::{ActuatorsChoice, BenchFile, OperatorChoice, SensorChoice, WorkflowTable};
pub use session::Session;

/// Errors of building or running a bench.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// `bench.toml` is not usable.
    #[error("bench file: {0}")]
    Config(String),
    /// `[operator] driver = "emulator"` without the emulator's address.
    #[error("bench file: [operator] driver = \"emulator\" needs address = \"127.0.0.1:PORT\"")]
    EmulatorAddressMissing,
    /// A device failed while connecting.
    #[error(transparent)]
    Device(#[from] ctcr_devices::DeviceError),
    /// The workflow failed.
    #[error(transparent)]
    Workflow(#[from] ctcr_workflow::WorkflowError),
    /// The simulated world could not be built.
    #[error(transparent)]
    Sim(#[from] ctcr_sim::SimError),
}
