//! `smagrip eval --external-plant`: a plant in another process (a small
//! Python model with physics of its own, tests/plants/spring.py), driven in
//! lockstep over stdin/stdout; its JSON and recordings are those of a
//! built-in plant, and its mistakes end the run with the line named.

mod common_cli;

use common_cli::smagrip;

fn plant_cmd(mode: &str) -> String {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/plants/spring.py");
    if mode.is_empty() {
        format!("python3 {script}")
    } else {
        format!("SPRING_MODE={mode} python3 {script}")
    }
}

/// `eval --controller KIND --external-plant PLANT --json EXTRA…`, which must succeed.
fn eval_external(kind: &str, plant: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "eval",
        "--controller",
        kind,
        "--external-plant",
        plant,
        "--json",
    ];
    args.extend_from_slice(extra);
    let o = smagrip(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

fn json_keys(v: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
    if let Some(map) = v.as_object() {
        for (k, child) in map {
            let path = format!("{prefix}/{k}");
            out.push(path.clone());
            json_keys(child, &path, out);
        }
    }
}

#[test]
fn an_external_python_plant_is_evaluated_like_a_built_in_one() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let cmd = plant_cmd("");
    let o = eval_external("pid", &cmd, &["--record-dir", rec.to_str().unwrap()]);
    let external: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let builtin = smagrip(&["eval", "--controller", "pid", "--json"]);
    let builtin: serde_json::Value = serde_json::from_slice(&builtin.stdout).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    json_keys(&external, "", &mut a);
    json_keys(&builtin, "", &mut b);
    assert_eq!(a, b, "the JSON report has the built-in plant's shape");
    assert!(
        external["plant"].as_str().unwrap().contains("spring.py"),
        "{}",
        external["plant"]
    );
    // PID holds the foreign plant: it is a plant, not a stub.
    let s = &external["summary"];
    assert!(s["sse_below_50_c"].as_f64().unwrap() < 0.2, "{s}");
    assert!(s["sse_50_to_70_c"].as_f64().unwrap() < 0.2, "{s}");
    assert_eq!(
        external["tracking"]["steps_settled"], 9,
        "{}",
        external["tracking"]
    );

    // Recordings: the canonical CSV, one row per period, the setpoint held.
    let sp50 = std::fs::read_to_string(rec.join("sp50.csv")).unwrap();
    let mut lines = sp50.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,setpoint_c,action,duty_pct,fan,temp_c"
    );
    assert_eq!(lines.count(), 1200);
    assert!(rec.join("tracking.csv").exists());

    // Deterministic for a seed: the seed reaches the plant through SMAGRIP_SEED.
    let again = eval_external("pid", &cmd, &[]);
    assert_eq!(again.stdout, o.stdout);
    let other = eval_external("pid", &cmd, &["--seed", "9"]);
    assert_ne!(other.stdout, o.stdout);
}

#[test]
fn the_model_based_controller_predicts_with_the_plant_file_it_is_given() {
    // The Python spring's thermistor lags 1.5 s. With the nominal plant file (no
    // lag) the MPC holds it through its disturbance estimate but brakes late;
    // told about the lag with `--plant`, it brakes in time.
    let dir = tempfile::tempdir().unwrap();
    let lagged = dir.path().join("lagged.toml");
    let plant = smagrip(&["plant"]);
    assert!(plant.status.success());
    let mut text = String::from_utf8_lossy(&plant.stdout).into_owned();
    text.push_str("\n[effects.sensor_lag]\ntau_s = 1.5\n");
    std::fs::write(&lagged, text).unwrap();
    let summary = |extra: &[&str]| {
        let o = eval_external("mpc", &plant_cmd(""), extra);
        let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(r["controller"], "mpc");
        r["summary"].clone()
    };
    let nominal = summary(&[]);
    let told = summary(&["--plant", lagged.to_str().unwrap()]);
    for s in [&nominal, &told] {
        assert!(s["sse_below_50_c"].as_f64().unwrap() < 0.05, "{s}");
        assert!(s["sse_50_to_70_c"].as_f64().unwrap() < 0.05, "{s}");
    }
    let over = |s: &serde_json::Value| s["max_overshoot_c"].as_f64().unwrap();
    assert!(over(&told) < 0.5, "{told}");
    assert!(
        over(&told) < over(&nominal),
        "lag-aware {told} vs nominal {nominal}"
    );
}

/// Run eval with PID on `plant`; it must fail; its stderr.
fn failing_eval(plant: &str) -> String {
    let o = smagrip(&["eval", "--controller", "pid", "--external-plant", plant]);
    assert!(!o.status.success(), "eval on `{plant}` succeeded");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_plant_that_breaks_the_protocol_ends_the_run_naming_the_line() {
    let err = failing_eval(&plant_cmd("garbage"));
    assert!(
        err.contains("line 6") && err.contains("overheated!") && err.contains("35 °C"),
        "{err}"
    );
    let err = failing_eval(&plant_cmd("exit"));
    assert!(
        err.contains("ended after line 5") || err.contains("cannot send"),
        "{err}"
    );
    let err = failing_eval("exec /nonexistent/plant-binary");
    assert!(err.contains("external plant"), "{err}");
}
