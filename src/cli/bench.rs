//! `smagrip bench …`: measurements that need percentiles or a whole process
//! (criterion covers the micro-benchmarks in `benches/`).

use super::{ModelArg, PlantArg};
use clap::{Args, Subcommand};
use rand::{Rng, SeedableRng};
use smagrip::control::{Controller, Mpc, MpcConfig, ObservationBuilder};
use smagrip::eval::metrics::percentile;
use smagrip::plant::Plant;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchKind,
}

#[derive(Subcommand, Debug)]
pub enum BenchKind {
    /// Latency of one DQN decision (scaling, ONNX inference, argmax) on the chosen backend.
    Inference {
        #[command(flatten)]
        model: ModelArg,
        #[arg(long, default_value_t = 20_000)]
        iterations: usize,
    },
    /// Cost of one MPC decision (observer update + the receding-horizon search), in closed
    /// loop on the `--plant` model through the evaluation's setpoint staircase.
    Mpc {
        #[command(flatten)]
        plant: PlantArg,
        /// Control periods to time.
        #[arg(long, default_value_t = 5_000)]
        iterations: usize,
    },
}

fn print_percentiles(what: &str, mut micros: Vec<f64>) {
    micros.sort_by(f64::total_cmp);
    let mean = micros.iter().sum::<f64>() / micros.len().max(1) as f64;
    println!(
        "{what}: {} decisions, p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs, mean {:.1} µs",
        micros.len(),
        percentile(&micros, 50.0),
        percentile(&micros, 99.0),
        micros.last().copied().unwrap_or(f64::NAN),
        mean
    );
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchKind::Inference { model, iterations } => {
            let model = model.load()?;
            // The controller as the daemon runs it, reference path and integral trim included.
            let mut controller = model.controller(smagrip::control::DqnConfig::default())?;
            let backend = controller.backend();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let mut observer = ObservationBuilder::new();
            let observations: Vec<_> = (0..iterations.max(1))
                .map(|k| {
                    let sp = rng.random_range(35.0..70.0);
                    let temp = rng.random_range(25.0..75.0);
                    observer.observe(k as f64 * 0.5, 0.5, sp, temp)
                })
                .collect();
            for obs in observations.iter().take(200) {
                controller.decide(obs);
            }
            let micros: Vec<f64> = observations
                .iter()
                .map(|obs| {
                    let t = Instant::now();
                    std::hint::black_box(controller.decide(obs));
                    t.elapsed().as_secs_f64() * 1e6
                })
                .collect();
            print_percentiles(&format!("inference backend {backend}"), micros);
        }
        BenchKind::Mpc { plant, iterations } => {
            let params = plant.load()?;
            let mut mpc = Mpc::new(&params, MpcConfig::default());
            let mut sim = Plant::new(params.clone(), 1);
            let mut observer = ObservationBuilder::new();
            // The staircase of the tracking test, repeated: rises, holds and cooling.
            let steps = [35.0, 45.0, 40.0, 55.0, 50.0, 65.0, 60.0, 70.0, 45.0];
            let mut micros = Vec::with_capacity(iterations);
            for k in 0..iterations.max(1) {
                let sp = steps[(k / 300) % steps.len()];
                let obs = observer.observe(k as f64 * 0.5, 0.5, sp, sim.measure().temp_c);
                let t = Instant::now();
                let action = std::hint::black_box(mpc.decide(&obs));
                micros.push(t.elapsed().as_secs_f64() * 1e6);
                observer.applied(action);
                sim.step(action.actuation(), 0.5);
            }
            print_percentiles(&format!("mpc on plant {}", params.name), micros);
        }
    }
    Ok(())
}
