//! `smagrip adapt` end to end on a short concealed-effect recording: it
//! identifies, trains, compares and writes a model the daemon's loaders take.
//! (The acceptance figures on 40-minute recordings are benchmarks, in
//! docs/results.md, not timed tests.)

mod common_cli;

use common_cli::smagrip;
use std::path::Path;
use std::process::Output;

/// `smagrip adapt --recording REC --out OUT` with `extra` flags.
fn adapt(rec: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "adapt",
        "--recording",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    smagrip(&args)
}

/// A recording of the lag + delay plant of seed 11: session `session`, `minutes` long.
fn synth_lag_and_delay(session: u32, minutes: u32, out: &Path) {
    let (session, minutes) = (session.to_string(), minutes.to_string());
    let o = smagrip(&[
        "synth",
        "--effects",
        "sensor_lag,actuation_delay",
        "--seed",
        "11",
        "--session",
        &session,
        "--minutes",
        &minutes,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn adapt_writes_a_loadable_model_a_plant_file_and_a_before_after_report() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("gripper.csv");
    synth_lag_and_delay(0, 20, &rec);
    let out = dir.path().join("adapted");
    let o = adapt(&rec, &out, &["--episodes", "12"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    // Progress is shown while it runs, stage by stage.
    for stage in ["[1/3] identified", "[2/3] training", "[3/3] evaluating MPC"] {
        assert!(stderr.contains(stage), "no `{stage}` in {stderr}");
    }
    for f in [
        "dqn.onnx",
        "dqn.card.json",
        "improved-plant.toml",
        "report.md",
        "sysid/report.md",
        "dqn.learning-curve.svg",
        "tracking-adapted-dqn.svg",
        "tracking-mpc.svg",
    ] {
        assert!(out.join(f).exists(), "{f} not written");
    }
    let plant = std::fs::read_to_string(out.join("improved-plant.toml")).unwrap();
    assert!(plant.contains("[effects.sensor_lag]"), "{plant}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for row in ["| previous DQN |", "| adapted DQN |", "| PID |", "| MPC |"] {
        assert!(report.contains(row), "no {row} in {report}");
    }
    // Twelve episodes train a model far worse than the shipped one on the
    // improved plant, so adapt keeps the shipped one as dqn.onnx, says so, and
    // writes the trained one beside it.
    assert!(
        report.contains("`dqn.onnx` is the previous model**: on the improved plant it scores"),
        "{report}"
    );
    let shipped = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/models/dqn.onnx")).unwrap();
    assert_eq!(std::fs::read(out.join("dqn.onnx")).unwrap(), shipped);
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("dqn-trained.card.json")).unwrap())
            .unwrap();
    assert_eq!(card["observation"]["kind"], "history");
    assert_eq!(card["training"]["episodes"], 12, "{}", card["training"]);
    assert!(
        card["plant"]["effects"]["sensor_lag"].is_object(),
        "{}",
        card["plant"]
    );
    assert!(out.join("dqn-trained.onnx").exists());

    // What it wrote is what eval and serve load.
    for model in ["dqn.onnx", "dqn-trained.onnx"] {
        let o = smagrip(&[
            "eval",
            "--model",
            out.join(model).to_str().unwrap(),
            "--plant",
            out.join("improved-plant.toml").to_str().unwrap(),
            "--json",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(r["controller"], "dqn");
    }

    // A model that predicts the recording worse than the trust limit decides
    // nothing: the previous model stays, whatever the scores, and the report
    // says why. (Here the limit is set below any real identification's error.)
    // It is also given an experiment on the same plant, identified with the recording.
    let experiment = dir.path().join("experiment.csv");
    synth_lag_and_delay(1, 4, &experiment);
    let untrusted = dir.path().join("untrusted");
    let o = adapt(
        &rec,
        &untrusted,
        &[
            "--episodes",
            "12",
            "--trusted-holdout-rmse-c",
            "0.001",
            "--experiment",
            experiment.to_str().unwrap(),
            "--room-per-experiment",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sysid: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(untrusted.join("sysid/report.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        sysid["fitted"][1]["recording"], "experiment 1",
        "{}",
        sysid["fitted"]
    );
    // The same room, fitted apart (`--room-per-experiment` reaches sysid): an offset near 0.
    let offset = sysid["fitted"][1]["room_offset_c"]
        .as_f64()
        .expect("the experiment's room offset");
    assert!(offset.abs() < 1.0, "{offset}");
    let report = std::fs::read_to_string(untrusted.join("report.md")).unwrap();
    assert!(
        report.contains("the improved plant predicts the held-out data with")
            && report.contains("more than the 0.00 °C up to which"),
        "{report}"
    );
    assert_eq!(std::fs::read(untrusted.join("dqn.onnx")).unwrap(), shipped);
    assert!(untrusted.join("dqn-trained.onnx").exists());

    // A limit that is not a positive temperature is refused, naming the flag.
    let o = adapt(
        &rec,
        &dir.path().join("refused"),
        &["--trusted-holdout-rmse-c", "0"],
    );
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--trusted-holdout-rmse-c"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
