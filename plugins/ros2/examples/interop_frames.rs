//! Writes the crate scene's camera messages for an external DDS peer
//! (`scripts/ros2_interop.py`): per frame the rgb8 bytes and the 16UC1
//! depth bytes (little endian) as raw files, and `frames.json` with the
//! size, intrinsics, stamps, poses and the cells the costmap must show.
//!
//! `cargo run -p plantnav-ros2 --example interop_frames -- --out DIR [--frames N]`

use std::path::PathBuf;

use clap::Parser;
#[path = "../tests/support/sim_camera.rs"]
mod sim_camera;
use serde_json::json;
use sim_camera::{crate_frames, crate_scene};

#[derive(Parser)]
struct Args {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Frames.
    #[arg(long, default_value_t = 10)]
    frames: usize,
    /// Stamp of the first frame, seconds.
    #[arg(long, default_value_t = 100.0)]
    t0: f64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;
    let frames = crate_frames(args.frames, args.t0, 320, 240)?;
    let mut list = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let (rgb, depth) = (format!("frame_{i:02}.rgb"), format!("frame_{i:02}.depth"));
        plantnav::atomic_file::write_atomically(&args.out.join(&rgb), &f.colour.data)?;
        plantnav::atomic_file::write_atomically(&args.out.join(&depth), &f.depth.data)?;
        let (p, q) = (&f.pose.pose.position, &f.pose.pose.orientation);
        list.push(json!({
            "sec": f.colour.header.stamp.sec, "nanosec": f.colour.header.stamp.nanosec,
            "position": [p.x, p.y, p.z], "orientation_xyzw": [q.x, q.y, q.z, q.w],
            "rgb": rgb, "depth": depth,
        }));
    }
    let (_, expected) = crate_scene();
    let info = &frames[0].info;
    let manifest = json!({
        "width": info.width, "height": info.height, "k": info.k, "p": info.p,
        "frames": list, "lethal": expected.lethal, "free": expected.free,
    });
    plantnav::atomic_file::write_atomically(&args.out.join("frames.json"), manifest.to_string().as_bytes())?;
    println!("{} frames in {}", frames.len(), args.out.display());
    Ok(())
}
