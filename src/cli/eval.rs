//! `smagrip eval`.

use super::{ControllerArg, PlantArg};
use anyhow::Context;
use clap::Args;
use smagrip::engine::{Backend, ExternalBackend};
use smagrip::eval::{PlantFailure, Protocol, evaluate, evaluate_on, perturbed_plants, robustness};
use smagrip::plant::EffectKind;
use smagrip::synth::{TruthSpec, truth_backend};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub controller: ControllerArg,
    #[command(flatten)]
    pub plant: PlantArg,
    /// Seed of the plant's sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the machine-readable JSON report instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write every test's canonical recording (sp35.csv … sp70.csv, tracking.csv) here.
    #[arg(long, value_name = "DIR")]
    pub record_dir: Option<PathBuf>,
    /// Also draw the tracking run and the 50 °C steady-state test as SVG here.
    #[arg(long, value_name = "DIR")]
    pub plot_dir: Option<PathBuf>,
    /// Run the protocol on the perturbed plants (h ±20 %, power ±10 %, ambient 18/30 °C) instead.
    #[arg(long)]
    pub robustness: bool,
    /// Run it on `smagrip synth`'s concealed-effect plant with these hidden effects instead
    /// (comma-separated), e.g. to compare DQNs trained on the nominal and the improved plant.
    #[arg(long, value_name = "LIST", conflicts_with = "robustness")]
    pub synth_effects: Option<String>,
    /// Seed of that concealed-effect plant (as `smagrip synth --seed`).
    #[arg(long, default_value_t = 1, requires = "synth_effects")]
    pub synth_seed: u64,
    /// Run it on a plant in another process instead: CMD (run with `sh -c`, afresh for each
    /// test, SMAGRIP_PERIOD_S and SMAGRIP_SEED in its environment) prints the first
    /// temperature, then one per action index it reads on stdin (docs/eval.md). `--plant`
    /// then names the model the MPC predicts with.
    #[arg(long, value_name = "CMD", conflicts_with_all = ["robustness", "synth_effects"])]
    pub external_plant: Option<String>,
}

/// A bar on a terminal (one step per test: 8 setpoints and the tracking run per plant);
/// nothing when stderr is redirected.
fn progress(tests: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    let bar = indicatif::ProgressBar::new(tests);
    if std::io::stderr().is_terminal() {
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "evaluating {elapsed_precise} [{bar:30}] {pos}/{len} tests",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let plant = args.plant.load()?;
    let factory = args.controller.factory(&plant)?;
    let kind = args.controller.controller;
    // Every test builds a fresh controller: that is where the bar moves.
    let tests_per_plant = Protocol::default().setpoints_c.len() as u64 + 1;
    if args.robustness {
        let bar = progress(tests_per_plant * perturbed_plants(&plant).len() as u64);
        let report = robustness(&plant, args.seed, &Protocol::default(), || {
            bar.inc(1);
            factory.build(kind)
        })?;
        bar.finish_and_clear();
        if args.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            print!("{}", report.to_table());
        }
        return Ok(());
    }
    let started = std::time::Instant::now();
    let protocol = Protocol::default();
    let bar = progress(tests_per_plant);
    let build = || {
        bar.inc(1);
        factory.build(kind).map_err(anyhow::Error::from)
    };
    let (report, recordings) = match (&args.synth_effects, &args.external_plant) {
        (Some(list), _) => {
            let effects = EffectKind::parse_list(list).map_err(anyhow::Error::msg)?;
            let spec = TruthSpec::draw(&effects, args.synth_seed);
            let label = spec.base.clone();
            evaluate_on(
                &label,
                &|seed| Ok(Box::new(truth_backend(spec.clone(), seed)) as Box<dyn Backend>),
                args.seed,
                &protocol,
                build,
            )?
        }
        (None, Some(command)) => {
            let mut label = plant.clone();
            label.name = format!("external: {command}");
            let period_s = protocol.period_s;
            evaluate_on(
                &label,
                &|seed| {
                    ExternalBackend::spawn(command, period_s, seed)
                        .map(|b| Box::new(b) as Box<dyn Backend>)
                        .map_err(|e| PlantFailure(e.to_string()))
                },
                args.seed,
                &protocol,
                build,
            )
            .context("evaluation on the external plant failed")?
        }
        (None, None) => evaluate(&plant, args.seed, &protocol, build)?,
    };
    bar.finish_and_clear();
    tracing::info!(
        elapsed_s = started.elapsed().as_secs_f64(),
        "evaluation finished"
    );
    if let Some(dir) = &args.record_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (sp, rec) in &recordings.setpoints {
            let path = dir.join(format!("sp{sp:.0}.csv"));
            rec.write_path(&path)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        let path = dir.join("tracking.csv");
        recordings
            .tracking
            .write_path(&path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(dir) = &args.plot_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let title = |what: &str| {
            format!(
                "{}: {what} (simulation, plant {})",
                report.controller, plant.name
            )
        };
        smagrip::plot::trajectory(
            &dir.join(format!("{kind}-tracking.svg")),
            &title("dynamic setpoint tracking"),
            &recordings.tracking.rows,
        )?;
        if let Some((_, rec)) = recordings.setpoints.iter().find(|(sp, _)| *sp == 50.0) {
            smagrip::plot::trajectory(
                &dir.join(format!("{kind}-steady-50.svg")),
                &title("holding 50 °C"),
                &rec.rows,
            )?;
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_table());
    }
    Ok(())
}
