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

    /// Wait (bounded) until the status satisfies `pred`; returns the last status.
    pub async fn wait_status(
        &self,
        what: &str,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        for _ in 0..400 {
            let s = self.get_json("/api/v1/status").await;
            if pred(&s) {
                return s;
            }
            tokio::time::sleep(std::time::Duration::from_millis(25)).await;
        }
        panic!(
            "timed out waiting for {what}: {}",
            self.get_json("/api/v1/status").await
        );
    }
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
