//! The plant interface the control loop drives: the simulator or the real MCU.
//!
//! Both calls are non-blocking by contract. A backend that talks to hardware
//! runs its I/O on its own task and hands the loop the latest sample it has
//! (with its age, so the supervisor can spot stale data); it queues commands
//! without waiting for the wire. The loop never awaits a backend.

use crate::actions::Actuation;
use serde::Serialize;
use std::fmt;

/// The latest temperature measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub temp_c: f64,
    /// Raw ADC value behind it, when the backend knows it.
    pub adc_counts: Option<u32>,
    /// Seconds since the sample was taken.
    pub age_s: f64,
    /// The actuation the device says is in force, when it reports one (the
    /// framed MCU protocol does; the simulator and the minimal protocol do not).
    pub applied: Option<Actuation>,
}

pub use crate::safety::DeviceReport;

/// Ground truth only a simulator has; goes into recordings as extra columns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimTruth {
    pub true_temp_c: f64,
    pub ambient_c: f64,
}

/// Which kind of plant sits behind the backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    Sim,
    Serial,
    /// A plant in another process, in lockstep over its stdin/stdout (eval only).
    External,
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BackendKind::Sim => "sim",
            BackendKind::Serial => "serial",
            BackendKind::External => "external",
        })
    }
}

/// A backend that cannot deliver.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BackendError {
    #[error("backend disconnected: {0}")]
    Disconnected(String),
    #[error("backend cannot execute {0}")]
    Unsupported(String),
}

/// A controllable thermal plant.
pub trait Backend: Send {
    fn kind(&self) -> BackendKind;

    /// The latest sample at engine time `t_s` (seconds since the engine
    /// started). A simulator advances its physics to `t_s` first; hardware
    /// ignores `t_s` and returns what arrived last. `Ok(None)`: nothing yet.
    fn poll(&mut self, t_s: f64) -> Result<Option<Sample>, BackendError>;

    /// Apply an actuation from now until the next call.
    fn actuate(&mut self, actuation: Actuation) -> Result<(), BackendError>;

    /// What the device reported since the last call (drained). Hardware only.
    fn device_reports(&mut self) -> Vec<DeviceReport> {
        Vec::new()
    }

    /// Why latched faults must not be cleared now (the link is down, the
    /// latest sample is missing, stale or invalid, the device still reports a
    /// fault), if so. A clear is only accepted while the backend is healthy,
    /// so a fault can never be cleared "in advance" of a reconnect.
    fn clear_blocker(&self) -> Option<String> {
        None
    }

    /// Simulation ground truth, if this is a simulator.
    fn truth(&self) -> Option<SimTruth> {
        None
    }

    /// Why the backend cannot go on at all (an external plant that exited or
    /// broke the protocol); offline runs end with this error. Hardware never
    /// reports one: a lost MCU is a fault the supervisor handles.
    fn failure(&self) -> Option<String> {
        None
    }
}
