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
    let o = smagrip(&[
        "eval",
        "--controller",
        "pid",
        "--external-plant",
        &cmd,
        "--json",
        "--record-dir",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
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
    let again = smagrip(&[
        "eval",
        "--controller",
        "pid",
        "--external-plant",
        &cmd,
        "--json",
    ]);
    assert_eq!(again.stdout, o.stdout);
    let other = smagrip(&[
        "eval",
        "--controller",
        "pid",
        "--external-plant",
        &cmd,
        "--json",
        "--seed",
        "9",
    ]);
    assert_ne!(other.stdout, o.stdout);
}

#[test]
fn the_model_based_controller_predicts_with_the_plant_file_it_is_given() {
    // The MPC on the foreign plant with the nominal model (it has no sensor lag
    // and other numbers): it still holds, through its disturbance estimate.
    let o = smagrip(&[
        "eval",
        "--controller",
        "mpc",
        "--external-plant",
        &plant_cmd(""),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["controller"], "mpc");
    let s = &r["summary"];
    assert!(s["sse_50_to_70_c"].as_f64().unwrap() < 0.3, "{s}");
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
