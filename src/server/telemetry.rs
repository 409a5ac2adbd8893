//! Live telemetry: the recent-history buffer and the WebSocket stream.
//!
//! Every event is serialised once ([`feed_websockets`]) and each WebSocket
//! client gets its own receiver on that feed — a bounded buffer of 1024
//! messages. A client that falls behind skips the samples
//! it missed (it is told how many) and a client whose socket does not accept
//! a message within two seconds is dropped. Neither ever reaches the control
//! loop, which only ever does a non-blocking `broadcast::send`.

use super::AppState;
use super::error::ApiError;
use super::jobs::ServerEvent;
use super::shutdown::Shutdown;
use crate::engine::{EngineEvent, TelemetrySample};
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::response::Response;
use futures_util::SinkExt;
use serde::Deserialize;
use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::broadcast::error::RecvError;
use utoipa::IntoParams;

/// The last `capacity_s` seconds of samples.
#[derive(Clone)]
pub struct History {
    samples: Arc<Mutex<VecDeque<TelemetrySample>>>,
    capacity_s: f64,
}

impl History {
    pub fn new(capacity_s: f64) -> History {
        History {
            samples: Arc::new(Mutex::new(VecDeque::new())),
            capacity_s,
        }
    }

    pub fn push(&self, s: TelemetrySample) {
        let mut q = self.samples.lock().unwrap_or_else(|p| p.into_inner());
        let cutoff = s.t_s - self.capacity_s;
        q.push_back(s);
        while q.front().is_some_and(|f| f.t_s < cutoff) {
            q.pop_front();
        }
    }

    /// Samples of the last `seconds` (engine time), of one spring or of every spring (`None`).
    pub fn last(&self, seconds: f64, spring: Option<&str>) -> Vec<TelemetrySample> {
        let q = self.samples.lock().unwrap_or_else(|p| p.into_inner());
        let Some(newest) = q.back().map(|s| s.t_s) else {
            return Vec::new();
        };
        q.iter()
            .filter(|s| s.t_s >= newest - seconds && spring.is_none_or(|name| s.spring == name))
            .cloned()
            .collect()
    }
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct HistoryQuery {
    /// How many seconds back (engine time); default 300, at most the configured history.
    pub seconds: Option<f64>,
    /// Only this spring's samples (default: every spring's, a sample per spring per tick).
    pub spring: Option<String>,
}

/// Per-client send timeout: a socket that stalls this long is dropped.
const SEND_TIMEOUT: Duration = Duration::from_secs(2);

/// A WebSocket client's place among `max_websocket_clients`, given back when it is dropped.
struct Admission(Arc<AppState>);

impl Admission {
    fn take(state: &Arc<AppState>) -> Option<Admission> {
        let max = state.config.max_websocket_clients;
        state
            .ws_clients
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < max).then_some(n + 1)
            })
            .ok()
            .map(|_| Admission(state.clone()))
    }
}

impl Drop for Admission {
    fn drop(&mut self) {
        self.0.ws_clients.fetch_sub(1, Ordering::AcqRel);
    }
}

pub async fn ws_upgrade(
    State(state): State<Arc<AppState>>,
    ws: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let Some(admission) = Admission::take(&state) else {
        return Err(ApiError::unavailable(format!(
            "{} telemetry clients are connected (max_websocket_clients); try again later",
            state.config.max_websocket_clients
        )));
    };
    // If the upgrade never completes, the closure (and the admission) is dropped.
    Ok(ws.on_upgrade(move |socket| client(socket, admission)))
}

async fn client(mut socket: WebSocket, admission: Admission) {
    let state = admission.0.clone();
    let mut feed = state.ws_feed.subscribe();
    let mut stopping = state.stopping.clone();
    loop {
        let text: Arc<str> = tokio::select! {
            // The daemon is stopping: close the socket so the client reconnects elsewhere.
            _ = stopping.wait_for(|stop| *stop) => break,
            e = feed.recv() => match e {
                Ok(text) => text,
                Err(RecvError::Lagged(n)) => Arc::from(format!("{{\"type\":\"lagged\",\"skipped\":{n}}}")),
                Err(RecvError::Closed) => break,
            },
            incoming = socket.recv() => match incoming {
                // Clients only listen; anything but a close is ignored.
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => continue,
            },
        };
        match tokio::time::timeout(
            SEND_TIMEOUT,
            socket.send(Message::Text(text.as_ref().into())),
        )
        .await
        {
            Ok(Ok(())) => {}
            Ok(Err(_)) => break,
            Err(_) => {
                tracing::info!("dropping a telemetry client that stopped reading");
                break;
            }
        }
    }
    let _ = socket.close().await;
    drop(admission);
}

/// Serialises every engine and job event once and fans the text out to the
/// WebSocket clients (each holds a bounded receiver on `ws_feed`).
pub async fn feed_websockets(state: Arc<AppState>, mut shutdown: Shutdown) {
    let mut engine_events = state.engine.subscribe();
    let mut server_events = state.server_events.subscribe();
    let mut store_status = state.store.health().subscribe();
    loop {
        let json = tokio::select! {
            _ = shutdown.recv() => break,
            changed = store_status.changed() => {
                if changed.is_err() {
                    continue;
                }
                let status = store_status.borrow_and_update().clone();
                serde_json::to_string(&ServerEvent::Store {
                    ok: status.failing.is_none(),
                    error: status.failing,
                    since: status.failing_since,
                }).ok()
            },
            e = engine_events.recv() => match e {
                Ok(event) => serde_json::to_string(&event).ok(),
                Err(RecvError::Lagged(n)) => Some(format!("{{\"type\":\"lagged\",\"skipped\":{n}}}")),
                Err(RecvError::Closed) => break,
            },
            e = server_events.recv() => match e {
                Ok(event) => serde_json::to_string(&event).ok(),
                Err(RecvError::Lagged(_)) => None,
                Err(RecvError::Closed) => break,
            },
        };
        if let Some(json) = json {
            // No receivers is fine: nobody is watching.
            let _ = state.ws_feed.send(Arc::from(json));
        }
    }
}

/// Feeds the history and the metrics from the engine's broadcast.
pub async fn follow_engine(state: Arc<AppState>, mut shutdown: Shutdown) {
    let mut events = state.engine.subscribe();
    let mut updater =
        super::metrics::MetricsUpdater::new(state.metrics.clone(), state.config.metrics_window_s);
    loop {
        let event = tokio::select! {
            _ = shutdown.recv() => break,
            e = events.recv() => e,
        };
        match event {
            Ok(event) => {
                updater.on_event(&event);
                match &event {
                    EngineEvent::Sample(s) => state.history.push(s.clone()),
                    other => {
                        let json = serde_json::to_string(other).unwrap_or_default();
                        let kind = match other {
                            EngineEvent::SetpointChanged { .. } => "setpoint_changed",
                            EngineEvent::ControllerChanged { .. } => "controller_changed",
                            EngineEvent::Fault { .. } => "fault",
                            EngineEvent::FaultsCleared { .. } => "faults_cleared",
                            EngineEvent::Sample(_) => "sample",
                        };
                        let store = state.store.clone();
                        tokio::spawn(async move {
                            if let Err(e) = store
                                .write("event", move |c| super::store::insert_event(c, kind, &json))
                                .await
                            {
                                tracing::error!("cannot store event: {e}");
                            }
                        });
                    }
                }
            }
            Err(RecvError::Lagged(n)) => updater.lost(n),
            Err(RecvError::Closed) => break,
        }
    }
}
