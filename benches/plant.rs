//! Plant stepping throughput: `cargo bench --bench plant`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use smagrip::actions::Actuation;
use smagrip::plant::{Plant, PlantParams};
use std::hint::black_box;

fn plant_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("plant");
    group.throughput(Throughput::Elements(1));
    let act = Actuation {
        duty_pct: 40.0,
        fan: false,
    };
    let mut plant = Plant::new(PlantParams::nominal(), 1);
    group.bench_function("control_period_0.5s_step_and_measure", |b| {
        b.iter(|| {
            plant.step(black_box(act), black_box(0.5));
            black_box(plant.measure())
        })
    });
    let model = plant.model().clone();
    let state = plant.state();
    let input = smagrip::plant::PlantInput {
        actuation: act,
        ambient_c: 25.0,
        unmodelled_w: 0.0,
    };
    group.bench_function("rk4_substep_0.05s", |b| {
        b.iter(|| black_box(model.step(black_box(state), &input, 0.05)))
    });
    group.finish();
}

criterion_group!(benches, plant_step);
criterion_main!(benches);
