//! What the control loop publishes: one sample per tick, plus events.

use crate::actions::Action;
use crate::control::ControllerKind;
use crate::experiment::ExperimentProgress;
use crate::safety::Fault;
use serde::Serialize;

/// The loop's mode, as the API reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum EngineState {
    /// No setpoint: heater off, fan until cool.
    Idle,
    /// Holding a setpoint.
    Regulating,
    /// A latched fault holds the safe state.
    Fault,
}

/// One control tick, as published on the telemetry channels.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TelemetrySample {
    /// Engine seconds since start (plant time for a simulator).
    pub t_s: f64,
    /// °C; `null` while idle or during an open-loop experiment step.
    pub setpoint_c: Option<f64>,
    /// Measured temperature; non-finite on a sensor fault (null in JSON).
    pub temp_c: f64,
    /// 0–10: PWM 0–100 %, 11: fan on.
    #[schema(value_type = u8)]
    pub action: Action,
    /// Heater PWM duty applied after this sample, %.
    pub duty_pct: f64,
    /// Fan on after this sample.
    pub fan: bool,
    /// The controller that decided.
    pub controller: ControllerKind,
    /// `idle`, `regulating` or `fault`.
    pub state: EngineState,
    /// Wall time from the start of the tick until the command was handed to the backend.
    pub tick_latency_s: f64,
    /// How late the tick started against its schedule (jitter); 0 in lockstep.
    pub tick_lateness_s: f64,
    /// Latched faults (empty unless `state` is `fault`).
    pub faults: Vec<Fault>,
    /// The spring this sample is of (`[[springs]]` name; `default` with one spring).
    pub spring: String,
    /// The identification experiment this spring is playing (`PUT
    /// /springs/{name}/experiment`, `smagrip run --schedule`): its step and time; `null` otherwise.
    pub experiment: Option<ExperimentProgress>,
    /// The engine's number of the run this tick belongs to (internal: the
    /// recorder maps it to the database's run id).
    #[serde(skip)]
    #[schema(ignore)]
    pub run: Option<u64>,
}

/// Everything on the broadcast channel.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum EngineEvent {
    Sample(TelemetrySample),
    SetpointChanged {
        t_s: f64,
        /// The spring whose setpoint changed (one event per spring).
        spring: String,
        setpoint_c: Option<f64>,
    },
    ControllerChanged {
        t_s: f64,
        spring: String,
        controller: ControllerKind,
    },
    Fault {
        fault: Fault,
    },
    FaultsCleared {
        t_s: f64,
        cleared: usize,
    },
}
