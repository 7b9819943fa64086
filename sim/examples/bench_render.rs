//! Rendering cost per shipped scenario: 20 frames of 320 × 240 (each
//! scenario's camera otherwise) from poses on the straight line from the
//! robot's start towards its goal, heading there, on one core. Prints the
//! median and the slowest frame per scenario and the median over all.
//!
//! `cargo run --release -p plantnav-sim --example bench_render [-- [--checksum] FILES…]`
//! (default: every `sim_scenarios/*.toml` and `sim_scenarios/suite/*.toml`).
//! `--checksum` adds a hash of every frame's images per scenario: a faster
//! renderer must give the same frames (compare with the previous build).

use std::hash::{Hash, Hasher};
use std::path::PathBuf;
use std::time::Instant;

use plantnav::camera::PinholeIntrinsics;
use plantnav::stats::median;
use plantnav_sim::robot::Robot;
use plantnav_sim::scenario::Scenario;
use plantnav_sim::{CameraRig, Renderer};

const FRAMES: usize = 20;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let checksum = args.iter().any(|a| a == "--checksum");
    args.retain(|a| a != "--checksum");
    let mut files: Vec<PathBuf> = args.into_iter().map(PathBuf::from).collect();
    if files.is_empty() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../sim_scenarios");
        for dir in [root.to_string(), format!("{root}/suite")] {
            let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)?
                .filter_map(|e| Some(e.ok()?.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "toml"))
                .collect();
            found.sort();
            files.extend(found);
        }
    }
    let (mut all, mut worst) = (Vec::new(), (0.0, String::new()));
    println!("| scenario | primitives | render ms, median | slowest |");
    println!("|---|---|---|---|");
    for file in &files {
        let scenario = Scenario::load(file)?;
        let s = &scenario.spec;
        let world = scenario.world.build()?;
        let k = PinholeIntrinsics::from_fov(s.camera.hfov_deg.to_radians(), s.camera.width, s.camera.height)?;
        let renderer = Renderer { noise: s.noise, lighting: s.lighting, seed: s.seed };
        let [x0, y0, _] = s.robot.start;
        let [gx, gy] = s.robot.goal;
        let yaw = (gy - y0).atan2(gx - x0).to_degrees();
        let mut hash = std::collections::hash_map::DefaultHasher::new();
        let times: Vec<f64> = (0..FRAMES)
            .map(|i| {
                let f = i as f64 / FRAMES as f64 * 0.8;
                let robot = Robot::new(s.robot.body, [x0 + f * (gx - x0), y0 + f * (gy - y0), yaw]);
                let rig = CameraRig { intrinsics: k, t_map_camera: robot.t_map_camera() };
                let t = Instant::now();
                let frame = std::hint::black_box(renderer.render(&world, &rig, i as u64));
                let ms = t.elapsed().as_secs_f64() * 1e3;
                if checksum {
                    frame.rgb.hash(&mut hash);
                    frame.labels.hash(&mut hash);
                    frame.part.hash(&mut hash);
                    frame.depth.data().iter().for_each(|d| d.to_bits().hash(&mut hash));
                }
                ms
            })
            .collect();
        let slowest = times.iter().copied().fold(0.0, f64::max);
        let m = median(times.clone());
        if m > worst.0 {
            worst = (m, s.name.clone());
        }
        let sum = if checksum { format!(" {:016x} |", hash.finish()) } else { String::new() };
        println!("| {} | {} | {m:.1} | {slowest:.1} |{sum}", s.name, world.primitives().len());
        all.extend(times);
    }
    println!(
        "all {} frames: median {:.1} ms; slowest scenario {} at {:.1} ms (target <= 20 ms)",
        all.len(),
        median(all),
        worst.1,
        worst.0
    );
    Ok(())
}
