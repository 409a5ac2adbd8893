//! `smagrip bench …`: measurements that need percentiles or a whole process
//! (criterion covers the micro-benchmarks in `benches/`).

use super::ModelArg;
use clap::{Args, Subcommand};
use rand::{Rng, SeedableRng};
use smagrip::control::{Controller, ObservationBuilder};
use smagrip::eval::metrics::percentile;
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
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchKind::Inference { model, iterations } => {
            let model = model.load()?;
            let mut controller = model.controller()?;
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
            let mut micros: Vec<f64> = observations
                .iter()
                .map(|obs| {
                    let t = Instant::now();
                    std::hint::black_box(controller.decide(obs));
                    t.elapsed().as_secs_f64() * 1e6
                })
                .collect();
            micros.sort_by(f64::total_cmp);
            let mean = micros.iter().sum::<f64>() / micros.len() as f64;
            println!(
                "inference backend {backend}: {} decisions, p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs, mean {:.1} µs",
                micros.len(),
                percentile(&micros, 50.0),
                percentile(&micros, 99.0),
                micros[micros.len() - 1],
                mean
            );
        }
    }
    Ok(())
}
