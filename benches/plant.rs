//! Plant stepping throughput: `cargo bench --bench plant`.
//!
//! `sysid_replay_4800_samples_every_effect` is the unit of `smagrip sysid`'s
//! cost: one open-loop replay of a 40-minute recording through a model with
//! every candidate enabled, at the fit's 0.25 s sub-step (a fit is hundreds of
//! these; `perf` puts ~90 % of sysid's time in them).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use smagrip::actions::Action;
use smagrip::actions::Actuation;
use smagrip::plant::{EffectKind, Plant, PlantParams};
use smagrip::recording::RecordingRow;
use smagrip::sysid::replay::{Trace, replay_into};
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

fn sysid_replay(c: &mut Criterion) {
    let mut params = PlantParams::nominal();
    for kind in EffectKind::ALL {
        params.effects.enable_default(kind);
    }
    params.integrator.max_substep_s = 0.25;
    // A fixed schedule that crosses the transformation windows both ways:
    // each of the 12 actions held for 20 s, in a scrambled order.
    let rows: Vec<RecordingRow> = (0..4800)
        .map(|k| {
            let index = (k / 40 * 7) % 12;
            let a = Action::from_index(index).unwrap_or(Action::OFF).actuation();
            RecordingRow {
                t_s: k as f64 * 0.5,
                setpoint_c: None,
                action: None,
                duty_pct: a.duty_pct,
                fan: a.fan,
                temp_c: 25.0,
                ambient_c: None,
                true_temp_c: None,
            }
        })
        .collect();
    let trace = Trace::from_rows(&rows);
    let mut out = Vec::with_capacity(rows.len());
    let mut group = c.benchmark_group("sysid");
    group.throughput(Throughput::Elements(rows.len() as u64));
    group.bench_function("replay_4800_samples_every_effect", |b| {
        b.iter(|| {
            replay_into(black_box(&params), &trace, &[], &mut out);
            black_box(out.last().copied())
        })
    });
    group.finish();
}

criterion_group!(benches, plant_step, sysid_replay);
criterion_main!(benches);
