//! Prints one line of figures (medians): fusion with ray clearing at
//! 320×240 and 640×480 while the camera drives into an aisle, OctoMap's
//! `insertPointCloud` on the same clouds and origins when the PyPI package
//! `pyoctomap` is importable, an incremental costmap update of a
//! 20 m × 20 m map after one frame, and A* corner to corner across 400 × 400
//! cells: the greenhouse bay as mapped, and bench rows that force the path
//! through every aisle (the worst case).
//!
//! `cargo run --release --example bench_fusion [-- --repeats N]`

use plantnav::stats::median;
use std::time::Instant;

use plantnav::planner::{PlanOutcome, Planner};
use plantnav::voxel_map::VoxelMapConfig;

#[path = "../benches/workloads.rs"]
mod workloads;

#[path = "../benches/octomap.rs"]
mod octomap;

/// Median seconds of `f` over `n` runs.
fn time(n: usize, mut f: impl FnMut()) -> f64 {
    median(
        (0..n)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let repeats = args.iter().position(|a| a == "--repeats").and_then(|i| args.get(i + 1)?.parse().ok()).unwrap_or(40);
    let cfg = VoxelMapConfig::default();

    let mut line = Vec::new();
    let mut ours_320 = 0.0;
    let mut frames_320 = Vec::new();
    for (w, h) in [(320u32, 240u32), (640, 480)] {
        let frames = workloads::aisle_frames(w, h);
        let mut map = workloads::warm_map(&frames);
        let mut rays = Vec::new();
        let times: Vec<f64> = (0..repeats)
            .map(|i| {
                let t = Instant::now();
                let stats = map.integrate(&frames[i % frames.len()]).unwrap();
                let dt = t.elapsed().as_secs_f64();
                rays.push(stats.rays_cast as f64);
                dt
            })
            .collect();
        let t = median(times);
        let pps = median(rays) / t;
        line.push(format!("fuse {w}x{h}: {:.2} ms ({:.2} Mpts/s, {} voxels)", t * 1e3, pps / 1e6, map.len()));
        if w == 320 {
            ours_320 = pps;
            frames_320 = frames;
        }
    }
    match octomap::points_per_s(&frames_320, &cfg, repeats.div_ceil(frames_320.len()).min(3)) {
        Ok(octo) => line.push(format!("octomap 320x240: {:.3} Mpts/s (plantnav {:.1}x)", octo / 1e6, ours_320 / octo)),
        Err(e) => line.push(format!("octomap: skipped ({e})")),
    }

    // The same frames fused into a map that also holds voxels far outside
    // the camera's reach (the rest of a big greenhouse): a frame's cost
    // must not grow with them.
    // Each map is fused 16 frames untimed first (the first frames after a
    // big allocation run slow), and the costmap's drain of changed columns
    // is done as the navigator does it.
    let mut far = Vec::new();
    for extra in [0usize, 100_000, 1_000_000, 5_000_000] {
        let mut map = workloads::warm_map(&frames_320);
        workloads::add_far_voxels(&mut map, extra);
        for f in frames_320.iter().chain(&frames_320) {
            map.integrate(f).unwrap();
        }
        map.take_dirty_columns();
        let t = median(
            (0..repeats)
                .map(|i| {
                    let t = Instant::now();
                    map.integrate(&frames_320[i % frames_320.len()]).unwrap();
                    map.take_dirty_columns();
                    t.elapsed().as_secs_f64()
                })
                .collect(),
        );
        far.push(format!("{}: {:.2}", map.len(), t * 1e3));
    }
    line.push(format!("fuse 320x240 ms by voxels held: {}", far.join(", ")));

    let mut map = workloads::warm_map(&frames_320);
    let mut cm = workloads::greenhouse_costmap();
    cm.update(&mut map);
    let mut cells = Vec::new();
    let t = median(
        (0..repeats)
            .map(|i| {
                map.integrate(&frames_320[i % frames_320.len()]).unwrap();
                let t = Instant::now();
                cells.push(cm.update(&mut map).count() as f64);
                t.elapsed().as_secs_f64()
            })
            .collect(),
    );
    line.push(format!("costmap update 20x20 m: {:.2} ms ({:.0} cells)", t * 1e3, median(cells)));

    let planner = Planner::default();
    for (name, costmap) in [("greenhouse", &cm), ("serpentine", &workloads::serpentine_costmap())] {
        let mut len = 0.0;
        let t = time(repeats, || {
            if let PlanOutcome::Path(p) = planner.plan(costmap.master(), (-9.5, -9.5), (9.5, 9.5)).unwrap() {
                len = p.length;
            }
        });
        line.push(format!("A* 400x400 {name}: {:.2} ms ({len:.1} m path)", t * 1e3));
    }
    println!("{}", line.join(" | "));
}
