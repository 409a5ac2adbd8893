//! What `sysid --out DIR` writes: the improved plant file, a Markdown report
//! with SVG figures, and the JSON.
//!
//! - `improved-plant.toml`: loadable with `--plant` by sim, eval, train and serve;
//! - `report.md`: findings in words, RMSE table, parameters with uncertainty,
//!   residuals by regime before and after, the candidates tried;
//! - `trajectories.svg`, `residual-by-temperature.svg`: the figures it embeds;
//! - `holdout.csv`: the held-out samples with both models' replay, to plot or
//!   inspect the residual that is left (`t_s,measured_c,nominal_c,improved_c`);
//! - `report.json`: the same content as `--json`.

use super::{Analysis, RegimeStat, SysidReport, figures};
use std::fmt::Write as _;
use std::path::Path;

/// A report that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    #[error("cannot serialise the report: {0}")]
    Json(#[from] serde_json::Error),
}

fn write(path: &Path, text: &str) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// The improved plant as a commented plant file.
pub fn plant_file_text(a: &Analysis) -> String {
    let r = &a.report;
    let mut out = String::new();
    let _ = writeln!(out, "# smagrip plant file written by `smagrip sysid`.");
    if let Some(spring) = &r.spring {
        let _ = writeln!(
            out,
            "# Identified from spring {spring}'s recording: use it as that spring's `plant` in [[springs]]."
        );
    }
    let _ = writeln!(
        out,
        "# Calibrated on {} samples; held-out RMSE {:.3} °C (calibrated nominal model: {:.3} °C).",
        r.fitted_samples(),
        r.improved.holdout_rmse_c,
        r.nominal.holdout_rmse_c
    );
    if r.findings.is_empty() {
        let _ = writeln!(
            out,
            "# No missing physics was found: this is the calibrated nominal model."
        );
    } else {
        let names: Vec<&str> = r.findings.iter().map(|f| f.effect.name()).collect();
        let _ = writeln!(out, "# Effects found and modelled: {}.", names.join(", "));
    }
    let _ = writeln!(
        out,
        "# Load it with --plant FILE (serve, eval, train, run, mcu-emulator).\n"
    );
    out.push_str(&a.improved.plant.to_toml_string());
    out
}

fn regime_table(out: &mut String, before: &[RegimeStat], after: &[RegimeStat]) {
    let _ = writeln!(
        out,
        "| family | regime | samples | mean before (°C) | RMS before (°C) | share of error before | mean after (°C) | RMS after (°C) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
    let mut rows: Vec<&RegimeStat> = before.iter().collect();
    rows.sort_by(|a, b| b.concentration.total_cmp(&a.concentration));
    for s in rows {
        let after = after
            .iter()
            .find(|x| x.family == s.family && x.regime == s.regime);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {:+.3} | {:.3} | {:.0} % | {} | {} |",
            s.family,
            s.regime,
            s.samples,
            s.mean_residual_c,
            s.rms_residual_c,
            100.0 * s.share_of_error,
            after.map_or("–".to_owned(), |x| format!("{:+.3}", x.mean_residual_c)),
            after.map_or("–".to_owned(), |x| format!("{:.3}", x.rms_residual_c)),
        );
    }
}

/// The report in Markdown.
pub fn markdown(a: &Analysis, plant_file: &str) -> String {
    let r: &SysidReport = &a.report;
    let mut out = String::new();
    let _ = writeln!(out, "# Sim-vs-real mismatch report\n");
    if let Some(spring) = &r.spring {
        let _ = writeln!(
            out,
            "Spring **{spring}** of the gripper (its recording alone: each spring is identified on its own).\n"
        );
    }
    let holdout = match (r.holdout == "split", r.fitted.len() > 1) {
        (true, false) => "the last 30 % of the recording (the model runs on from the fitted part)",
        (true, true) => {
            "the last 30 % of the session and of each experiment (the model runs on from the fitted part)"
        }
        (false, false) => "a separate recording",
        (false, true) => "a separate recording and the last 30 % of each experiment",
    };
    let _ = writeln!(
        out,
        "{} samples fitted by open-loop replay of the recorded actuations; held out: {} ({} samples). Measurement noise estimated at {:.3} °C. Analysis took {:.1} s.\n",
        r.fitted_samples(),
        holdout,
        r.holdout_samples,
        r.noise_c,
        r.elapsed_s
    );
    if r.fitted.len() > 1 {
        let _ = writeln!(
            out,
            "Fitted together, each replayed from its own first reading (each experiment's last 30 % is held out with the session's){}:\n\n| recording | samples fitted | RMSE nominal → improved (°C) | samples held out | held-out RMSE nominal → improved (°C) | room vs the session's (°C) |\n|---|---|---|---|---|---|",
            if r.fitted.iter().any(|f| f.room_offset_c.is_some()) {
                "; each experiment's room fitted as an offset from the session's"
            } else {
                "; one room for all of them"
            }
        );
        for f in &r.fitted {
            let room = match (f.room_offset_c, f.room_offset_std_c) {
                (Some(v), Some(s)) => format!("{v:+.2} ± {s:.3}"),
                _ if f.recording == "session" => "—".to_owned(),
                _ => "shared".to_owned(),
            };
            let _ = writeln!(
                out,
                "| {} | {} | {:.3} → {:.3} | {} | {:.3} → {:.3} | {room} |",
                f.recording,
                f.samples,
                f.nominal_rmse_c,
                f.improved_rmse_c,
                f.holdout_samples,
                f.nominal_holdout_rmse_c,
                f.improved_holdout_rmse_c
            );
        }
        let _ = writeln!(out);
    }
    let _ = writeln!(out, "## Findings\n");
    if r.findings.is_empty() {
        let _ = writeln!(
            out,
            "No candidate effect lowered the held-out error significantly: the calibrated nominal model explains this recording down to its noise.\n"
        );
    }
    for f in &r.findings {
        let _ = writeln!(out, "- **{}** — {}", f.effect, f.evidence);
    }
    let _ = writeln!(
        out,
        "\n## What this recording can tell about each candidate\n"
    );
    let _ = writeln!(
        out,
        "| candidate | verdict | evidence | the experiment that would tell |"
    );
    let _ = writeln!(out, "|---|---|---|---|");
    for v in &r.verdicts {
        let kind = match v.verdict {
            super::VerdictKind::Found => "found",
            super::VerdictKind::NotNeeded => "not needed",
            super::VerdictKind::NotIdentifiable => "**not identifiable**",
        };
        let _ = writeln!(
            out,
            "| {} | {kind} | {} | {} |",
            v.effect,
            v.detail.replace('|', "/"),
            v.experiment.unwrap_or("–")
        );
    }
    let _ = writeln!(out, "\n## Where the calibrated nominal model is wrong\n");
    for s in &r.mismatch_summary {
        let _ = writeln!(out, "- {s}");
    }
    let _ = writeln!(out, "\n## RMSE\n");
    let _ = writeln!(out, "| model | fit RMSE (°C) | held-out RMSE (°C) |");
    let _ = writeln!(out, "|---|---|---|");
    let _ = writeln!(
        out,
        "| calibrated nominal (paper's model) | {:.3} | {:.3} |",
        r.nominal.rmse_c, r.nominal.holdout_rmse_c
    );
    let effects: Vec<&str> = r.improved.effects.iter().map(|e| e.name()).collect();
    let _ = writeln!(
        out,
        "| improved ({}) | {:.3} | {:.3} |\n",
        if effects.is_empty() {
            "nothing added".to_owned()
        } else {
            effects.join(" + ")
        },
        r.improved.rmse_c,
        r.improved.holdout_rmse_c
    );
    let _ = writeln!(
        out,
        "Predicted from the model-predictive controller's observer (re-anchored on every \
         reading, the recorded actuations applied), the held-out reading some seconds ahead \
         (noise {:.3} °C):\n\n\
         | horizon (s) | calibrated nominal (°C) | improved (°C) | predictions |\n\
         |---|---|---|---|",
        r.noise_c
    );
    for h in &r.prediction.horizons {
        let _ = writeln!(
            out,
            "| {:.0} | {} | {} | {} |",
            h.horizon_s,
            c_or_dash(h.nominal_rmse_c),
            c_or_dash(h.improved_rmse_c),
            h.improved_predictions
        );
    }
    let rates = |o: &super::predict::ObserverRates| {
        format!(
            "states × {}, room {} °C/√s, unmodelled heat {} W/√s",
            o.state_noise_scale, o.room_noise_c, o.disturbance_noise_w
        )
    };
    let _ = writeln!(
        out,
        "\nThe observer's rates, chosen on the fitted part at {:.0} s: nominal {}; improved {}.\n",
        super::predict::TUNING_HORIZON_S,
        rates(&r.prediction.nominal_observer),
        rates(&r.prediction.improved_observer)
    );
    let _ = writeln!(
        out,
        "![measured vs nominal vs improved](trajectories.svg)\n\n\
         The held-out samples with both models' replay are in `holdout.csv` \
         (`t_s,measured_c,nominal_c,improved_c`), to look at what is left.\n"
    );
    let _ = writeln!(
        out,
        "![residual by temperature](residual-by-temperature.svg)\n"
    );
    if !a.steps.is_empty() {
        let _ = writeln!(
            out,
            "Where each kept step did its work (RMS residual by regime on the fitted data, red before, blue after):\n"
        );
        for (k, step) in a.steps.iter().enumerate() {
            let file = step_figure(k, step);
            let _ = writeln!(out, "![step {}]({file})\n", k + 1);
        }
    }
    let _ = writeln!(
        out,
        "## Parameters (± one standard error, widened for correlated residuals)\n"
    );
    let _ = writeln!(out, "| parameter | calibrated nominal | improved |");
    let _ = writeln!(out, "|---|---|---|");
    for (k, v) in &r.nominal.params {
        let u = r.nominal.uncertainty.get(k).copied().unwrap_or(f64::NAN);
        let imp = r
            .improved
            .params
            .get(k)
            .map_or("–".to_owned(), |x| format!("{x:.4}"));
        let _ = writeln!(out, "| {k} | {v:.4} ± {u:.2} | {imp} |");
    }
    for f in &r.findings {
        for (k, v) in &f.params {
            let u = f.uncertainty.get(k).copied().unwrap_or(f64::NAN);
            let _ = writeln!(out, "| {}.{k} | – | {v:.4} ± {u:.3} |", f.effect);
        }
    }
    if r.refit {
        let _ = writeln!(
            out,
            "\n## Candidates tried\n\nNone: the plant file's effects were refitted as they are (`--refit`), without a search.\n"
        );
    } else {
        candidates_table(&mut out, &r.candidates);
    }
    let _ = writeln!(
        out,
        "\n## Residuals by regime (fitted data), before and after\n"
    );
    regime_table(&mut out, &r.mismatch, &r.improved.mismatch);
    let _ = writeln!(out, "\n## Improved plant file\n");
    let _ = writeln!(
        out,
        "`{plant_file}` — load it with `--plant` in `serve`, `eval`, `train`, `run` and `mcu-emulator`."
    );
    out
}

/// The search's trials, round by round.
fn candidates_table(out: &mut String, candidates: &[super::CandidateTrial]) {
    let _ = writeln!(out, "\n## Candidates tried (greedy forward selection)\n");
    let _ = writeln!(
        out,
        "A candidate passes when the held-out RMSE falls by at least 10 %, the BIC falls, the error it explains exceeds the measurement noise, and no parameter of the term is pinned at the edge of its physical range. Of those that pass in a round the lowest held-out RMSE is kept (\"yes\" in the last column), unless another is within {:.0} % of it (a tie the held-out part cannot decide) and lower on ΔBIC by more than {:.0}: then that one.\n",
        100.0 * super::select::HOLDOUT_TIE,
        super::select::BIC_DECISIVE
    );
    let _ = writeln!(
        out,
        "| round | effect | fit RMSE (°C) | held-out RMSE (°C) | held-out gain | ΔBIC | accepted |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|");
    for t in candidates {
        let _ = writeln!(
            out,
            "| {} | {} | {:.3} | {:.3} | {:+.0} % | {:.0} | {} |",
            t.round,
            match t.form {
                Some(form) => format!("{} ({form})", super::select::describe(&t.effects)),
                None => super::select::describe(&t.effects),
            },
            t.rmse_c,
            t.holdout_rmse_c,
            100.0 * t.holdout_gain,
            t.delta_bic,
            if t.accepted {
                t.kept_over.as_ref().map_or("yes".to_owned(), |over| {
                    format!(
                        "yes, over {} (a held-out tie, decided by the ΔBIC)",
                        super::select::describe(over)
                    )
                })
            } else {
                t.pinned
                    .clone()
                    .map_or(String::new(), |p| format!("no: {p}"))
            }
        );
    }
}

/// File name of the figure for kept step `k`.
fn step_figure(k: usize, step: &super::Step) -> String {
    let names: Vec<&str> = step.effects.iter().map(|e| e.name()).collect();
    format!("step-{}-{}.svg", k + 1, names.join("+"))
}

/// The held-out samples, measured and replayed by both models, as CSV.
pub fn holdout_csv(a: &Analysis) -> String {
    let mut out = String::from("t_s,measured_c,nominal_c,improved_c\n");
    let trace = &a.holdout_trace;
    for i in a.holdout_ranges.iter().flat_map(|r| r.clone()) {
        let _ = writeln!(
            out,
            "{:.3},{:.4},{:.4},{:.4}",
            trace.t_s[i], trace.measured_c[i], a.nominal.holdout_sim[i], a.improved.holdout_sim[i]
        );
    }
    out
}

/// Write everything into `dir`; sets `report.improved.plant_file`.
pub fn write_all(a: &mut Analysis, dir: &Path) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let plant_path = dir.join("improved-plant.toml");
    write(&plant_path, &plant_file_text(a))?;
    a.report.improved.plant_file = Some(plant_path.display().to_string());
    figures::trajectories(&dir.join("trajectories.svg"), a)?;
    figures::residual_by_temperature(&dir.join("residual-by-temperature.svg"), a)?;
    for (k, step) in a.steps.iter().enumerate() {
        figures::residual_by_regime(&dir.join(step_figure(k, step)), a, step)?;
    }
    write(&dir.join("holdout.csv"), &holdout_csv(a))?;
    write(&dir.join("report.md"), &markdown(a, "improved-plant.toml"))?;
    write(
        &dir.join("report.json"),
        &serde_json::to_string_pretty(&a.report)?,
    )?;
    Ok(())
}

/// A temperature to three decimals, or "–" where there was nothing to score
/// (a recording too short for the horizon).
pub fn c_or_dash(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "–".to_owned()
    }
}
