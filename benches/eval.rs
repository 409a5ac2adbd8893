//! Wall time of the whole evaluation protocol: `cargo bench --bench eval`.

use criterion::{Criterion, criterion_group, criterion_main};
use smagrip::control::{ControllerKind, ControllerSettings, build_baseline};
use smagrip::eval::{Protocol, evaluate};
use smagrip::plant::PlantParams;
use std::hint::black_box;

fn full_eval(c: &mut Criterion) {
    let plant = PlantParams::nominal();
    let protocol = Protocol::default();
    let settings = ControllerSettings::default();
    let mut group = c.benchmark_group("eval");
    group.sample_size(20);
    for kind in [ControllerKind::Pid, ControllerKind::BangBang] {
        group.bench_function(format!("full_protocol_{kind}"), |b| {
            b.iter(|| {
                black_box(
                    evaluate(&plant, 1, &protocol, || {
                        build_baseline(kind, &settings).ok_or("no such baseline")
                    })
                    .unwrap()
                    .0,
                )
            })
        });
    }
    group.finish();
}

criterion_group!(benches, full_eval);
criterion_main!(benches);
