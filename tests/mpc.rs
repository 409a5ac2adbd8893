//! The model-predictive controller through the binary: the yardstick figures
//! in the nominal sim, and its cost per decision through `smagrip bench mpc`.

mod common_cli;

use common_cli::smagrip;

fn eval(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["eval", "--json"];
    all.extend_from_slice(args);
    let o = smagrip(&all);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn mpc_holds_the_nominal_spring_at_pid_accuracy_with_fewer_switches() {
    let mpc = eval(&["--controller", "mpc"]);
    let pid = eval(&["--controller", "pid"]);
    assert_eq!(mpc["controller"], "mpc");
    let (m, p) = (&mpc["summary"], &pid["summary"]);
    assert!(m["sse_below_50_c"].as_f64().unwrap() <= 0.05, "{m}");
    assert!(m["sse_50_to_70_c"].as_f64().unwrap() <= 0.05, "{m}");
    assert!(m["max_overshoot_c"].as_f64().unwrap() <= 0.5, "{m}");
    assert_eq!(mpc["tracking"]["steps_settled"], 9, "{}", mpc["tracking"]);
    assert!(
        m["mean_switches_per_min"].as_f64().unwrap() < p["mean_switches_per_min"].as_f64().unwrap(),
        "mpc {m} vs pid {p}"
    );
}

#[test]
fn mpc_with_the_plants_lag_and_delay_in_its_model_holds_that_plant() {
    // A plant file with a 2.5 s sensor lag and 1 s actuation delay: the MPC
    // predicts with it and the simulator runs it (the same file).
    let dir = tempfile::tempdir().unwrap();
    let plant = dir.path().join("lagged.toml");
    let o = smagrip(&["plant"]);
    assert!(o.status.success());
    let mut text = String::from_utf8_lossy(&o.stdout).into_owned();
    // `smagrip plant` prints the effective plant file, then derived figures as comments.
    text.push_str(
        "\n[effects.sensor_lag]\ntau_s = 2.5\n\n[effects.actuation_delay]\ndelay_s = 1.0\n",
    );
    std::fs::write(&plant, text).unwrap();
    let r = eval(&["--controller", "mpc", "--plant", plant.to_str().unwrap()]);
    let s = &r["summary"];
    assert!(s["sse_below_50_c"].as_f64().unwrap() <= 0.1, "{s}");
    assert!(s["sse_50_to_70_c"].as_f64().unwrap() <= 0.1, "{s}");
    assert!(s["max_overshoot_c"].as_f64().unwrap() <= 0.6, "{s}");
    assert_eq!(r["tracking"]["steps_settled"], 9, "{}", r["tracking"]);
}

#[test]
fn bench_mpc_reports_percentiles_of_the_decision_cost() {
    let o = smagrip(&["bench", "mpc", "--iterations", "300"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("300 decisions") && out.contains("p99"),
        "{out}"
    );
}
