//! Serial-link latency over a real pty: `cargo bench --bench serial [-- N]` (default 2000).
//!
//! Starts `smagrip mcu-emulator`, opens its pty as the host does, and for every
//! Sample frame that arrives: decodes it, runs the shipped DQN on it, encodes
//! and writes the Command — measuring **sample-in → command-out** on the host.
//! It also measures **command-out → confirmed**, until a Sample echoes the
//! command's sequence number (bounded below by the MCU's 100 ms sample period).

use prost::Message;
use smagrip::control::{Controller, ObservationBuilder};
use smagrip::dqn::inference::{BackendRequest, DqnModel, init_runtime};
use smagrip::eval::metrics::percentile;
use smagrip::mcu::frame::{Decoder, encode_message};
use smagrip::mcu::{link, pb};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

fn main() {
    let all: Vec<String> = std::env::args().skip(1).collect();
    let full = all.iter().any(|a| a == "--bench");
    let n: usize = all
        .iter()
        .find_map(|a| a.parse().ok())
        .unwrap_or(if full { 2000 } else { 20 });
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(run(n));
}

async fn run(n: usize) {
    let dir = tempfile::tempdir().expect("dir");
    let link_path = dir.path().join("tty");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_smagrip"))
        .args(["mcu-emulator", "--link", link_path.to_str().expect("path")])
        .env("SMAGRIP_LOG", "warn")
        .spawn()
        .expect("emulator");
    while !link_path.exists() {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    init_runtime(&BackendRequest::Auto {
        onnxruntime_lib: None,
    })
    .expect("inference");
    let mut dqn = DqnModel::embedded()
        .expect("model")
        .controller(smagrip::control::DqnConfig::default())
        .expect("controller");
    let mut port = tokio_serial::SerialStream::open(&tokio_serial::new(
        link_path.to_str().expect("path"),
        115_200,
    ))
    .expect("open pty");
    port.write_all(&encode_message(&link::hello(1)))
        .await
        .expect("hello");

    let mut decoder = Decoder::new();
    let mut observer = ObservationBuilder::new();
    let mut buf = [0u8; 512];
    let (mut in_out, mut confirm) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let mut seq = 0u32;
    let mut sent_at: Option<(u32, Instant)> = None;
    while in_out.len() < n {
        let got = tokio::time::timeout(Duration::from_secs(2), port.read(&mut buf)).await;
        let Ok(Ok(len)) = got else { break };
        let arrived = Instant::now();
        let mut frames = Vec::new();
        decoder.feed(&buf[..len], |r| frames.push(r));
        for f in frames.into_iter().flatten() {
            let Ok(pb::McuFrame {
                body: Some(pb::mcu_frame::Body::Sample(s)),
            }) = pb::McuFrame::decode(f.as_slice())
            else {
                continue;
            };
            if let Some((want, t)) = sent_at
                && s.command_seq == want
            {
                confirm.push(t.elapsed().as_secs_f64() * 1e3);
                sent_at = None;
            }
            let obs = observer.observe(0.0, 0.1, 50.0, f64::from(s.temp_centi_c) / 100.0);
            let action = dqn.decide(&obs);
            seq += 1;
            port.write_all(&encode_message(&link::command(
                seq,
                0,
                action.actuation(),
                1000,
            )))
            .await
            .expect("write");
            in_out.push(arrived.elapsed().as_secs_f64() * 1e6);
            if sent_at.is_none() {
                sent_at = Some((seq, Instant::now()));
            }
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    in_out.sort_by(f64::total_cmp);
    confirm.sort_by(f64::total_cmp);
    println!(
        "serial link over a pty, DQN on {}: {} samples",
        dqn.backend(),
        in_out.len()
    );
    println!(
        "sample-in -> command-out (host: decode, DQN, encode, write): p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        percentile(&in_out, 50.0),
        percentile(&in_out, 99.0),
        in_out.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "command-out -> confirmed by a Sample: p50 {:.1} ms, p99 {:.1} ms ({} commands)",
        percentile(&confirm, 50.0),
        percentile(&confirm, 99.0),
        confirm.len()
    );
}
