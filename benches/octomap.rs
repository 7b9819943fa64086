//! OctoMap (the `pyoctomap` package) on the same clouds and origins as
//! plantnav's fusion, for the bench examples: `scripts/octomap_bench.py`
//! times `insertPointCloud`.

use std::io::Write;
use std::path::Path;
use std::process::Command;

use nalgebra::Point3;
use plantnav::frame::Frame;
use plantnav::voxel_map::VoxelMapConfig;

/// The script: the including crate is the repository's root crate or one
/// a folder down.
fn script() -> std::path::PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = if here.join("scripts").is_dir() { here } else { here.parent().unwrap_or(here) };
    root.join("scripts/octomap_bench.py")
}

/// The frame's valid returns beyond `min_range`, as a map-frame cloud.
pub fn cloud(frame: &Frame, min_range: f64) -> Vec<Point3<f64>> {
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
pub fn points_per_s(frames: &[Frame], cfg: &VoxelMapConfig, rounds: usize) -> Result<f64, String> {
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
        .arg(script())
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
