//! Load benchmark: `cargo bench --bench load [-- CLIENTS SECONDS SPEED SPRINGS]`
//! (defaults 200 clients, 60 s, speed 1, 1 spring).
//!
//! Starts the real daemon on a loopback port with the shipped DQN on every
//! spring (SPRINGS > 1: `[[springs]]` s0, s1, … on the simulator), connects
//! CLIENTS WebSocket clients that read every message, and drives REST traffic
//! (status reads, telemetry-history reads, setpoint writes) from 4 workers
//! while the control loop runs. Reports tick lateness (jitter) p50/p99/max,
//! compute latency, overruns, dropped WebSocket samples and REST latency
//! p50/p99/max. With several springs a tick's compute is every spring's
//! together, and the WebSocket carries a message per spring per tick.
//! Traffic goes to 127.0.0.1 only and stops by itself.

use futures_util::StreamExt;
use smagrip::controllers::ControllerFactory;
use smagrip::dqn::inference::{BackendRequest, DqnModel, init_runtime};
use smagrip::eval::metrics::percentile;
use smagrip::server::{Daemon, ServeConfig};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

fn main() {
    let all: Vec<String> = std::env::args().skip(1).collect();
    // `cargo bench` passes --bench; under `cargo test` run a short smoke pass.
    let full = all.iter().any(|a| a == "--bench");
    let args: Vec<String> = all.into_iter().filter(|a| !a.starts_with("--")).collect();
    let clients: usize = args
        .first()
        .and_then(|a| a.parse().ok())
        .unwrap_or(if full { 200 } else { 5 });
    let seconds: f64 =
        args.get(1)
            .and_then(|a| a.parse().ok())
            .unwrap_or(if full { 60.0 } else { 2.0 });
    let speed: f64 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(1.0);
    let springs: usize = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(1);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    runtime.block_on(run(clients, seconds, speed, springs));
}

async fn run(clients: usize, seconds: f64, speed: f64, springs: usize) {
    init_runtime(&BackendRequest::Auto {
        onnxruntime_lib: None,
    })
    .expect("inference backend");
    let dir = tempfile::tempdir().expect("temp dir");
    let config = ServeConfig {
        listen: "127.0.0.1:0".parse().expect("addr"),
        data_dir: dir.path().to_path_buf(),
        speed,
        telemetry_history_s: seconds * speed + 60.0,
        realtime_priority: std::env::var("SMAGRIP_RT_PRIORITY")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(10),
        // Room for every client of the benchmark (the defaults cap WebSockets at 32).
        max_websocket_clients: clients.max(1),
        max_connections: clients + 64,
        springs: if springs > 1 {
            (0..springs)
                .map(|i| toml::from_str(&format!("name = \"s{i}\"")).expect("a spring"))
                .collect()
        } else {
            Vec::new()
        },
        ..ServeConfig::default()
    };
    let factory = ControllerFactory::new(
        config.controllers,
        Some(DqnModel::embedded().expect("model")),
    );
    let daemon = Daemon::start(config, factory).await.expect("daemon");
    let base = format!("http://{}", daemon.addr);
    let ws_url = format!("ws://{}/api/v1/telemetry/ws", daemon.addr);
    let http = reqwest::Client::new();
    http.put(format!("{base}/api/v1/setpoint"))
        .json(&serde_json::json!({"temp_c": 50}))
        .send()
        .await
        .expect("setpoint");

    let deadline = Instant::now() + Duration::from_secs_f64(seconds);
    let received = Arc::new(AtomicU64::new(0));
    let lagged = Arc::new(AtomicU64::new(0));
    let mut tasks = Vec::new();
    for _ in 0..clients {
        let (url, received, lagged) = (ws_url.clone(), received.clone(), lagged.clone());
        tasks.push(tokio::spawn(async move {
            let Ok((mut ws, _)) = tokio_tungstenite::connect_async(&url).await else {
                return;
            };
            while Instant::now() < deadline {
                match tokio::time::timeout(Duration::from_secs(2), ws.next()).await {
                    Ok(Some(Ok(m))) => {
                        if let Ok(text) = m.to_text() {
                            if text.contains("\"lagged\"") {
                                lagged.fetch_add(1, Ordering::Relaxed);
                            }
                            received.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Ok(_) => break,
                    Err(_) => {}
                }
            }
        }));
    }
    let started = Instant::now();
    let mut workers = Vec::new();
    for w in 0..4 {
        let (http, base) = (http.clone(), base.clone());
        workers.push(tokio::spawn(async move {
            let mut latencies = Vec::new();
            let mut k = 0u64;
            while Instant::now() < deadline {
                let t = Instant::now();
                let is_write = k.is_multiple_of(10);
                let ok = match k % 10 {
                    0 => http
                        .put(format!("{base}/api/v1/setpoint"))
                        .json(&serde_json::json!({"temp_c": 45.0 + ((k / 10 + w) % 10) as f64}))
                        .send()
                        .await
                        .is_ok_and(|r| r.status().is_success()),
                    1 => http
                        .get(format!("{base}/api/v1/telemetry?seconds=30"))
                        .send()
                        .await
                        .is_ok_and(|r| r.status().is_success()),
                    _ => http
                        .get(format!("{base}/api/v1/status"))
                        .send()
                        .await
                        .is_ok_and(|r| r.status().is_success()),
                };
                if ok {
                    latencies.push((is_write, t.elapsed().as_secs_f64() * 1e3));
                }
                k += 1;
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            latencies
        }));
    }
    let mut reads: Vec<f64> = Vec::new();
    let mut writes: Vec<f64> = Vec::new();
    for w in workers {
        for (is_write, ms) in w.await.unwrap_or_default() {
            if is_write {
                writes.push(ms)
            } else {
                reads.push(ms)
            }
        }
    }
    for t in tasks {
        let _ = t.await;
    }
    let elapsed = started.elapsed().as_secs_f64();

    let history: Vec<serde_json::Value> = http
        .get(format!(
            "{base}/api/v1/telemetry?seconds={}",
            seconds * speed + 30.0
        ))
        .send()
        .await
        .expect("history")
        .json()
        .await
        .expect("json");
    // A sample per spring per tick: a tick's lateness is its first sample's, its compute
    // the springs' together (they tick one after the other).
    let mut ticks: Vec<(f64, f64, f64)> = Vec::new();
    for s in &history {
        let (Some(t), Some(late), Some(compute)) = (
            s["t_s"].as_f64(),
            s["tick_lateness_s"].as_f64(),
            s["tick_latency_s"].as_f64(),
        ) else {
            continue;
        };
        match ticks.last_mut() {
            Some(last) if last.0 == t => last.2 += compute,
            _ => ticks.push((t, late, compute)),
        }
    }
    let mut lateness: Vec<f64> = ticks.iter().map(|t| t.1 * 1e3).collect();
    let mut compute: Vec<f64> = ticks.iter().map(|t| t.2 * 1e6).collect();
    lateness.sort_by(f64::total_cmp);
    compute.sort_by(f64::total_cmp);
    reads.sort_by(f64::total_cmp);
    writes.sort_by(f64::total_cmp);
    let stats = daemon.state.engine.stats().clone();
    let daemon_priority = daemon.state.config.realtime_priority;
    let backend = daemon
        .state
        .factory
        .inference_backend()
        .map_or("none".into(), |b| b.to_string());
    daemon.stop().await;

    println!(
        "load benchmark: {springs} spring(s), {clients} WebSocket clients, 4 REST workers, {elapsed:.0} s wall, speed {speed}, DQN on {backend}, control thread priority {}",
        daemon_priority
    );
    println!(
        "control ticks: {} ({} in history), overruns {}",
        stats.ticks.load(Ordering::Relaxed),
        lateness.len(),
        stats.overruns.load(Ordering::Relaxed)
    );
    println!(
        "tick lateness (jitter): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms (budget {:.0} ms)",
        percentile(&lateness, 50.0),
        percentile(&lateness, 99.0),
        lateness.last().copied().unwrap_or(f64::NAN),
        500.0 / speed
    );
    println!(
        "tick compute: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        percentile(&compute, 50.0),
        percentile(&compute, 99.0),
        compute.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "WebSocket: {} messages delivered, {} lag notices",
        received.load(Ordering::Relaxed),
        lagged.load(Ordering::Relaxed)
    );
    for (what, v) in [
        ("REST reads (status, telemetry)", &reads),
        ("REST setpoint writes (answered at the next tick)", &writes),
    ] {
        println!(
            "{what}: {} requests, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            v.len(),
            percentile(v, 50.0),
            percentile(v, 99.0),
            v.last().copied().unwrap_or(f64::NAN)
        );
    }
}
