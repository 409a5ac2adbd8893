//! The DQN end to end through the binary: the shipped model, training
//! determinism, model errors, and the acceptance figures in the nominal sim.

use smagrip::dqn::card::ModelCard;
use smagrip::dqn::inference::EMBEDDED_MODEL;
use smagrip::dqn::onnx::read_metadata;
use smagrip::dqn::spec::{RewardConfig, StateScaling, definition_fingerprint};
mod common_cli;

use common_cli::smagrip;

#[test]
fn shipped_model_card_matches_the_current_definitions() {
    let file: ModelCard = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/models/dqn.card.json"))
            .unwrap(),
    )
    .unwrap();
    let paper = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/dqn-paper.onnx"
    ))
    .unwrap();
    let paper_meta = read_metadata(&paper).unwrap();
    let paper_card: ModelCard = serde_json::from_str(
        &paper_meta
            .iter()
            .find(|(k, _)| k == "smagrip.card")
            .unwrap()
            .1,
    )
    .unwrap();
    assert_eq!(
        paper_card.observation,
        smagrip::dqn::observation::ObservationSpec::Paper
    );
    assert!(
        paper_card.matches_current_definitions(),
        "models/dqn-paper.onnx: retrain it"
    );
    let meta = read_metadata(EMBEDDED_MODEL).unwrap();
    let embedded: ModelCard =
        serde_json::from_str(&meta.iter().find(|(k, _)| k == "smagrip.card").unwrap().1).unwrap();
    assert_eq!(
        file, embedded,
        "models/dqn.card.json is not the card inside models/dqn.onnx"
    );
    let current = definition_fingerprint(
        &embedded.observation,
        &embedded.state_scaling,
        &embedded.reward,
    );
    assert_eq!(
        embedded.definition, current,
        "the shipped model was trained for other state/reward/action definitions: retrain it (docs/training.md)"
    );
    assert!(embedded.matches_current_definitions());
    assert_eq!(embedded.state_scaling, StateScaling::default());
    assert_eq!(embedded.reward.goal_mode, RewardConfig::default().goal_mode);
    assert_eq!(embedded.actions.len(), 12);
    assert_eq!(
        embedded.observation.name(),
        "history",
        "the shipped default"
    );
    for key in [
        "smagrip.plant",
        "smagrip.reward",
        "smagrip.hyperparameters",
        "smagrip.state_scaling",
        "smagrip.seed",
        "smagrip.eval_summary",
        "smagrip.observation",
    ] {
        assert!(meta.iter().any(|(k, _)| k == key), "metadata {key} missing");
    }
}

#[test]
fn same_seed_same_model_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("quick.toml");
    std::fs::write(
        &config,
        "episodes = 4\nwarmup_steps = 200\nbatch_size = 32\neval_every = 2\n",
    )
    .unwrap();
    let train = |seed: &str, out: &str| {
        let out_dir = dir.path().join(out);
        let o = smagrip(&[
            "train",
            "--config",
            config.to_str().unwrap(),
            "--seed",
            seed,
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for f in [
            "dqn.onnx",
            "dqn.card.json",
            "dqn.training-log.csv",
            "dqn.learning-curve.svg",
            "dqn.tracking.svg",
        ] {
            assert!(out_dir.join(f).exists(), "{f} not written");
        }
        std::fs::read(out_dir.join("dqn.onnx")).unwrap()
    };
    let a = train("5", "a");
    let b = train("5", "b");
    let c = train("6", "c");
    assert_eq!(a, b, "same seed must give identical model bytes");
    assert_ne!(a, c, "another seed must give another model");
    let log = std::fs::read_to_string(dir.path().join("a/dqn.training-log.csv")).unwrap();
    assert!(
        log.starts_with(
            "episode,setpoint_c,episode_return,length,mean_loss,epsilon,final_error_c,eval_score\n"
        ),
        "{log}"
    );
    assert_eq!(log.lines().count(), 5);
}

#[test]
fn missing_or_malformed_models_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.onnx");
    let o = smagrip(&[
        "eval",
        "--controller",
        "dqn",
        "--model",
        missing.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("cannot read model"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    let garbage = dir.path().join("garbage.onnx");
    std::fs::write(&garbage, b"\x08\x07definitely not onnx").unwrap();
    let o = smagrip(&[
        "eval",
        "--controller",
        "dqn",
        "--model",
        garbage.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not a valid smagrip DQN"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn shipped_dqn_meets_the_acceptance_in_the_nominal_sim() {
    let o = smagrip(&["eval", "--controller", "dqn", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["controller"], "dqn");
    let s = &report["summary"];
    assert!(s["sse_below_50_c"].as_f64().unwrap() <= 0.2, "{s}");
    assert!(s["sse_50_to_70_c"].as_f64().unwrap() <= 0.3, "{s}");
    assert!(s["max_overshoot_c"].as_f64().unwrap() <= 1.0, "{s}");
    assert!(s["mean_switches_per_min"].is_number());
}

/// The integral trim around the network: on a spring whose thermistor reads
/// below it (the synth plant with all eight effects), the network alone holds
/// the reading a few tenths of a degree low at 50–70 °C; with the trim (the
/// default) the reading's mean sits on the setpoint.
#[test]
fn the_integral_trim_removes_the_networks_offset() {
    // The shipped config that runs the network alone (docs/results.md's rows).
    let alone = concat!(env!("CARGO_MANIFEST_DIR"), "/models/dqn-network-only.toml");
    let synth = [
        "--synth-effects",
        "sensor_lag,actuation_delay,latent_heat,enclosure_heating,fan_dynamics,ambient_drift,radiation,power_dependence",
        "--synth-seed",
        "1",
    ];
    let sse = |extra: &[&str]| {
        let mut args = vec!["eval", "--controller", "dqn", "--json"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&synth);
        let o = smagrip(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        report["summary"]["sse_50_to_70_c"].as_f64().unwrap()
    };
    let network_alone = sse(&["--controller-config", alone]);
    let trimmed = sse(&[]);
    assert!(network_alone > 0.15, "network alone: {network_alone}");
    assert!(
        trimmed < 0.05,
        "trimmed: {trimmed} (network alone {network_alone})"
    );
}

/// The reference path to a new setpoint: on a spring whose thermistor lags
/// and whose heater acts late, the network aiming at the setpoint itself
/// heats on until the reading arrives and overshoots; aiming at the default
/// reference (from the reading to the setpoint, `dqn.reference_time_s`) it
/// arrives slowly and overshoots far less.
#[test]
fn the_reference_path_lowers_the_overshoot_under_lag_and_delay() {
    let dir = tempfile::tempdir().unwrap();
    let stepped = dir.path().join("stepped.toml");
    std::fs::write(&stepped, "[dqn]\nreference_time_s = 0.0\n").unwrap();
    let stepped = stepped.to_str().unwrap();
    let overshoot = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--controller",
            "dqn",
            "--json",
            "--synth-effects",
            "sensor_lag,actuation_delay",
            "--synth-seed",
            "2",
        ];
        args.extend_from_slice(extra);
        let o = smagrip(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        (
            report["summary"]["max_overshoot_c"].as_f64().unwrap(),
            report["summary"]["sse_50_to_70_c"].as_f64().unwrap(),
        )
    };
    let (at_setpoint, _) = overshoot(&["--controller-config", stepped]);
    let (on_the_path, sse) = overshoot(&[]);
    assert!(at_setpoint > 0.7, "aiming at the setpoint: {at_setpoint}");
    assert!(
        on_the_path < 0.6,
        "on the reference path: {on_the_path} (at the setpoint {at_setpoint})"
    );
    assert!(sse < 0.05, "and it still holds the setpoint: {sse}");
}

#[test]
fn a_model_whose_observation_this_build_does_not_know_is_refused_by_name() {
    use smagrip::dqn::onnx::{export, read_weights};
    let dir = tempfile::tempdir().unwrap();
    let weights = read_weights(EMBEDDED_MODEL).unwrap();
    let mut meta = read_metadata(EMBEDDED_MODEL).unwrap();
    for (k, v) in meta.iter_mut() {
        if k == "smagrip.card" {
            let mut card: serde_json::Value = serde_json::from_str(v).unwrap();
            card["observation"] = serde_json::json!({"kind": "kalman", "states": 4});
            *v = card.to_string();
        }
    }
    let path = dir.path().join("future.onnx");
    std::fs::write(&path, export(&weights, &meta, "from a newer smagrip")).unwrap();
    let o = smagrip(&["eval", "--model", path.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("observation `kalman`") && err.contains("paper, history"),
        "{err}"
    );

    // A card whose observation does not match the network's input width is refused too.
    let mut meta = read_metadata(EMBEDDED_MODEL).unwrap();
    for (k, v) in meta.iter_mut() {
        if k == "smagrip.card" {
            let mut card: serde_json::Value = serde_json::from_str(v).unwrap();
            card["observation"] = if card["observation"]["kind"] == "history" {
                serde_json::json!({"kind": "paper"})
            } else {
                serde_json::to_value(smagrip::dqn::observation::ObservationSpec::history()).unwrap()
            };
            *v = card.to_string();
        }
    }
    let path = dir.path().join("mismatch.onnx");
    std::fs::write(&path, export(&weights, &meta, "inconsistent")).unwrap();
    let o = smagrip(&["eval", "--model", path.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("input has"), "{err}");
}
