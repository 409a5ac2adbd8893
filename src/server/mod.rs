//! `smagrip serve`: the long-running daemon around the control engine.
//!
//! ```text
//!   HTTP/WS clients ──▶ listener (connection cap, header/idle timeouts)
//!                          ▼
//!                       axum (tower: trace, CORS, Host/Origin guard, auth, body limit, timeout)
//!                          │ commands (bounded mpsc, try_send)     ▲ latest (watch), events (broadcast)
//!                          ▼                                       │
//!                    control engine thread ───────────────────────┘
//!                          │ RunEvents (bounded mpsc, try_send)
//!                          ▼
//!                    recorder task ──▶ SQLite (WAL)  ◀── jobs, events
//! ```
//!
//! Everything slow — the database, sockets, JSON — lives on the main tokio
//! runtime; the control loop has its own thread and only ever does
//! non-blocking channel operations (see [`crate::engine`]).
//!
//! Layout: [`api`] (handlers), [`guard`] (Host/Origin/content-type: what a web
//! page may do), [`auth`] (the token), [`listener`] (connection hygiene),
//! [`error`] (every rejection as JSON), [`jobs`] (the grasp-job queue and
//! runner), [`recorder`] and [`store`] (SQLite, the data-dir lock),
//! [`telemetry`] (history, WebSocket), [`metrics`], [`shutdown`] (cooperative
//! stop), [`web`] (the dashboard), [`openapi`], [`config`].

pub mod api;
pub mod auth;
pub mod config;
pub mod error;
pub mod guard;
pub mod jobs;
pub mod listener;
pub mod metrics;
pub mod openapi;
pub mod recorder;
pub mod shutdown;
pub mod store;
pub mod telemetry;
pub mod web;

pub use config::{BackendChoice, ConfigError, ServeConfig, VerdictChoice};

use crate::controllers::ControllerFactory;
use crate::engine::{
    BackendKind, ControlCore, CoreConfig, Engine, EngineConfig, EngineHandle, Pacing, SimBackend,
    TickObserver,
};
use crate::grasp::GraspModel;
use crate::plant::PlantParams;
use axum::Router;
use axum::routing::{delete, get, post, put};
use jobs::{JobState, Jobs, ServerEvent, VerdictSource};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::TcpListener;
use tokio::sync::broadcast;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::trace::TraceLayer;

/// Shared by every handler.
pub struct AppState {
    pub config: ServeConfig,
    pub engine: EngineHandle,
    pub factory: ControllerFactory,
    pub store: store::Store,
    pub metrics: metrics::Metrics,
    pub history: telemetry::History,
    pub jobs: Jobs,
    pub server_events: broadcast::Sender<ServerEvent>,
    /// Serialised events for WebSocket clients.
    pub ws_feed: broadcast::Sender<Arc<str>>,
    pub started: Instant,
    pub backend_kind: BackendKind,
    /// The MCU link's state and counters (serial backend only).
    pub serial: Option<Arc<crate::engine::serial_backend::LinkShared>>,
    /// The gripper's springs, in order (index = the engine's spring index).
    pub springs: Vec<SpringInfo>,
    pub verdicts_simulated: bool,
    /// Where the recorder put each recent run, and how far it has stored it.
    pub runs: recorder::RunDirectory,
    /// Turns true when the daemon stops; long-lived handlers (WebSocket
    /// clients) close on it instead of holding the shutdown up.
    pub stopping: tokio::sync::watch::Receiver<bool>,
    /// WebSocket clients admitted (at most `max_websocket_clients`).
    pub ws_clients: std::sync::atomic::AtomicUsize,
    /// Held by a request from its check of who owns the setpoints until it has
    /// handed them over (a grasp job stored in the queue, an experiment started
    /// by the loop), so that a job and an experiment sent at the same moment
    /// cannot both be accepted.
    pub setpoint_owner: tokio::sync::Mutex<()>,
}

/// One spring as the API knows it.
pub struct SpringInfo {
    pub name: String,
    /// Its plant file's name.
    pub plant_name: String,
    /// Its MCU channel (serial backend).
    pub channel: u32,
    /// Builds its controllers: its plant file for the MPC, its DQN model.
    pub factory: ControllerFactory,
}

impl SpringInfo {
    /// `onnxruntime`/`tract` while `kind` is the DQN.
    pub fn inference_backend(&self, kind: crate::control::ControllerKind) -> Option<String> {
        (kind == crate::control::ControllerKind::Dqn)
            .then(|| self.factory.inference_backend())
            .flatten()
            .map(|b| b.to_string())
    }
}

/// The configured controller, or PID when it cannot be built (a missing or
/// broken model), with an error logged.
fn build_or_pid(
    factory: &ControllerFactory,
    kind: crate::control::ControllerKind,
    spring: &str,
) -> Result<
    (
        Box<dyn crate::control::Controller>,
        crate::control::ControllerKind,
    ),
    ServeError,
> {
    match factory.build(kind) {
        Ok(c) => Ok((c, kind)),
        Err(e) => {
            tracing::error!(
                spring,
                "cannot start the {kind} controller ({e}); falling back to PID"
            );
            let pid = crate::control::ControllerKind::Pid;
            let c = factory.build(pid).map_err(|e| ServeError::Controller {
                kind: pid.to_string(),
                reason: e.to_string(),
            })?;
            Ok((c, pid))
        }
    }
}

/// The backends' channels, one per spring.
type Channels = (
    Vec<Box<dyn crate::engine::Backend>>,
    BackendKind,
    Option<Arc<crate::engine::serial_backend::LinkShared>>,
);

/// A backend channel per spring: the simulated plants (coupled when there are
/// several), or the MCU link's channels.
async fn backends(
    config: &ServeConfig,
    springs: &[config::ResolvedSpring],
    plants: &[PlantParams],
) -> Result<Channels, ServeError> {
    match config.backend {
        BackendChoice::Sim if springs.len() == 1 => Ok((
            vec![Box::new(SimBackend::new(
                plants[0].clone(),
                springs[0].seed,
            ))],
            BackendKind::Sim,
            None,
        )),
        BackendChoice::Sim => {
            let set = springs
                .iter()
                .zip(plants)
                .map(|(s, p)| crate::plant::Plant::new(p.clone(), s.seed))
                .collect();
            Ok((
                crate::engine::sim_backend::SimChannel::set(set)
                    .into_iter()
                    .map(|c| Box::new(c) as Box<dyn crate::engine::Backend>)
                    .collect(),
                BackendKind::Sim,
                None,
            ))
        }
        BackendChoice::Serial => {
            use crate::engine::serial_backend::{LinkError, SerialConfig, SerialLink};
            let path = config.serial_port.clone().unwrap_or_default();
            let mut cfg = SerialConfig::new(path.clone());
            cfg.baud = config.serial_baud;
            cfg.protocol = config.serial_protocol;
            cfg.channels = springs.iter().map(|s| s.channel).collect();
            let link = SerialLink::start(cfg, &tokio::runtime::Handle::current());
            match link
                .wait_for_hello(&path.display().to_string(), Duration::from_secs(3))
                .await
            {
                Ok(info) => {
                    tracing::info!(
                        firmware = info.firmware_version,
                        channels = info.channels,
                        "MCU handshake complete"
                    );
                    link.wait_for_sample(Duration::from_secs(1)).await;
                }
                Err(e @ (LinkError::VersionMismatch { .. } | LinkError::Channels { .. })) => {
                    return Err(e.into());
                }
                // Absent device: keep retrying; the supervisor holds the safe state meanwhile.
                Err(e) => tracing::error!("{e}; starting in fault, reconnecting"),
            }
            let shared = link.shared();
            Ok((
                link.into_channels()
                    .into_iter()
                    .map(|c| Box::new(c) as Box<dyn crate::engine::Backend>)
                    .collect(),
                BackendKind::Serial,
                Some(shared),
            ))
        }
    }
}

/// A daemon that failed to start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Plant(#[from] crate::plant::PlantFileError),
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error(transparent)]
    Lock(#[from] store::LockError),
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: String,
        source: std::io::Error,
    },
    #[error("cannot start the control loop: {0}")]
    Engine(std::io::Error),
    #[error("cannot build the {kind} controller: {reason}")]
    Controller { kind: String, reason: String },
    #[error(transparent)]
    Mcu(#[from] crate::engine::serial_backend::LinkError),
    #[error("server: {0}")]
    Server(std::io::Error),
}

struct TickMetrics(metrics::Metrics);

impl TickObserver for TickMetrics {
    fn tick(&self, latency: Duration, lateness: Duration, overrun: bool, skipped: u64) {
        self.0.tick_duration.observe(latency.as_secs_f64());
        self.0.tick_lateness.observe(lateness.as_secs_f64());
        if overrun {
            self.0.tick_overruns.inc();
        }
        if skipped > 0 {
            self.0.ticks_skipped.inc_by(skipped);
        }
    }
}

struct ConnMetrics(metrics::Metrics);

impl listener::ConnObserver for ConnMetrics {
    fn open(&self, connections: usize) {
        self.0.http_connections.set(connections as i64);
    }
    fn closed(&self, reason: listener::CloseReason) {
        self.0
            .http_connections_closed
            .with_label_values(&[reason.as_str()])
            .inc();
    }
}

/// A running daemon: its address, state, and how to stop it.
pub struct Daemon {
    pub addr: std::net::SocketAddr,
    pub state: Arc<AppState>,
    shutdown: shutdown::Coordinator,
    server: tokio::task::JoinHandle<Result<(), std::io::Error>>,
    engine: Engine,
    recorder: tokio::task::JoinHandle<()>,
    /// Held until the daemon has stopped: no other daemon may use the data dir meanwhile.
    lock: store::DataDirLock,
}

impl Daemon {
    /// Start everything. `factory` carries the controller settings and, if
    /// loaded, the DQN model; the configured controller falls back to PID when
    /// it cannot be built (a missing or broken model), with an error logged.
    pub async fn start(
        config: ServeConfig,
        mut factory: ControllerFactory,
    ) -> Result<Daemon, ServeError> {
        config.validate()?;
        // The MPC predicts with the plant file the daemon was given (on hardware: sysid's model).
        factory.model_plant = PlantParams::load_or_nominal(config.plant.as_deref())?;
        // Before the database is touched: a second daemon must not mark this one's runs interrupted.
        let lock = store::DataDirLock::acquire(
            &config.data_dir,
            &format!(
                "pid {}, listening on {}, started {}",
                std::process::id(),
                config.listen,
                store::now_rfc3339()
            ),
        )?;
        let store = store::Store::open(&config.data_dir, config.store_max_bytes)?;
        let (runs, _) = store.call_sync(store::mark_interrupted)?;
        if runs > 0 {
            tracing::warn!(
                runs,
                "marked runs left active by a previous process as interrupted"
            );
        }
        let metrics = metrics::Metrics::new();
        let inference = metrics.inference_duration.clone();
        factory.dqn_observer = Some(Arc::new(move |d: Duration| {
            inference.observe(d.as_secs_f64())
        }));

        let springs = config.resolved_springs();
        let mut plants = Vec::with_capacity(springs.len());
        for s in &springs {
            plants.push(PlantParams::load_or_nominal(s.plant.as_deref())?);
        }
        // Each spring's controllers predict with its own plant file; its own model if it names one.
        let mut infos = Vec::with_capacity(springs.len());
        let mut controllers = Vec::with_capacity(springs.len());
        let mut kinds = Vec::with_capacity(springs.len());
        for (s, plant) in springs.iter().zip(&plants) {
            let mut f = factory.clone().with_model_plant(plant.clone());
            if s.model.is_some() && s.model != config.model {
                f.dqn = match crate::dqn::inference::DqnModel::load_or_embedded(s.model.as_deref())
                {
                    Ok(m) => Some(m),
                    Err(e) => {
                        tracing::error!(spring = %s.name, "DQN model unavailable: {e}");
                        None
                    }
                };
            }
            let (controller, kind) = build_or_pid(&f, s.controller, &s.name)?;
            controllers.push(controller);
            kinds.push(kind);
            infos.push(SpringInfo {
                name: s.name.clone(),
                plant_name: plant.name.clone(),
                channel: s.channel,
                factory: f,
            });
        }

        let (backends, backend_kind, serial) = backends(&config, &springs, &plants).await?;
        for (info, kind) in infos.iter().zip(&kinds) {
            metrics.add_spring(&info.name);
            metrics.set_info(
                &info.name,
                kind.as_str(),
                info.inference_backend(*kind).as_deref().unwrap_or("none"),
                &backend_kind.to_string(),
            );
        }
        let cores: Vec<ControlCore> = backends
            .into_iter()
            .zip(controllers)
            .zip(&springs)
            .map(|((backend, controller), s)| {
                ControlCore::new(
                    CoreConfig {
                        period_s: config.period_s,
                        ..CoreConfig::default()
                    },
                    backend,
                    controller,
                    config.safety,
                )
                .with_name(&s.name)
            })
            .collect();
        let gripper = crate::engine::Gripper::new(cores, config.fault_scope).map_err(|e| {
            ServeError::Config(ConfigError::Invalid {
                field: "springs",
                reason: e.to_string(),
            })
        })?;
        let (rows_tx, rows_rx) =
            tokio::sync::mpsc::channel(crate::engine::recorder::RECORDER_QUEUE_ROWS);
        let engine = Engine::spawn_observed(
            gripper,
            EngineConfig {
                pacing: Pacing::RealTime {
                    speed: config.speed,
                },
                realtime_priority: config.realtime_priority,
                ..EngineConfig::default()
            },
            Some(rows_tx),
            Some(Arc::new(TickMetrics(metrics.clone()))),
        )
        .map_err(ServeError::Engine)?;
        let (run_directory, runs) = tokio::sync::watch::channel(Default::default());
        let recorder = tokio::spawn(recorder::record_runs(
            rows_rx,
            store.clone(),
            recorder::RunLabels {
                backend: backend_kind.to_string(),
                springs: infos
                    .iter()
                    .map(|i| (i.name.clone(), i.plant_name.clone()))
                    .collect(),
            },
            metrics.samples_dropped.clone(),
            run_directory,
        ));

        let (server_events, _) = broadcast::channel(256);
        let grasp_metrics = metrics.grasp_jobs.clone();
        let jobs = Jobs::load(
            store.clone(),
            server_events.clone(),
            Arc::new(move |s: JobState| grasp_metrics.with_label_values(&[s.as_str()]).inc()),
            config.max_queued_jobs,
            config.after_job,
        )?;
        let shutdown = shutdown::Coordinator::default();
        let state = Arc::new(AppState {
            stopping: shutdown.signal(),
            ws_clients: std::sync::atomic::AtomicUsize::new(0),
            setpoint_owner: tokio::sync::Mutex::new(()),
            history: telemetry::History::new(config.telemetry_history_s),
            engine: engine.handle.clone(),
            factory,
            store,
            metrics,
            jobs: jobs.clone(),
            server_events,
            ws_feed: broadcast::channel(1024).0,
            started: Instant::now(),
            backend_kind,
            serial,
            springs: infos,
            verdicts_simulated: config.grasp_verdicts == VerdictChoice::Model,
            runs: runs.clone(),
            config: config.clone(),
        });
        tokio::spawn(telemetry::follow_engine(
            state.clone(),
            shutdown.subscribe(),
        ));
        tokio::spawn(telemetry::feed_websockets(
            state.clone(),
            shutdown.subscribe(),
        ));
        tokio::spawn(jobs.run(
            jobs::Runner {
                engine: engine.handle.clone(),
                source: match config.grasp_verdicts {
                    VerdictChoice::Model => VerdictSource::Simulated(GraspModel::default()),
                    VerdictChoice::Observer => VerdictSource::Observer {
                        timeout_s: config.grasp_verdict_timeout_s,
                    },
                },
                settle_timeout_s: config.grasp_settle_timeout_s,
                runs,
            },
            shutdown.subscribe(),
        ));

        let tcp = TcpListener::bind(config.listen)
            .await
            .map_err(|source| ServeError::Bind {
                addr: config.listen.to_string(),
                source,
            })?;
        let addr = tcp.local_addr().map_err(ServeError::Server)?;
        let listener = listener::Listener::new(
            tcp,
            listener::Limits {
                max_connections: config.max_connections,
                header_timeout: Duration::from_secs_f64(config.header_timeout_s),
                idle_timeout: Duration::from_secs_f64(config.idle_timeout_s),
            },
            Some(Arc::new(ConnMetrics(state.metrics.clone()))),
        );
        let app =
            router(state.clone()).into_make_service_with_connect_info::<listener::ConnHandle>();
        let mut stop = shutdown.signal();
        let server = tokio::spawn(async move {
            axum::serve(listener, app)
                .with_graceful_shutdown(async move {
                    let _ = stop.wait_for(|stop| *stop).await;
                })
                .await
        });
        tracing::info!(%addr, controller = %kinds[0], springs = state.springs.len(), plant = %state.springs[0].plant_name, speed = config.speed, "smagrip serving");
        Ok(Daemon {
            addr,
            state,
            shutdown,
            server,
            engine,
            recorder,
            lock,
        })
    }

    /// Stop: no new requests; the background tasks finish their work (the
    /// job runner records its unfinished jobs as interrupted); the loop leaves
    /// the plant safe (heater off, fan on); recorded rows are flushed; then
    /// the data dir is released.
    pub async fn stop(self) {
        if !self.shutdown.stop(Duration::from_secs(10)).await {
            tracing::warn!("some background tasks did not finish within 10 s");
        }
        self.state.engine.shutdown();
        match self.engine.join().await {
            Ok(_) => {}
            Err(e) => tracing::error!("{e}"),
        }
        let _ = self.recorder.await;
        if tokio::time::timeout(Duration::from_secs(5), self.server)
            .await
            .is_err()
        {
            tracing::warn!("HTTP connections still open after 5 s; closing them");
        }
        drop(self.lock);
        tracing::info!("smagrip stopped");
    }
}

/// The HTTP surface.
pub fn router(state: Arc<AppState>) -> Router {
    let token: Option<Arc<str>> = state
        .config
        .token
        .as_deref()
        .filter(|t| !t.is_empty())
        .map(Arc::from);
    let api = Router::new()
        .route("/status", get(api::status))
        .route(
            "/setpoint",
            put(api::put_setpoint).delete(api::delete_setpoint),
        )
        .route("/controller", put(api::put_controller))
        .route("/springs", get(api::list_springs))
        .route("/springs/{name}", get(api::get_spring))
        .route(
            "/springs/{name}/setpoint",
            put(api::put_spring_setpoint).delete(api::delete_spring_setpoint),
        )
        .route(
            "/springs/{name}/controller",
            put(api::put_spring_controller),
        )
        .route(
            "/springs/{name}/experiment",
            put(api::put_spring_experiment),
        )
        .route("/faults/clear", post(api::clear_faults))
        .route("/grasp-jobs", post(api::create_job).get(api::list_jobs))
        .route("/grasp-jobs/{id}", delete(api::cancel_job))
        .route("/grasp-jobs/{id}/verdict", post(api::post_verdict))
        .route("/grasp-jobs/{id}/recording.csv", get(api::job_recording))
        .route("/grasp-objects", get(api::grasp_objects))
        .route("/runs", get(api::list_runs))
        .route("/runs/{id}/recording.csv", get(api::run_recording))
        .route("/telemetry", get(api::telemetry_history))
        .route(
            "/openapi.json",
            get(|| async {
                (
                    [(axum::http::header::CONTENT_TYPE, "application/json")],
                    openapi::openapi_json(),
                )
            }),
        )
        .layer(axum::middleware::from_fn_with_state(
            Duration::from_secs_f64(state.config.request_timeout_s),
            error::time_limit,
        ))
        // A long-poll (`?wait_s=`) may take up to MAX_WAIT_S on top of the usual budget.
        .route(
            "/grasp-jobs/{id}",
            get(api::get_job).layer(axum::middleware::from_fn_with_state(
                Duration::from_secs_f64(state.config.request_timeout_s + jobs::MAX_WAIT_S),
                error::time_limit,
            )),
        )
        .route("/telemetry/ws", get(telemetry::ws_upgrade))
        .method_not_allowed_fallback(error::method_not_allowed);
    let guard = Arc::new(guard::Guard::new(
        &state.config.allowed_hosts,
        &state.config.cors_origins,
    ));
    let mut app = Router::new()
        .nest("/api/v1", api)
        .route("/healthz", get(api::healthz))
        .route("/readyz", get(api::readyz))
        .route("/metrics", get(api::metrics))
        .merge(web::routes(&state.config))
        .method_not_allowed_fallback(error::method_not_allowed)
        .fallback(|| async { error::ApiError::not_found("no such endpoint") })
        .layer(axum::extract::DefaultBodyLimit::max(
            state.config.body_limit_bytes,
        ))
        .layer(axum::middleware::from_fn_with_state(
            token,
            auth::require_token,
        ))
        .layer(axum::middleware::from_fn_with_state(
            guard,
            guard::check_request,
        ))
        .layer(axum::middleware::from_fn(listener::track_requests))
        .layer(TraceLayer::new_for_http());
    if !state.config.cors_origins.is_empty() {
        let origins = &state.config.cors_origins;
        let allow = if origins.iter().any(|o| o == "*") {
            AllowOrigin::any()
        } else {
            AllowOrigin::list(origins.iter().filter_map(|o| o.parse().ok()))
        };
        app = app.layer(
            CorsLayer::new()
                .allow_origin(allow)
                .allow_methods(tower_http::cors::Any)
                .allow_headers(tower_http::cors::Any),
        );
    }
    app.with_state(state)
}
