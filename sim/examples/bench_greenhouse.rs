//! A whole greenhouse, driven end to end: a generated 100 m × 40 m house
//! (20 rows, heating pipes, boxes, pots and shelves), a robot driving every
//! aisle while the navigator fuses each 320 × 240 frame, updates its costmap
//! and plans to the end of the aisle. Prints, for the first and the last
//! 10 % of the drive, the medians and p99 of fusion, costmap and planning;
//! the voxels held, bytes a voxel and peak resident memory; and OctoMap
//! (`pyoctomap`, when importable) on the clouds and origins of the last
//! 10 %, as a ratio in the same run.
//!
//! `cargo run --release -p plantnav-sim --example bench_greenhouse [-- --step 0.5 --no-octomap]`
//!
//! Labels come from the oracle model (ground truth with the usual
//! confidence), so the figures are the map's and the planner's, not the
//! network's.

use std::time::Instant;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Point2;
use plantnav::camera::PinholeIntrinsics;
use plantnav::frame::Frame;
use plantnav::navigator::{BasePose, Navigator};
use plantnav::stats::{median, peak_resident_bytes, quantile};
use plantnav_sim::house::{LENGTH, ROWS, WIDTH, camera_pose, drive, house, navigator_config};
use plantnav_sim::oracle::OracleModel;
use plantnav_sim::{CameraRig, Renderer};

#[path = "../../benches/octomap.rs"]
mod octomap;

#[derive(Parser)]
struct Args {
    /// Distance between frames along an aisle, metres (0.9: 2090 frames).
    #[arg(long, default_value_t = 0.9)]
    step: f64,
    /// Stop after this many frames (the whole drive when absent).
    #[arg(long)]
    frames: Option<usize>,
    /// Skip the OctoMap comparison.
    #[arg(long)]
    no_octomap: bool,
}

/// Median and p99 of one stage over a slice of the drive, ms.
fn figures(v: &[f64]) -> String {
    format!("{:.2} / {:.2}", median(v.to_vec()), quantile(v.to_vec(), 0.99))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let world = house().build()?;
    println!("house {LENGTH} m x {WIDTH} m, {ROWS} rows: {} primitives", world.primitives().len());
    let mut nav = Navigator::new(navigator_config())?;
    let intrinsics = PinholeIntrinsics::from_fov(87f64.to_radians(), 320, 240)?;
    let renderer = Renderer::default();
    let oracle = OracleModel::default();
    let mut poses = drive(args.step);
    poses.truncate(args.frames.unwrap_or(usize::MAX));
    let tenth = poses.len() / 10;
    let bar = ProgressBar::new(poses.len() as u64)
        .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed}/{duration}")?);
    let (mut fuse, mut costmap, mut plan, mut render) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut voxels_at_start = 0;
    let mut last_frames: Vec<Frame> = Vec::new();
    for (i, &(x, y, yaw, goal)) in poses.iter().enumerate() {
        let stamp = i as f64 / 30.0;
        let t_map_camera = camera_pose(x, y, yaw);
        let clock = Instant::now();
        let rendered = renderer.render(&world, &CameraRig { intrinsics, t_map_camera }, i as u64);
        render.push(clock.elapsed().as_secs_f64() * 1e3);
        let semantics = oracle.predict(&rendered, i as u64)?;
        let frame = Frame { depth: rendered.depth, intrinsics, t_map_camera, semantics, stamp, people: None };
        // OctoMap gets every fourth frame of the last tenth (the clouds take
        // 1.8 MB a frame).
        if !args.no_octomap && i >= poses.len() - tenth && i % 4 == 0 {
            last_frames.push(frame.clone());
        }
        nav.set_base_pose(BasePose { position: Point2::new(x, y), yaw }, stamp)?;
        nav.set_goal(goal)?;
        let update = nav.observe_semantics(frame)?;
        let planned = nav.plan()?;
        fuse.push(update.fuse_ms);
        costmap.push(update.costmap_ms);
        plan.push(planned.plan_ms);
        if i + 1 == tenth {
            voxels_at_start = nav.voxel_map().len();
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let map = nav.voxel_map();
    let peak = peak_resident_bytes().unwrap_or(0);
    let (first, last) = (..tenth, poses.len() - tenth..);
    println!("{} frames at 320x240, {:.2} m apart; render median {:.1} ms", poses.len(), args.step, median(render));
    println!("| stage, ms median / p99 | first 10 % | last 10 % |");
    println!("|---|---|---|");
    for (name, v) in [("fusion", &fuse), ("costmap update", &costmap), ("planning", &plan)] {
        println!("| {name} | {} | {} |", figures(&v[first]), figures(&v[last.clone()]));
    }
    let ratio = median(fuse[last.clone()].to_vec()) / median(fuse[first].to_vec());
    println!("fusion, last 10 % against first 10 %: {ratio:.2}x (target <= 1.2x)");
    println!(
        "voxels: {} after the first 10 %, {} at the end, in {} blocks; peak resident memory {:.0} MB ({:.0} B a voxel, \
         everything included)",
        voxels_at_start,
        map.len(),
        map.block_count(),
        peak as f64 / 1e6,
        peak as f64 / map.len().max(1) as f64
    );
    println!(
        "voxel map: {:.0} MB, {:.1} B a voxel including the block index",
        map.voxel_bytes() as f64 / 1e6,
        map.voxel_bytes() as f64 / map.len().max(1) as f64
    );
    if !last_frames.is_empty() {
        let rays: f64 =
            last_frames.iter().map(|f| f.depth.data().iter().filter(|d| d.is_finite()).count() as f64).sum();
        let ours = rays / last_frames.len() as f64 / (median(fuse[last].to_vec()) / 1e3);
        match octomap::points_per_s(&last_frames, map.config(), 1) {
            Ok(octo) => println!(
                "points/s at the end of the drive: plantnav {:.2} M, OctoMap {:.2} M ({:.1}x)",
                ours / 1e6,
                octo / 1e6,
                ours / octo
            ),
            Err(e) => println!("OctoMap skipped: {e}"),
        }
    }
    Ok(())
}
