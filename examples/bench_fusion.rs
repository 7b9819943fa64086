//! Prints one line of figures: fusion with ray clearing at 320×240 and
//! 640×480, an incremental costmap update of a 20 m × 20 m map, A* across a
//! 400 × 400 greenhouse, and — when the PyPI package `pyoctomap` is
//! importable — OctoMap's `insertPointCloud` on the same cloud and origin.
//!
//! `cargo run --release --example bench_fusion [-- --repeats N]`

use std::io::Write;
use std::process::Command;
use std::time::Instant;

use nalgebra::Point3;
use plantnav::frame::Frame;
use plantnav::planner::Planner;

#[path = "../benches/workloads.rs"]
mod workloads;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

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

/// The frame's in-range returns as a map-frame cloud.
fn cloud(frame: &Frame, max_range: f64) -> Vec<Point3<f64>> {
    let k = &frame.intrinsics;
    let mut out = Vec::new();
    for row in 0..k.height {
        for col in 0..k.width {
            if let Some(z) = frame.depth.get(col, row) {
                let p = k.back_project_pixel(col, row, z);
                if p.coords.norm() <= max_range {
                    out.push(frame.t_map_camera * p);
                }
            }
        }
    }
    out
}

/// OctoMap's points per second on `points` from `frame`'s origin, if pyoctomap is importable.
fn octomap_points_per_s(frame: &Frame, points: &[Point3<f64>], max_range: f64, repeats: usize) -> Result<f64, String> {
    let probe = Command::new("python3").args(["-c", "import pyoctomap"]).output().map_err(|e| e.to_string())?;
    if !probe.status.success() {
        return Err("pyoctomap not importable".into());
    }
    let mut path = std::env::temp_dir();
    path.push(format!("plantnav_cloud_{}.f64", std::process::id()));
    let mut f = std::fs::File::create(&path).map_err(|e| e.to_string())?;
    for p in points {
        for v in [p.x, p.y, p.z] {
            f.write_all(&v.to_le_bytes()).map_err(|e| e.to_string())?;
        }
    }
    drop(f);
    let o = frame.t_map_camera.translation.vector;
    let out = Command::new("python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/octomap_bench.py"))
        .arg(&path)
        .args([o.x, o.y, o.z, max_range].map(|v| v.to_string()))
        .arg(repeats.to_string())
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
    let repeats = args.iter().position(|a| a == "--repeats").and_then(|i| args.get(i + 1)?.parse().ok()).unwrap_or(30);

    let mut line = Vec::new();
    let mut ours_320 = 0.0;
    let mut frame_320 = None;
    for (w, h) in [(320u32, 240u32), (640, 480)] {
        let frame = workloads::aisle_frame(w, h);
        let mut map = workloads::warm_map(&frame);
        let stats = map.integrate(&frame).unwrap();
        let t = time(repeats, || {
            map.integrate(&frame).unwrap();
        });
        let pps = stats.rays_cast as f64 / t;
        line.push(format!("fuse {w}x{h}: {:.2} ms ({:.2} Mpts/s, {} voxels)", t * 1e3, pps / 1e6, map.len()));
        if w == 320 {
            ours_320 = pps;
            frame_320 = Some(frame);
        }
    }
    let frame = frame_320.expect("measured above");
    let max_range = plantnav::voxel_map::VoxelMapConfig::default().max_range;
    match octomap_points_per_s(&frame, &cloud(&frame, max_range), max_range, repeats.min(10)) {
        Ok(octo) => line.push(format!("octomap 320x240: {:.3} Mpts/s (plantnav {:.1}x)", octo / 1e6, ours_320 / octo)),
        Err(e) => line.push(format!("octomap: skipped ({e})")),
    }

    let mut map = workloads::warm_map(&frame);
    let mut cm = workloads::greenhouse_costmap();
    cm.update(&mut map);
    let mut cells = 0;
    let t = median(
        (0..repeats)
            .map(|_| {
                map.integrate(&frame).unwrap();
                let t = Instant::now();
                cells = cm.update(&mut map).count();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    );
    line.push(format!("costmap update 20x20 m: {:.2} ms ({cells} cells)", t * 1e3));

    let serp = workloads::serpentine_costmap();
    let planner = Planner::default();
    let mut len = 0.0;
    let t = time(repeats, || {
        if let plantnav::planner::PlanOutcome::Path(p) = planner.plan(serp.master(), (-9.5, -9.8), (9.5, 9.5)).unwrap()
        {
            len = p.length;
        }
    });
    line.push(format!("A* 400x400 serpentine: {:.2} ms ({len:.1} m path)", t * 1e3));
    println!("{}", line.join(" | "));
}
