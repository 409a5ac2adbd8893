//! Starts the real daemon in-process on an ephemeral loopback port.

use smagrip::controllers::ControllerFactory;
use smagrip::dqn::inference::{BackendRequest, DqnModel, init_runtime};
use smagrip::server::{Daemon, ServeConfig};
use std::path::Path;

pub struct TestServer {
    pub daemon: Daemon,
    pub base: String,
    pub http: reqwest::Client,
}

pub fn config(data_dir: &Path, speed: f64) -> ServeConfig {
    ServeConfig {
        listen: "127.0.0.1:0".parse().unwrap(),
        data_dir: data_dir.to_path_buf(),
        speed,
        ..ServeConfig::default()
    }
}

/// `config` with a `[[springs]]` table per name (each with the top-level defaults).
#[allow(dead_code)]
pub fn with_springs(mut config: ServeConfig, names: &[&str]) -> ServeConfig {
    config.springs = names
        .iter()
        .map(|name| toml::from_str(&format!("name = \"{name}\"")).expect("a spring table"))
        .collect();
    config
}

pub async fn start(config: ServeConfig) -> TestServer {
    init_runtime(&BackendRequest::Tract).expect("tract backend");
    let model = DqnModel::load_or_embedded(config.model.as_deref()).expect("DQN model");
    let factory = ControllerFactory::new(config.controllers, Some(model));
    let daemon = Daemon::start(config, factory).await.expect("daemon starts");
    let base = format!("http://{}", daemon.addr);
    TestServer {
        daemon,
        base,
        http: reqwest::Client::new(),
    }
}

impl TestServer {
    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    pub async fn get_json(&self, path: &str) -> serde_json::Value {
        let r = self.http.get(self.url(path)).send().await.unwrap();
        assert!(r.status().is_success(), "GET {path}: {}", r.status());
        r.json().await.unwrap()
    }

    /// A mutating request as a script sends it (JSON content type, no Origin);
    /// `body: None` sends none. Returns the status and the JSON answer.
    #[allow(dead_code)]
    pub async fn post_json(
        &self,
        path: &str,
        body: Option<serde_json::Value>,
    ) -> (u16, serde_json::Value) {
        self.send_json(reqwest::Method::POST, path, body).await
    }

    #[allow(dead_code)]
    pub async fn send_json(
        &self,
        method: reqwest::Method,
        path: &str,
        body: Option<serde_json::Value>,
    ) -> (u16, serde_json::Value) {
        let mut r = self
            .http
            .request(method, self.url(path))
            .header("content-type", "application/json");
        if let Some(b) = body {
            r = r.body(b.to_string());
        }
        let r = r.send().await.unwrap();
        let status = r.status().as_u16();
        let text = r.text().await.unwrap();
        (
            status,
            serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
        )
    }

    /// The `/metrics` exposition.
    #[allow(dead_code)]
    pub async fn metrics_text(&self) -> String {
        let r = self.http.get(self.url("/metrics")).send().await.unwrap();
        r.text().await.unwrap()
    }

    /// One sample of the exposition by its series (`name{labels}`); NaN when absent.
    #[allow(dead_code)]
    pub async fn metric(&self, series: &str) -> f64 {
        metric_in(&self.metrics_text().await, series)
    }

    /// `PUT /api/v1/setpoint`, asserting success.
    #[allow(dead_code)]
    pub async fn set_setpoint(&self, temp_c: f64) {
        let r = self
            .http
            .put(self.url("/api/v1/setpoint"))
            .json(&serde_json::json!({ "temp_c": temp_c }))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "setpoint {temp_c}");
    }

    /// `GET path`, whatever it answers.
    #[allow(dead_code)]
    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.http.get(self.url(path)).send().await.unwrap()
    }

    /// `GET path` as text, asserting success.
    #[allow(dead_code)]
    pub async fn get_text(&self, path: &str) -> String {
        let r = self.get(path).await;
        assert!(r.status().is_success(), "GET {path}: {}", r.status());
        r.text().await.unwrap()
    }

    /// Check that `csv` is exactly grasp job `job`'s rows of its run (`GET /runs/{run_id}`):
    /// the run's rows inside the job's engine-time window, none missing, the first at the first
    /// attempt's start and temperature, the last at the job's end, every row at one of its
    /// attempts' temperatures, every attempt inside the window with its wall times. Returns the
    /// window and the whole run's rows.
    #[allow(dead_code)]
    pub async fn assert_is_the_jobs_recording(
        &self,
        job: &serde_json::Value,
        csv: &str,
    ) -> JobWindow {
        let id = &job["id"];
        let run = job["run_id"].as_i64().expect("the job records its run");
        let (header, rows) = csv_rows(csv);
        let (run_header, run_rows) = csv_rows(
            &self
                .get_text(&format!("/api/v1/runs/{run}/recording.csv"))
                .await,
        );
        assert_eq!(header, run_header, "job {id}");
        let t0 = job["run_t0_s"].as_f64().unwrap();
        let (start_t_s, end_t_s) = (
            job["started_t_s"].as_f64().unwrap(),
            job["finished_t_s"].as_f64().unwrap(),
        );
        let expected: Vec<&(f64, String)> = run_rows
            .iter()
            .filter(|(t, _)| *t + t0 >= start_t_s - 1e-6 && *t + t0 <= end_t_s + 1e-6)
            .collect();
        assert!(rows.len() >= 2, "job {id}: {} rows", rows.len());
        assert_eq!(rows.iter().collect::<Vec<_>>(), expected, "job {id}");
        assert!(
            (rows[0].0 + t0 - start_t_s).abs() < 1e-6,
            "job {id}: first row = first attempt's start"
        );
        assert!(
            (rows.last().unwrap().0 + t0 - end_t_s).abs() < 1e-6,
            "job {id}: last row = its end"
        );
        // The control period: the shortest gap (a skipped tick makes one gap two periods long).
        let period = rows
            .windows(2)
            .map(|w| w[1].0 - w[0].0)
            .fold(f64::INFINITY, f64::min);
        // A row may be missing only for a tick the engine counted: a period the pacer skipped
        // (a tick so late it went on with the next; on a loaded machine at this test's speed-up
        // a few milliseconds are enough) or a row dropped at a full recorder queue. Never silently.
        let whole = ((end_t_s - start_t_s) / period).round() as usize + 1;
        let counted = self
            .metric("smagrip_control_ticks_skipped_total")
            .await
            .max(0.0)
            + self
                .metric("smagrip_recording_rows_dropped_total")
                .await
                .max(0.0);
        assert!(
            rows.len() <= whole && (whole - rows.len()) as f64 <= counted,
            "job {id}: {} of {whole} rows, {counted} ticks skipped or rows dropped counted",
            rows.len()
        );
        let attempts = job["attempts"].as_array().unwrap();
        let temps: Vec<f64> = attempts
            .iter()
            .map(|a| a["temp_c"].as_f64().unwrap())
            .collect();
        let setpoint = |l: &str| l.split(',').nth(1).unwrap().parse::<f64>().unwrap();
        assert_eq!(setpoint(&rows[0].1), temps[0], "job {id}");
        assert!(
            rows.iter().all(|(_, l)| temps.contains(&setpoint(l))),
            "job {id}: a row at another setpoint"
        );
        for a in attempts {
            let (a0, a1) = (
                a["started_t_s"].as_f64().unwrap(),
                a["ended_t_s"].as_f64().unwrap(),
            );
            assert!(
                start_t_s - 1e-6 <= a0 && a0 < a1 && a1 <= end_t_s + 1e-6,
                "job {id}: {a}"
            );
            assert!(
                a["started_at"].is_string() && a["ended_at"].is_string(),
                "{a}"
            );
        }
        JobWindow {
            run_t0_s: t0,
            start_t_s,
            end_t_s,
            run_rows,
        }
    }

    /// Wait (bounded) until the status satisfies `pred`; returns the last status.
    pub async fn wait_status(
        &self,
        what: &str,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        self.wait_json("/api/v1/status", what, 400, pred).await
    }

    /// Wait (bounded) until the run list (`GET /api/v1/runs`, newest first)
    /// satisfies `pred`; returns it. The recorder stores a run's end a moment
    /// after the loop has ended it.
    #[allow(dead_code)]
    pub async fn wait_runs(
        &self,
        what: &str,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        self.wait_json("/api/v1/runs", what, 200, pred).await
    }

    /// Poll `GET path` every 25 ms, at most `tries` times, until `pred` holds.
    async fn wait_json(
        &self,
        path: &str,
        what: &str,
        tries: usize,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        for _ in 0..tries {
            let v = self.get_json(path).await;
            if pred(&v) {
                return v;
            }
            tokio::time::sleep(std::time::Duration::from_millis(25)).await;
        }
        panic!(
            "timed out waiting for {what}: {}",
            self.get_json(path).await
        );
    }
}

/// What [`TestServer::assert_is_the_jobs_recording`] found.
#[allow(dead_code)]
pub struct JobWindow {
    pub run_t0_s: f64,
    pub start_t_s: f64,
    pub end_t_s: f64,
    /// The whole run's rows, each with its `t_s`.
    pub run_rows: Vec<(f64, String)>,
}

/// The header and the data rows of a canonical CSV, each row with its `t_s` (first column).
#[allow(dead_code)]
pub fn csv_rows(csv: &str) -> (String, Vec<(f64, String)>) {
    let mut lines = csv.lines();
    let header = lines.next().unwrap_or_default().to_owned();
    let rows = lines
        .map(|l| (l.split(',').next().unwrap().parse().unwrap(), l.to_owned()))
        .collect();
    (header, rows)
}

/// One sample of an exposition by its series (`name{labels}`); NaN when absent.
#[allow(dead_code)]
pub fn metric_in(text: &str, series: &str) -> f64 {
    text.lines()
        .find(|l| l.starts_with(series))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN)
}
