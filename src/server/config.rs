//! `smagrip serve` configuration: defaults < TOML file (`--config`) <
//! environment (`SMAGRIP_*`) < flags. The CLI applies the last two.

use crate::control::{ControllerKind, ControllerSettings};
use crate::safety::SafetyConfig;
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::PathBuf;

/// Which plant the daemon drives.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum BackendChoice {
    Sim,
    Serial,
}

/// Source of grasp verdicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum VerdictChoice {
    Model,
    Observer,
}

/// One spring of the gripper (`[[springs]]`): its own plant, controller,
/// supervisor and MCU channel. Unset fields take the top-level setting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SpringConfig {
    /// Name in the API (`/api/v1/springs/{name}`), metrics (`spring` label), recordings and
    /// faults: 1–32 characters of `a-z`, `0-9`, `_`, `-`, e.g. `left`, `right`.
    pub name: String,
    /// This spring's plant file (default: the top-level `plant`).
    #[serde(default)]
    #[schema(value_type = Option<String>)]
    pub plant: Option<PathBuf>,
    /// This spring's controller at start (default: the top-level `controller`).
    #[serde(default)]
    #[schema(inline)]
    pub controller: Option<ControllerKind>,
    /// This spring's DQN model (default: the top-level `model`).
    #[serde(default)]
    #[schema(value_type = Option<String>)]
    pub model: Option<PathBuf>,
    /// Its heater/fan/thermistor channel on the MCU (serial backend; default: its position in
    /// the list, from 0).
    #[serde(default)]
    pub channel: Option<u32>,
    /// Seed of its simulated sensor noise (default: the top-level `seed` + its position).
    #[serde(default)]
    pub seed: Option<u64>,
}

/// Most springs one daemon drives (each is a control core on the one control thread).
pub const MAX_SPRINGS: usize = 8;

/// A spring with every default filled in.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedSpring {
    pub name: String,
    pub plant: Option<PathBuf>,
    pub controller: ControllerKind,
    pub model: Option<PathBuf>,
    pub channel: u32,
    pub seed: u64,
}

/// `smagrip serve`'s settings: every field is optional in the file (defaults
/// below); docs/config.md is generated from these comments (`smagrip reference config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ServeConfig {
    /// Address to listen on, `HOST:PORT`; off loopback a token is required.
    #[schema(value_type = String)]
    pub listen: SocketAddr,
    /// SQLite database and the daemon's lock; one daemon per directory.
    #[schema(value_type = String)]
    pub data_dir: PathBuf,
    /// Bearer token for mutating endpoints and the WebSocket; required off loopback.
    pub token: Option<String>,
    /// Allowed CORS origins; empty = no CORS headers, `["*"]` = any origin.
    /// Pages from these origins (besides the daemon's own) may also change
    /// things and open the WebSocket (docs/api.md, Security).
    pub cors_origins: Vec<String>,
    /// Host names the daemon answers to, besides IP addresses and loopback
    /// names (`localhost`, `*.localhost`), e.g. `["gripper-lab.local"]`; `["*"]`
    /// = any (turns off the DNS-rebinding defence).
    pub allowed_hosts: Vec<String>,
    /// Most simultaneous HTTP connections; when full, the connection that has
    /// waited longest without a request in progress is closed for the new one.
    pub max_connections: usize,
    /// A request's headers must arrive within this time of its first byte (slowloris).
    pub header_timeout_s: f64,
    /// A keep-alive connection with no request in progress is closed after this time.
    pub idle_timeout_s: f64,
    /// Most simultaneous telemetry WebSocket clients (503 beyond).
    pub max_websocket_clients: usize,
    /// `sim` (the simulated plant) or `serial` (the MCU; implied by `serial_port`).
    #[schema(inline)]
    pub backend: BackendChoice,
    /// Serial device of the MCU (serial backend), e.g. /dev/ttyACM0.
    #[schema(value_type = Option<String>)]
    pub serial_port: Option<PathBuf>,
    /// Baud rate of the MCU link.
    pub serial_baud: u32,
    /// `framed` (proto/mcu.proto) or `minimal` (the paper's text lines).
    #[schema(inline)]
    pub serial_protocol: crate::engine::serial_backend::SerialProtocol,
    /// Simulated plant acceleration: engine seconds per wall second (sim only; 1 on hardware).
    pub speed: f64,
    /// Control period, s (the paper's 0.5 s).
    pub period_s: f64,
    /// Seed of the simulated plant's sensor noise.
    pub seed: u64,
    /// Plant file (TOML, docs/plant.md): what the simulator, the MPC and the emulator model; default: the nominal plant.
    #[schema(value_type = Option<String>)]
    pub plant: Option<PathBuf>,
    /// DQN model (ONNX with its card); default: the embedded models/dqn.onnx.
    #[schema(value_type = Option<String>)]
    pub model: Option<PathBuf>,
    /// Controller at start: `dqn`, `mpc`, `pid` or `bangbang` (falls back to PID when the model cannot be loaded).
    #[schema(inline)]
    pub controller: ControllerKind,
    /// Lowest setpoint the API accepts, °C (inside the safety envelope).
    pub setpoint_min_c: f64,
    /// Highest setpoint the API accepts, °C (below `safety.max_temp_c`).
    pub setpoint_max_c: f64,
    /// Window of the rolling steady-state-error and switching-rate metrics.
    pub metrics_window_s: f64,
    /// How much telemetry `GET /api/v1/telemetry` can return.
    pub telemetry_history_s: f64,
    /// A request that takes longer is answered 408 (long-polls get `wait_s` on top).
    pub request_timeout_s: f64,
    /// Largest request body (413 beyond).
    pub body_limit_bytes: usize,
    /// Where grasp verdicts come from: `model` (the simulated grasp model;
    /// sim only) or `observer` (`POST …/verdict` from a person, camera or scale
    /// script — the only choice on hardware).
    #[schema(inline)]
    pub grasp_verdicts: VerdictChoice,
    /// How long a grasp job waits for an observer's verdict.
    pub grasp_verdict_timeout_s: f64,
    /// How long a grasp attempt waits for the spring to reach its temperature.
    pub grasp_settle_timeout_s: f64,
    /// Most grasp jobs waiting to run (429 beyond).
    pub max_queued_jobs: usize,
    /// Once a grasp job holds its object: `idle` (heater off, the object is
    /// released) or `hold` (the grasp temperature is kept until `DELETE
    /// /setpoint`). A job's `after_job` overrides it. Failed or cancelled jobs
    /// always return to idle.
    #[schema(inline)]
    pub after_job: super::jobs::AfterJob,
    /// Cap on the database file (SQLite `max_page_count`); beyond it writes fail
    /// like a full disk: loudly (`/readyz`, metrics, an event). `None`: no cap.
    pub store_max_bytes: Option<u64>,
    /// SCHED_FIFO priority of the control thread (0: normal scheduler).
    pub realtime_priority: i32,
    /// Serve the dashboard from this directory (e.g. web/dist) instead of the
    /// copy embedded in the binary: for developing the page (docs/dashboard.md).
    #[schema(value_type = Option<String>)]
    pub web_dir: Option<PathBuf>,
    /// The supervisor's limits (independent of the controller).
    pub safety: SafetyConfig,
    /// Tuning of each controller.
    pub controllers: ControllerSettings,
    /// The gripper's springs, in channel order (`[[springs]]` tables). Empty: one spring named
    /// `default` with the top-level `plant`, `controller` and `model` (a one-spring setup).
    pub springs: Vec<SpringConfig>,
    /// How far one spring's fault reaches: `gripper` (every spring goes safe; default) or
    /// `spring` (only that one).
    #[schema(inline)]
    pub fault_scope: crate::engine::FaultScope,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], 8080)),
            data_dir: PathBuf::from("data"),
            token: None,
            cors_origins: Vec::new(),
            allowed_hosts: Vec::new(),
            max_connections: 256,
            header_timeout_s: 10.0,
            idle_timeout_s: 60.0,
            max_websocket_clients: 32,
            backend: BackendChoice::Sim,
            serial_port: None,
            serial_baud: 115_200,
            serial_protocol: crate::engine::serial_backend::SerialProtocol::Framed,
            speed: 1.0,
            period_s: 0.5,
            seed: 1,
            plant: None,
            model: None,
            controller: ControllerKind::Dqn,
            setpoint_min_c: 30.0,
            setpoint_max_c: 75.0,
            metrics_window_s: 60.0,
            telemetry_history_s: 900.0,
            request_timeout_s: 10.0,
            body_limit_bytes: 16 * 1024,
            grasp_verdicts: VerdictChoice::Model,
            grasp_verdict_timeout_s: 120.0,
            grasp_settle_timeout_s: 180.0,
            max_queued_jobs: 100,
            after_job: super::jobs::AfterJob::Idle,
            store_max_bytes: None,
            realtime_priority: 10,
            web_dir: None,
            safety: SafetyConfig::default(),
            controllers: ControllerSettings::default(),
            springs: Vec::new(),
            fault_scope: crate::engine::FaultScope::Gripper,
        }
    }
}

/// A configuration the daemon refuses to start with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error(
        "refusing to listen on {0} without an API token: anyone on that network could heat the spring. Set `token` in the config file, SMAGRIP_TOKEN or --token, or listen on 127.0.0.1"
    )]
    NoTokenOffLoopback(SocketAddr),
    #[error("--speed {0} is only for the simulated plant; real hardware runs in real time")]
    SpeedOnHardware(f64),
    #[error("`{field}` is invalid: {reason}")]
    Invalid { field: &'static str, reason: String },
}

impl ServeConfig {
    /// The springs with every default filled in (one named `default` when none are configured).
    pub fn resolved_springs(&self) -> Vec<ResolvedSpring> {
        if self.springs.is_empty() {
            return vec![ResolvedSpring {
                name: crate::safety::DEFAULT_SPRING.to_owned(),
                plant: self.plant.clone(),
                controller: self.controller,
                model: self.model.clone(),
                channel: 0,
                seed: self.seed,
            }];
        }
        self.springs
            .iter()
            .enumerate()
            .map(|(i, s)| ResolvedSpring {
                name: s.name.clone(),
                plant: s.plant.clone().or_else(|| self.plant.clone()),
                controller: s.controller.unwrap_or(self.controller),
                model: s.model.clone().or_else(|| self.model.clone()),
                channel: s.channel.unwrap_or(i as u32),
                seed: s.seed.unwrap_or(self.seed.wrapping_add(i as u64)),
            })
            .collect()
    }

    fn validate_springs(&self) -> Result<(), ConfigError> {
        let invalid = |reason: String| {
            Err(ConfigError::Invalid {
                field: "springs",
                reason,
            })
        };
        if self.springs.len() > MAX_SPRINGS {
            return invalid(format!(
                "{} springs; one daemon drives at most {MAX_SPRINGS}",
                self.springs.len()
            ));
        }
        let springs = self.resolved_springs();
        for (i, s) in springs.iter().enumerate() {
            let ok_char =
                |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-';
            if s.name.is_empty() || s.name.len() > 32 || !s.name.chars().all(ok_char) {
                return invalid(format!(
                    "spring name {:?} must be 1–32 characters of a-z, 0-9, `_` and `-`",
                    s.name
                ));
            }
            if springs[..i].iter().any(|o| o.name == s.name) {
                return invalid(format!("two springs are named {:?}", s.name));
            }
            if let Some(o) = springs[..i].iter().find(|o| o.channel == s.channel) {
                return invalid(format!(
                    "springs {:?} and {:?} are both on MCU channel {}",
                    o.name, s.name, s.channel
                ));
            }
            if let Some(p) = s.plant.as_deref().filter(|p| !p.is_file()) {
                return invalid(format!(
                    "spring {:?}: plant file {} does not exist",
                    s.name,
                    p.display()
                ));
            }
        }
        if self.backend == BackendChoice::Serial
            && self.serial_protocol == crate::engine::serial_backend::SerialProtocol::Minimal
            && springs.len() > 1
        {
            return invalid(format!(
                "the minimal text protocol carries one spring; {} are configured: use serial_protocol = \"framed\" (protocol v2)",
                springs.len()
            ));
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_springs()?;
        if !self.listen.ip().is_loopback() && self.token.is_none() {
            return Err(ConfigError::NoTokenOffLoopback(self.listen));
        }
        if self.backend == BackendChoice::Serial && self.speed != 1.0 {
            return Err(ConfigError::SpeedOnHardware(self.speed));
        }
        let invalid = |field, reason: String| Err(ConfigError::Invalid { field, reason });
        if let Err(reason) = self.controllers.validate() {
            return invalid("controllers", reason);
        }
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 1000.0) {
            return invalid("speed", format!("{} is outside (0, 1000]", self.speed));
        }
        if !(0.01..=10.0).contains(&self.period_s) {
            return invalid(
                "period_s",
                format!("{} is outside 0.01–10 s", self.period_s),
            );
        }
        let (lo, hi) = (self.safety.min_temp_c, self.safety.max_temp_c);
        if !(self.setpoint_min_c < self.setpoint_max_c
            && self.setpoint_min_c >= lo
            && self.setpoint_max_c <= hi)
        {
            return invalid(
                "setpoint_min_c/setpoint_max_c",
                format!(
                    "{}–{} °C must be a range inside the safety envelope {lo}–{hi} °C",
                    self.setpoint_min_c, self.setpoint_max_c
                ),
            );
        }
        if self.backend == BackendChoice::Sim && self.serial_port.is_some() {
            return invalid(
                "serial_port",
                "a serial port is set but backend = sim: set backend = serial (SMAGRIP_BACKEND / --backend) or drop the port".into(),
            );
        }
        if self.backend == BackendChoice::Serial && self.serial_port.is_none() {
            return invalid(
                "serial_port",
                "the serial backend needs serial_port (--serial-port PATH)".into(),
            );
        }
        if self.backend == BackendChoice::Serial && self.grasp_verdicts == VerdictChoice::Model {
            return invalid(
                "grasp_verdicts",
                "the grasp model only knows the simulated plant; on hardware set grasp_verdicts = \"observer\"".into(),
            );
        }
        if let Some(dir) = self.web_dir.as_deref().filter(|d| !d.is_dir()) {
            return invalid("web_dir", format!("{} is not a directory", dir.display()));
        }
        if let Some(t) = &self.token {
            if t.trim().is_empty() {
                return invalid(
                    "token",
                    "is blank: set a real token (e.g. `openssl rand -hex 32`) or leave it unset"
                        .into(),
                );
            }
            if t.trim() != t {
                return invalid(
                    "token",
                    "has leading or trailing whitespace (a stray newline from a secret file?)"
                        .into(),
                );
            }
        }
        for (field, v) in [
            ("max_connections", self.max_connections),
            ("max_websocket_clients", self.max_websocket_clients),
            ("max_queued_jobs", self.max_queued_jobs),
        ] {
            if v == 0 {
                return invalid(field, "must be at least 1".into());
            }
        }
        if self.max_websocket_clients >= self.max_connections {
            return invalid(
                "max_websocket_clients",
                format!(
                    "{} leaves no connection for the API under max_connections {}",
                    self.max_websocket_clients, self.max_connections
                ),
            );
        }
        for (field, v) in [
            ("header_timeout_s", self.header_timeout_s),
            ("idle_timeout_s", self.idle_timeout_s),
            ("request_timeout_s", self.request_timeout_s),
        ] {
            if !(v.is_finite() && (0.1..=3600.0).contains(&v)) {
                return invalid(field, format!("{v} is outside 0.1–3600 s"));
            }
        }
        if let Some(b) = self.store_max_bytes
            && b < 64 * 1024
        {
            return invalid(
                "store_max_bytes",
                format!("{b} is below 64 KiB: the daemon could not record a single run"),
            );
        }
        if self.body_limit_bytes < 256 {
            return invalid(
                "body_limit_bytes",
                format!("{} is too small", self.body_limit_bytes),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controller_tuning_out_of_range_is_refused_naming_the_field() {
        let mut c = ServeConfig::default();
        c.controllers.dqn.integral_limit_c = 9.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("`controllers`") && e.contains("dqn.integral_limit_c = 9"),
            "{e}"
        );
        let mut c = ServeConfig::default();
        c.controllers.mpc.horizon_s = 0.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("mpc.horizon_s"), "{e}");
    }

    #[test]
    fn defaults_are_valid_and_off_loopback_needs_a_token() {
        let mut c = ServeConfig::default();
        c.validate().unwrap();
        c.listen = "0.0.0.0:8080".parse().unwrap();
        assert!(matches!(
            c.validate(),
            Err(ConfigError::NoTokenOffLoopback(_))
        ));
        c.token = Some("s3cret".into());
        c.validate().unwrap();
        for blank in ["", "  ", "\n"] {
            c.token = Some(blank.into());
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("token") && e.contains("blank"), "{e}");
        }
        c.token = Some("s3cret\n".into());
        assert!(c.validate().unwrap_err().to_string().contains("whitespace"));
    }

    #[test]
    fn speed_is_refused_for_hardware_and_ranges_are_checked() {
        let c = ServeConfig {
            backend: BackendChoice::Serial,
            speed: 10.0,
            ..ServeConfig::default()
        };
        assert!(matches!(c.validate(), Err(ConfigError::SpeedOnHardware(_))));
        let c = ServeConfig {
            setpoint_max_c: 95.0,
            ..ServeConfig::default()
        };
        assert!(c.validate().is_err());
    }

    #[test]
    fn a_serial_port_on_the_sim_backend_is_refused_not_ignored() {
        let c = ServeConfig {
            backend: BackendChoice::Sim,
            serial_port: Some("/dev/ttyACM0".into()),
            ..ServeConfig::default()
        };
        let err = c.validate().unwrap_err().to_string();
        assert!(
            err.contains("serial_port") && err.contains("backend = sim"),
            "{err}"
        );
    }

    #[test]
    fn springs_default_to_one_and_a_set_is_checked() {
        let c = ServeConfig::default();
        let one = c.resolved_springs();
        assert_eq!(
            (one.len(), one[0].name.as_str(), one[0].channel),
            (1, "default", 0)
        );
        let two: ServeConfig = toml::from_str(
            "seed = 5\ncontroller = \"pid\"\n[[springs]]\nname = \"left\"\n[[springs]]\nname = \"right\"\ncontroller = \"bangbang\"\n",
        )
        .unwrap();
        two.validate().unwrap();
        let r = two.resolved_springs();
        assert_eq!(
            r.iter()
                .map(|s| (s.name.as_str(), s.controller, s.channel, s.seed))
                .collect::<Vec<_>>(),
            [
                ("left", ControllerKind::Pid, 0, 5),
                ("right", ControllerKind::BangBang, 1, 6)
            ]
        );
        for (bad, says) in [
            ("[[springs]]\nname = \"Left\"\n", "a-z"),
            (
                "[[springs]]\nname = \"a\"\n[[springs]]\nname = \"a\"\n",
                "two springs",
            ),
            (
                "[[springs]]\nname = \"a\"\nchannel = 1\n[[springs]]\nname = \"b\"\n",
                "channel 1",
            ),
            (
                "[[springs]]\nname = \"a\"\nplant = \"/nonexistent.toml\"\n",
                "does not exist",
            ),
        ] {
            let c: ServeConfig = toml::from_str(bad).unwrap();
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("springs") && e.contains(says), "{bad}: {e}");
        }
        assert!(toml::from_str::<ServeConfig>("[[springs]]\nname = \"a\"\nheater = 1\n").is_err());
    }

    #[test]
    fn parses_from_toml() {
        let c: ServeConfig = toml::from_str(
            "listen = \"127.0.0.1:9000\"\nspeed = 5.0\n[safety]\nmax_temp_c = 78.0\n",
        )
        .unwrap();
        assert_eq!(c.listen.port(), 9000);
        assert_eq!(c.safety.max_temp_c, 78.0);
        assert!(toml::from_str::<ServeConfig>("lisen = 1").is_err());
    }
}
