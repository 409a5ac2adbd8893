//! `smagrip serve`: the daemon.

use super::ModelArg;
use super::signals::StopSignals;
use anyhow::Context;
use clap::Args;
use smagrip::control::ControllerKind;
use smagrip::controllers::ControllerFactory;
use smagrip::server::{BackendChoice, Daemon, ServeConfig};
use std::net::SocketAddr;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ServeArgs {
    /// TOML configuration (fields of `ServeConfig`, docs/api.md); flags and SMAGRIP_* override it.
    #[arg(long, value_name = "FILE", env = "SMAGRIP_CONFIG")]
    pub config: Option<PathBuf>,
    /// Address to listen on, `HOST:PORT` (an IP address or a name such as `localhost:8080`;
    /// default 127.0.0.1:8080). Off loopback an API token is required.
    #[arg(long, env = "SMAGRIP_LISTEN", value_parser = parse_listen)]
    pub listen: Option<SocketAddr>,
    /// Directory of the SQLite database and the daemon's lock (default `data`); one daemon per directory.
    #[arg(long, env = "SMAGRIP_DATA_DIR")]
    pub data_dir: Option<PathBuf>,
    /// API token for mutating endpoints and the WebSocket (required off loopback).
    #[arg(long, env = "SMAGRIP_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Plant to drive: `sim` (the simulated plant, default) or `serial` (the MCU; implied by --serial-port).
    #[arg(long, value_enum, env = "SMAGRIP_BACKEND")]
    pub backend: Option<BackendChoice>,
    /// The MCU's serial device (serial backend), e.g. /dev/ttyACM0.
    #[arg(long, env = "SMAGRIP_SERIAL_PORT")]
    pub serial_port: Option<PathBuf>,
    /// `framed` (proto/mcu.proto, default) or `minimal` (the paper's text lines).
    #[arg(long, value_enum)]
    pub serial_protocol: Option<smagrip::engine::serial_backend::SerialProtocol>,
    /// Accelerate the simulated plant (demos, tests); refused for hardware.
    #[arg(long, env = "SMAGRIP_SPEED")]
    pub speed: Option<f64>,
    /// Controller at start (default `dqn`); switchable live through the API and the dashboard.
    #[arg(long, value_enum, env = "SMAGRIP_CONTROLLER")]
    pub controller: Option<ControllerKind>,
    /// Plant file for the simulated backend.
    #[arg(long, env = "SMAGRIP_PLANT")]
    pub plant: Option<PathBuf>,
    /// Seed of the simulated plant's sensor noise (default 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Allowed CORS origin (repeatable; `*` for any); pages from it may also change things.
    #[arg(long = "cors-origin")]
    pub cors_origins: Vec<String>,
    /// A Host name the daemon answers to besides IP addresses and localhost (repeatable, or
    /// comma-separated in SMAGRIP_ALLOWED_HOSTS; `*` for any). docs/api.md, Security.
    #[arg(
        long = "allowed-host",
        env = "SMAGRIP_ALLOWED_HOSTS",
        value_delimiter = ','
    )]
    pub allowed_hosts: Vec<String>,
    /// Serve the dashboard from DIR (e.g. web/dist) instead of the embedded copy (docs/dashboard.md).
    #[arg(long, value_name = "DIR", env = "SMAGRIP_WEB_DIR")]
    pub web_dir: Option<PathBuf>,
    #[command(flatten)]
    pub model: ModelArg,
    /// Check the configuration (file, environment, flags), the plant file and the model, print
    /// the effective configuration as TOML and exit: 0 when the daemon would start with it.
    #[arg(long)]
    pub check_config: bool,
}

/// `HOST:PORT`, resolved now: an IP literal as it is, a name to its first
/// address (IPv4 first, so `localhost` is 127.0.0.1).
fn parse_listen(value: &str) -> Result<SocketAddr, String> {
    if let Ok(addr) = value.parse::<SocketAddr>() {
        return Ok(addr);
    }
    if !value.contains(':') {
        return Err(format!(
            "`{value}` is not HOST:PORT (e.g. 127.0.0.1:8080 or localhost:8080)"
        ));
    }
    let mut addrs: Vec<SocketAddr> = std::net::ToSocketAddrs::to_socket_addrs(value)
        .map_err(|e| format!("cannot resolve `{value}`: {e}"))?
        .collect();
    addrs.sort_by_key(|a| !a.is_ipv4());
    addrs
        .first()
        .copied()
        .ok_or_else(|| format!("`{value}` resolves to no address"))
}

impl ServeArgs {
    fn config(&self) -> anyhow::Result<ServeConfig> {
        let mut c: ServeConfig = match &self.config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
            }
            None => ServeConfig::default(),
        };
        macro_rules! over {
            ($field:ident) => {
                if let Some(v) = self.$field.clone() {
                    c.$field = v;
                }
            };
        }
        over!(listen);
        over!(data_dir);
        over!(backend);
        over!(speed);
        over!(controller);
        over!(seed);
        over!(serial_protocol);
        if self.token.is_some() {
            c.token = self.token.clone();
        }
        if self.serial_port.is_some() {
            c.serial_port = self.serial_port.clone();
            if self.backend.is_none() {
                c.backend = BackendChoice::Serial;
            }
        }
        if c.backend == BackendChoice::Serial && self.config.is_none() {
            // On hardware only an observer can judge a grasp.
            c.grasp_verdicts = smagrip::server::VerdictChoice::Observer;
        }
        if self.plant.is_some() {
            c.plant = self.plant.clone();
        }
        if self.model.model.is_some() {
            c.model = self.model.model.clone();
        }
        if self.web_dir.is_some() {
            c.web_dir = self.web_dir.clone();
        }
        if !self.cors_origins.is_empty() {
            c.cors_origins = self.cors_origins.clone();
        }
        if !self.allowed_hosts.is_empty() {
            c.allowed_hosts = self.allowed_hosts.clone();
        }
        Ok(c)
    }
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let config = args.config()?;
    config.validate()?;
    let mut model_arg = args.model.clone();
    model_arg.model = config.model.clone();
    if args.check_config {
        return check(&config, &model_arg);
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        // Before anything slow (the model, the MCU's 3 s probe): a stop asked
        // for while the daemon starts is acted on once it has started, not lost.
        let stop = StopSignals::listen();
        let dqn = match model_arg.load() {
            Ok(m) => Some(m),
            Err(e) => {
                tracing::error!("DQN model unavailable: {e:#}");
                None
            }
        };
        let factory = ControllerFactory::new(config.controllers, dqn);
        let daemon = Daemon::start(config, factory).await?;
        stop.recv().await;
        tracing::info!("shutting down: heater off, fan on, flushing recordings");
        daemon.stop().await;
        Ok(())
    })
}

/// `--check-config`: what `serve` would start with, or why it would not.
fn check(config: &ServeConfig, model: &super::ModelArg) -> anyhow::Result<()> {
    for spring in config.resolved_springs() {
        if let Some(path) = &spring.plant {
            smagrip::plant::PlantParams::load(path).with_context(|| {
                format!("plant file {} (spring {})", path.display(), spring.name)
            })?;
        }
    }
    if config.controller == ControllerKind::Dqn {
        model.load().context("the DQN model (controller = dqn)")?;
        eprintln!(
            "model: {} on {}",
            config.model.as_ref().map_or_else(
                || "embedded models/dqn.onnx".to_owned(),
                |p| p.display().to_string()
            ),
            smagrip::dqn::inference::runtime_backend().map_or("?", |b| b.as_str())
        );
    }
    // A spring's own DQN model (on the runtime `model.load()` starts).
    let mut runtime_up = config.controller == ControllerKind::Dqn;
    for spring in config.resolved_springs() {
        if spring.controller == ControllerKind::Dqn
            && spring.model.is_some()
            && spring.model != config.model
        {
            if !runtime_up {
                model.load().context("the DQN runtime")?;
                runtime_up = true;
            }
            smagrip::dqn::inference::DqnModel::load_or_embedded(spring.model.as_deref())
                .with_context(|| format!("the DQN model of spring {}", spring.name))?;
        }
    }
    let mut shown = config.clone();
    if shown.token.is_some() {
        shown.token = Some("(set)".into());
    }
    print!(
        "{}",
        toml::to_string(&shown).context("printing the configuration")?
    );
    let springs: Vec<String> = config
        .resolved_springs()
        .into_iter()
        .map(|s| s.name)
        .collect();
    eprintln!(
        "configuration OK: would listen on {} with the {} backend, springs {}",
        config.listen,
        format!("{:?}", config.backend).to_lowercase(),
        springs.join(", ")
    );
    Ok(())
}
