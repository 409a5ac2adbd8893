//! Prometheus metrics (`GET /metrics`), names per Prometheus conventions with
//! base units in the name.
//!
//! The control loop touches only two of them directly — the tick-duration
//! histogram and the inference-duration histogram, both lock-free atomic
//! updates. Everything else is derived by [`MetricsUpdater`] from the
//! telemetry broadcast on its own task; if it lags, it loses samples (counted
//! in `smagrip_telemetry_samples_lost_total`) and the loop never waits.
//!
//! Every per-spring series carries a `spring` label (`default` with one spring).

use crate::actions::ACTION_COUNT;
use crate::engine::{EngineEvent, EngineState, TelemetrySample};
use crate::safety::FaultKind;
use prometheus::{
    Encoder, GaugeVec, Histogram, HistogramOpts, IntCounter, IntCounterVec, IntGauge, IntGaugeVec,
    Opts, Registry, TextEncoder,
};
use std::collections::VecDeque;

const SERIAL_RESULTS: [&str; 5] = ["ok", "crc_error", "cobs_error", "oversized", "decode_error"];

/// Every metric smagrip exports.
#[derive(Clone)]
pub struct Metrics {
    pub registry: Registry,
    pub temperature: GaugeVec,
    pub setpoint: GaugeVec,
    pub duty: GaugeVec,
    pub fan: IntGaugeVec,
    pub actions: IntCounterVec,
    pub switches: IntCounterVec,
    pub steady_state_error: GaugeVec,
    pub overshoot_events: IntCounterVec,
    pub tick_duration: Histogram,
    pub tick_lateness: Histogram,
    pub tick_overruns: IntCounter,
    pub ticks_skipped: IntCounter,
    pub inference_duration: Histogram,
    pub faults: IntCounterVec,
    pub fault_latched: IntGaugeVec,
    pub grasp_jobs: IntCounterVec,
    pub websocket_clients: IntGauge,
    pub samples_lost: IntCounter,
    pub info: GaugeVec,
    pub build_info: GaugeVec,
    pub serial_frames: IntCounterVec,
    pub serial_timeouts: IntCounter,
    pub serial_reconnects: IntCounter,
    pub serial_connected: IntGauge,
    pub http_connections: IntGauge,
    pub http_connections_closed: IntCounterVec,
    pub store_errors: IntCounterVec,
    pub samples_dropped: IntCounter,
    pub recording_rows_dropped: IntCounter,
    pub store_healthy: IntGauge,
    /// Counter values already exported, to add only the difference at each scrape.
    serial_seen: std::sync::Arc<std::sync::Mutex<[u64; 7]>>,
    /// Each spring's `smagrip_info` labels (controller, inference backend, backend).
    info_labels: std::sync::Arc<std::sync::Mutex<std::collections::BTreeMap<String, [String; 3]>>>,
}

const SPRING: &[&str] = &["spring"];

fn reg<T: prometheus::core::Collector + Clone + 'static>(r: &Registry, m: T) -> T {
    // Names are unique constants; a duplicate is a programming error caught by the unit test.
    r.register(Box::new(m.clone()))
        .expect("metric registered once");
    m
}

impl Metrics {
    pub fn new() -> Metrics {
        let r = Registry::new();
        let c =
            |name: &str, help: &str| reg(&r, IntCounter::new(name, help).expect("valid metric"));
        let gs = |name: &str, help: &str| {
            reg(
                &r,
                GaugeVec::new(Opts::new(name, help), SPRING).expect("valid metric"),
            )
        };
        let cs = |name: &str, help: &str| {
            reg(
                &r,
                IntCounterVec::new(Opts::new(name, help), SPRING).expect("valid metric"),
            )
        };
        let is = |name: &str, help: &str| {
            reg(
                &r,
                IntGaugeVec::new(Opts::new(name, help), SPRING).expect("valid metric"),
            )
        };
        // 2 µs to ≈ 0.6 s in steps of ×1.5: a tick (≈ 10–100 µs) and a DQN decision
        // (≈ 50 µs–1 ms) spread over a dozen buckets each instead of one or two.
        let tick_buckets =
            prometheus::exponential_buckets(2e-6, 1.5, 32).expect("valid bucket series");
        Metrics {
            temperature: gs("smagrip_temperature_celsius", "Measured spring temperature."),
            setpoint: gs("smagrip_setpoint_celsius", "Commanded temperature (NaN while idle)."),
            duty: gs("smagrip_heater_duty_ratio", "Heater PWM duty, 0-1."),
            fan: is("smagrip_fan_on", "1 while the spring's fans run."),
            actions: reg(
                &r,
                IntCounterVec::new(Opts::new("smagrip_actions_total", "Control periods per action (0-10 PWM x10 %, 11 fan)."), &["spring", "action"])
                    .expect("valid metric"),
            ),
            switches: cs("smagrip_action_switches_total", "Times the action changed between periods."),
            steady_state_error: gs(
                "smagrip_steady_state_error_celsius",
                "|mean(T) - setpoint| over the metrics window while the setpoint has been constant (NaN otherwise).",
            ),
            overshoot_events: cs("smagrip_overshoot_events_total", "Times the temperature rose more than 1 C above the setpoint."),
            tick_duration: reg(
                &r,
                Histogram::with_opts(
                    HistogramOpts::new("smagrip_control_tick_duration_seconds", "Compute time of one control tick.").buckets(tick_buckets.clone()),
                )
                .expect("valid metric"),
            ),
            tick_lateness: reg(
                &r,
                Histogram::with_opts(
                    HistogramOpts::new("smagrip_control_tick_lateness_seconds", "How late a tick started against its schedule.").buckets(tick_buckets.clone()),
                )
                .expect("valid metric"),
            ),
            tick_overruns: c("smagrip_control_tick_overruns_total", "Ticks that started or finished more than one period late."),
            ticks_skipped: c(
                "smagrip_control_ticks_skipped_total",
                "Periods with no tick: the loop was over a period late and went on with the next one (no sample, no recording row).",
            ),
            inference_duration: reg(
                &r,
                Histogram::with_opts(
                    HistogramOpts::new("smagrip_inference_duration_seconds", "Duration of one DQN decision.").buckets(tick_buckets),
                )
                .expect("valid metric"),
            ),
            faults: reg(
                &r,
                IntCounterVec::new(Opts::new("smagrip_faults_total", "Faults latched, by spring and kind."), &["spring", "kind"]).expect("valid metric"),
            ),
            fault_latched: is("smagrip_fault_latched", "1 while a fault holds the spring in the safe state."),
            grasp_jobs: reg(
                &r,
                IntCounterVec::new(Opts::new("smagrip_grasp_jobs_total", "Finished grasp jobs, by outcome."), &["outcome"])
                    .expect("valid metric"),
            ),
            websocket_clients: reg(&r, IntGauge::new("smagrip_websocket_clients", "Telemetry WebSocket clients admitted (at most max_websocket_clients).").expect("valid metric")),
            samples_lost: c("smagrip_telemetry_samples_lost_total", "Telemetry samples the metrics task missed by lagging."),
            build_info: reg(
                &r,
                GaugeVec::new(
                    Opts::new("smagrip_build_info", "Constant 1, labelled with the version and the git revision it was built from."),
                    &["version", "revision"],
                )
                .expect("valid metric"),
            ),
            info: reg(
                &r,
                GaugeVec::new(
                    Opts::new("smagrip_info", "Constant 1 per spring, labelled with its controller, inference backend and the plant backend in use."),
                    &["spring", "controller", "inference_backend", "backend"],
                )
                .expect("valid metric"),
            ),
            serial_frames: reg(
                &r,
                IntCounterVec::new(
                    Opts::new("smagrip_serial_frames_total", "Frames received from the MCU, by result."),
                    &["result"],
                )
                .expect("valid metric"),
            ),
            serial_timeouts: c("smagrip_serial_timeouts_total", "MCU handshakes or sample streams that timed out."),
            serial_reconnects: c("smagrip_serial_reconnects_total", "Times the serial link was reopened."),
            serial_connected: reg(&r, IntGauge::new("smagrip_serial_connected", "1 while the MCU link is up (serial backend).").expect("valid metric")),
            http_connections: reg(&r, IntGauge::new("smagrip_http_connections", "Open HTTP connections (WebSockets included).").expect("valid metric")),
            http_connections_closed: reg(
                &r,
                IntCounterVec::new(
                    Opts::new("smagrip_http_connections_closed_total", "Connections the daemon closed itself, by reason (evicted for a new one, header_timeout, idle_timeout, refused when every slot was busy)."),
                    &["reason"],
                )
                .expect("valid metric"),
            ),
            store_errors: reg(
                &r,
                IntCounterVec::new(
                    Opts::new("smagrip_store_errors_total", "Failed database writes, by what was being written (samples, run, job, event)."),
                    &["op"],
                )
                .expect("valid metric"),
            ),
            samples_dropped: c("smagrip_samples_dropped_total", "Recording rows that reached the recorder but could not be stored (database error, e.g. disk full)."),
            recording_rows_dropped: c("smagrip_recording_rows_dropped_total", "Recording rows the control loop dropped because the recorder's queue was full."),
            store_healthy: reg(&r, IntGauge::new("smagrip_store_healthy", "1 while the last database write succeeded, 0 after a failed one.").expect("valid metric")),
            serial_seen: Default::default(),
            info_labels: Default::default(),
            registry: r,
        }
        .with_label_series()
    }

    /// Pre-create a spring's labelled series so they are exported from the start.
    pub fn add_spring(&self, spring: &str) {
        for a in 0..ACTION_COUNT {
            self.actions.with_label_values(&[spring, &a.to_string()]);
        }
        for k in FaultKind::ALL {
            self.faults.with_label_values(&[spring, k.as_str()]);
        }
        self.switches.with_label_values(&[spring]);
        self.overshoot_events.with_label_values(&[spring]);
        self.fault_latched.with_label_values(&[spring]);
    }

    /// Pre-create the labelled series so they are exported from the start.
    fn with_label_series(self) -> Metrics {
        for o in ["succeeded", "failed", "cancelled", "interrupted"] {
            self.grasp_jobs.with_label_values(&[o]);
        }
        for r in SERIAL_RESULTS {
            self.serial_frames.with_label_values(&[r]);
        }
        for r in crate::server::listener::CloseReason::ALL {
            self.http_connections_closed
                .with_label_values(&[r.as_str()]);
        }
        for op in crate::server::store::WRITE_OPS {
            self.store_errors.with_label_values(&[op]);
        }
        self.store_healthy.set(1);
        self.build_info
            .with_label_values(&[env!("CARGO_PKG_VERSION"), env!("SMAGRIP_GIT_REVISION")])
            .set(1.0);
        // The process's own CPU, memory, file descriptors and threads (process_* on Linux).
        #[cfg(target_os = "linux")]
        if let Err(e) = self.registry.register(Box::new(
            prometheus::process_collector::ProcessCollector::for_self(),
        )) {
            tracing::warn!("process metrics unavailable: {e}");
        }
        self
    }

    /// Bring the serial counters up to date (called at each scrape).
    pub fn sync_serial(&self, link: &crate::engine::serial_backend::LinkShared) {
        use std::sync::atomic::Ordering::Relaxed;
        let c = &link.counters;
        let now = [
            c.frames_ok.load(Relaxed),
            c.crc_errors.load(Relaxed),
            c.cobs_errors.load(Relaxed),
            c.oversized.load(Relaxed),
            c.decode_errors.load(Relaxed),
            c.timeouts.load(Relaxed),
            c.reconnects.load(Relaxed),
        ];
        let mut seen = self.serial_seen.lock().unwrap_or_else(|p| p.into_inner());
        for (i, r) in SERIAL_RESULTS.iter().enumerate() {
            self.serial_frames
                .with_label_values(&[r])
                .inc_by(now[i].saturating_sub(seen[i]));
        }
        self.serial_timeouts.inc_by(now[5].saturating_sub(seen[5]));
        self.serial_reconnects
            .inc_by(now[6].saturating_sub(seen[6]));
        *seen = now;
        self.serial_connected.set(i64::from(link.connected()));
    }

    /// Bring the store's error counts and health up to date (called at each scrape).
    pub fn sync_store(&self, status: &crate::server::store::StoreStatus) {
        for (op, n) in crate::server::store::WRITE_OPS.iter().zip(status.errors) {
            let c = self.store_errors.with_label_values(&[op]);
            c.inc_by(n.saturating_sub(c.get()));
        }
        self.store_healthy.set(i64::from(status.failing.is_none()));
    }

    /// Bring the engine's dropped-row count up to date (called at each scrape).
    pub fn sync_rows_dropped(&self, engine_total: u64) {
        let seen = self.recording_rows_dropped.get();
        self.recording_rows_dropped
            .inc_by(engine_total.saturating_sub(seen));
    }

    /// Spring `spring`'s controller, inference backend and backend (replacing its previous ones).
    pub fn set_info(&self, spring: &str, controller: &str, inference_backend: &str, backend: &str) {
        let mut labels = self.info_labels.lock().unwrap_or_else(|p| p.into_inner());
        labels.insert(
            spring.to_owned(),
            [controller.into(), inference_backend.into(), backend.into()],
        );
        self.info.reset();
        for (s, [c, i, b]) in labels.iter() {
            self.info.with_label_values(&[s, c, i, b]).set(1.0);
        }
    }

    /// The text exposition format.
    pub fn encode(&self) -> String {
        let mut buf = Vec::new();
        // Encoding gathered families into a Vec cannot fail.
        let _ = TextEncoder::new().encode(&self.registry.gather(), &mut buf);
        String::from_utf8(buf).unwrap_or_default()
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics::new()
    }
}

/// Rolling state of one spring's window metrics.
#[derive(Default)]
struct SpringWindow {
    /// (engine time, temperature) over the metrics window.
    recent: VecDeque<(f64, f64)>,
    setpoint_since_s: f64,
    last: Option<TelemetrySample>,
    above: bool,
}

/// Rolling state for the window metrics, per spring.
pub struct MetricsUpdater {
    metrics: Metrics,
    window_s: f64,
    springs: std::collections::HashMap<String, SpringWindow>,
}

impl MetricsUpdater {
    pub fn new(metrics: Metrics, window_s: f64) -> MetricsUpdater {
        MetricsUpdater {
            metrics,
            window_s,
            springs: std::collections::HashMap::new(),
        }
    }

    pub fn lost(&self, n: u64) {
        self.metrics.samples_lost.inc_by(n);
    }

    pub fn on_event(&mut self, event: &EngineEvent) {
        match event {
            EngineEvent::Sample(s) => self.on_sample(s),
            EngineEvent::Fault { fault } => self
                .metrics
                .faults
                .with_label_values(&[fault.spring.as_str(), fault.kind.as_str()])
                .inc(),
            _ => {}
        }
    }

    fn on_sample(&mut self, s: &TelemetrySample) {
        let m = &self.metrics;
        let spring = [s.spring.as_str()];
        m.temperature.with_label_values(&spring).set(s.temp_c);
        m.setpoint
            .with_label_values(&spring)
            .set(s.setpoint_c.unwrap_or(f64::NAN));
        m.duty.with_label_values(&spring).set(s.duty_pct / 100.0);
        m.fan.with_label_values(&spring).set(i64::from(s.fan));
        m.actions
            .with_label_values(&[s.spring.as_str(), &s.action.index().to_string()])
            .inc();
        m.fault_latched
            .with_label_values(&spring)
            .set(i64::from(s.state == EngineState::Fault));
        // At most MAX_SPRINGS names: the engine's springs are fixed at start (a name is
        // allocated once per spring, not per sample).
        if !self.springs.contains_key(&s.spring) {
            self.springs
                .insert(s.spring.clone(), SpringWindow::default());
        }
        let Some(w) = self.springs.get_mut(&s.spring) else {
            return;
        };
        if let Some(prev) = &w.last {
            if prev.action != s.action {
                m.switches.with_label_values(&spring).inc();
            }
            if prev.setpoint_c != s.setpoint_c {
                w.setpoint_since_s = s.t_s;
                w.recent.clear();
            }
        }
        let above = s.setpoint_c.is_some_and(|sp| s.temp_c > sp + 1.0);
        if above && !w.above {
            m.overshoot_events.with_label_values(&spring).inc();
        }
        w.above = above;

        w.recent.push_back((s.t_s, s.temp_c));
        while w
            .recent
            .front()
            .is_some_and(|(t, _)| *t < s.t_s - self.window_s)
        {
            w.recent.pop_front();
        }
        let n = w.recent.len();
        let settled_window = s.t_s - w.setpoint_since_s >= self.window_s;
        let sse = match s.setpoint_c {
            Some(sp) if settled_window && n > 0 => {
                (w.recent.iter().map(|r| r.1).sum::<f64>() / n as f64 - sp).abs()
            }
            _ => f64::NAN,
        };
        m.steady_state_error.with_label_values(&spring).set(sse);
        w.last = Some(s.clone());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::control::ControllerKind;

    fn sample(t_s: f64, temp_c: f64, action: usize) -> TelemetrySample {
        let a = Action::from_index(action).unwrap();
        TelemetrySample {
            t_s,
            setpoint_c: Some(50.0),
            temp_c,
            action: a,
            duty_pct: a.duty_pct(),
            fan: a.is_fan(),
            controller: ControllerKind::Pid,
            state: EngineState::Regulating,
            tick_latency_s: 1e-5,
            tick_lateness_s: 0.0,
            faults: Vec::new(),
            spring: "left".into(),
            experiment: None,
            run: None,
        }
    }

    #[test]
    fn window_metrics_follow_the_samples() {
        let m = Metrics::new();
        m.add_spring("left");
        m.add_spring("right");
        let mut u = MetricsUpdater::new(m.clone(), 10.0);
        for k in 0..60 {
            let t = k as f64 * 0.5;
            u.on_event(&EngineEvent::Sample(sample(
                t,
                if k % 2 == 0 { 50.2 } else { 50.4 },
                2 + k % 2,
            )));
        }
        let sse = m.steady_state_error.with_label_values(&["left"]).get();
        assert!((sse - 0.3).abs() < 0.01, "{sse}");
        // Switching is a counter (its rate is PromQL's job): 60 alternating samples, 59 changes.
        assert_eq!(m.switches.with_label_values(&["left"]).get(), 59);
        // Another spring's samples do not touch the first's windows.
        let mut right = sample(30.0, 20.0, 0);
        right.spring = "right".into();
        u.on_event(&EngineEvent::Sample(right));
        u.on_event(&EngineEvent::Sample(sample(30.0, 51.5, 0)));
        u.on_event(&EngineEvent::Sample(sample(30.5, 51.6, 0)));
        assert_eq!(m.overshoot_events.with_label_values(&["left"]).get(), 1);
        assert_eq!(m.overshoot_events.with_label_values(&["right"]).get(), 0);
        assert_eq!(m.switches.with_label_values(&["left"]).get(), 60);
        let text = m.encode();
        assert!(text.contains("smagrip_actions_total{action=\"11\",spring=\"right\"} 0"));
        assert!(text.contains("smagrip_faults_total{kind=\"heater_runaway\",spring=\"left\"} 0"));
        assert!(text.contains("smagrip_temperature_celsius{spring=\"right\"} 20"));
    }
}
