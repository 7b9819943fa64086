//! Criterion benchmarks: frame fusion with clearing, incremental costmap
//! update, A* across a 400 × 400 greenhouse. `cargo bench -p plantnav`.

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use plantnav::planner::Planner;

#[path = "workloads.rs"]
mod workloads;

fn fusion(c: &mut Criterion) {
    for (w, h) in [(320, 240), (640, 480)] {
        let frames = workloads::aisle_frames(w, h);
        let mut map = workloads::warm_map(&frames);
        let mut next = frames.iter().cycle();
        c.bench_function(&format!("fuse {w}x{h} with clearing"), |b| {
            b.iter(|| map.integrate(next.next().unwrap()).unwrap())
        });
    }
    // A frame's cost must not grow with what the map holds elsewhere.
    let frames = workloads::aisle_frames(320, 240);
    let mut map = workloads::warm_map(&frames);
    workloads::add_far_voxels(&mut map, 1_000_000);
    let mut next = frames.iter().cycle();
    c.bench_function("fuse 320x240 with 1 M voxels far away", |b| {
        b.iter(|| map.integrate(next.next().unwrap()).unwrap())
    });
}

fn costmap(c: &mut Criterion) {
    let frames = workloads::aisle_frames(320, 240);
    let mut map = workloads::warm_map(&frames);
    let mut cm = workloads::greenhouse_costmap();
    cm.update(&mut map);
    let mut next = frames.iter().cycle();
    c.bench_function("incremental costmap update 20x20 m after one 320x240 frame", |b| {
        // Only the update is timed; fusing the frame before it is not.
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                map.integrate(next.next().unwrap()).unwrap();
                let t = Instant::now();
                cm.update(&mut map);
                total += t.elapsed();
            }
            total
        })
    });
}

fn astar(c: &mut Criterion) {
    let planner = Planner::default();
    let frames = workloads::aisle_frames(320, 240);
    let mut map = workloads::warm_map(&frames);
    let mut greenhouse = workloads::greenhouse_costmap();
    greenhouse.update(&mut map);
    for (name, cm) in [("greenhouse", greenhouse), ("serpentine", workloads::serpentine_costmap())] {
        c.bench_function(&format!("A* 400x400 {name}"), |b| {
            b.iter(|| planner.plan(cm.master(), (-9.5, -9.5), (9.5, 9.5)).unwrap())
        });
    }
}

criterion_group!(benches, fusion, costmap, astar);
criterion_main!(benches);
