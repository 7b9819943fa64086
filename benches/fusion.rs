//! Criterion benchmarks: frame fusion with clearing, incremental costmap
//! update, A* across a 400 × 400 greenhouse. `cargo bench -p plantnav`.

use criterion::{Criterion, criterion_group, criterion_main};
use plantnav::planner::Planner;

#[path = "workloads.rs"]
mod workloads;

fn fusion(c: &mut Criterion) {
    for (w, h) in [(320, 240), (640, 480)] {
        let frame = workloads::aisle_frame(w, h);
        let mut map = workloads::warm_map(&frame);
        c.bench_function(&format!("fuse {w}x{h} with clearing"), |b| b.iter(|| map.integrate(&frame).unwrap()));
    }
}

fn costmap(c: &mut Criterion) {
    let frame = workloads::aisle_frame(320, 240);
    let mut map = workloads::warm_map(&frame);
    let mut cm = workloads::greenhouse_costmap();
    cm.update(&mut map);
    c.bench_function("incremental costmap update 20x20 m after one 320x240 frame", |b| {
        b.iter_batched(|| map.integrate(&frame).unwrap(), |_| cm.update(&mut map), criterion::BatchSize::SmallInput)
    });
}

fn astar(c: &mut Criterion) {
    let cm = workloads::serpentine_costmap();
    let planner = Planner::default();
    c.bench_function("A* 400x400 serpentine", |b| {
        b.iter(|| planner.plan(cm.master(), (-9.5, -9.8), (9.5, 9.5)).unwrap())
    });
}

criterion_group!(benches, fusion, costmap, astar);
criterion_main!(benches);
