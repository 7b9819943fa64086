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
use std::io::Write;
use std::process::Command;
use std::time::Instant;

use nalgebra::Point3;
use plantnav::frame::Frame;
use plantnav::planner::{PlanOutcome, Planner};
use plantnav::voxel_map::VoxelMapConfig;

#[path = "../benches/workloads.rs"]
mod workloads;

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

/// The frame's valid returns beyond `min_range`, as a map-frame cloud.
fn cloud(frame: &Frame, min_range: f64) -> Vec<Point3<f64>> {
    let k = &frame.intrinsics;
    let mut out = Vec::new();
    for row in 0..k.height {
        for col in 0..k.width {
            if let Some(z) = frame.depth.get(col, row) {
                let p = k.back_project_pixel(col, row, z);
                if p.coords.norm() >= min_range {
                    out.push(frame.t_map_camera * p);
                }
            }
        }
    }
    out
}

/// OctoMap's points per second on the frames' clouds and origins, if pyoctomap is importable.
fn octomap_points_per_s(frames: &[Frame], cfg: &VoxelMapConfig, rounds: usize) -> Result<f64, String> {
    let probe = Command::new("python3").args(["-c", "import pyoctomap"]).output().map_err(|e| e.to_string())?;
    if !probe.status.success() {
        return Err("pyoctomap not importable".into());
    }
    let mut bytes = Vec::new();
    for f in frames {
        let o = f.t_map_camera.translation.vector;
        let points = cloud(f, cfg.min_range);
        for v in [o.x, o.y, o.z, points.len() as f64] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        for p in &points {
            for v in [p.x, p.y, p.z] {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    let mut path = std::env::temp_dir();
    path.push(format!("plantnav_clouds_{}.f64", std::process::id()));
    std::fs::File::create(&path).and_then(|mut f| f.write_all(&bytes)).map_err(|e| e.to_string())?;
    let out = Command::new("python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/octomap_bench.py"))
        .arg(&path)
        .args([cfg.max_range.to_string(), rounds.to_string()])
        .output()
        .map_err(|e| e.to_string());
    let _ = std::fs::remove_file(&path);
    let out = out?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).into_owned());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let key = "\"points_per_s\": ";
    let start = text.find(key).ok_or("no points_per_s in the script's output")? + key.len();
    text[start..].trim_end().trim_end_matches('}').trim().parse().map_err(|e| format!("{e}"))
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
    match octomap_points_per_s(&frames_320, &cfg, repeats.div_ceil(frames_320.len()).min(3)) {
        Ok(octo) => line.push(format!("octomap 320x240: {:.3} Mpts/s (plantnav {:.1}x)", octo / 1e6, ours_320 / octo)),
        Err(e) => line.push(format!("octomap: skipped ({e})")),
    }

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
