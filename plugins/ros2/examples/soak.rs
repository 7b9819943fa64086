//! The node's soak test, DDS-free: `cargo xtask soak [MINUTES]` (default
//! 20) feeds the node's core 30 Hz camera frames (colour, depth, camera
//! info, pose) of a camera creeping towards a crate, with a malformed
//! message after about one valid message in nine (10 % of all messages)
//! and a hand keypoint at a random pixel every few seconds, through the
//! shipped ONNX model, as fast as the core takes them. It prints per-frame
//! time and resident memory for the first and the last minute, and exits
//! with 1 when a valid frame was dropped, a malformed message was not, or
//! the last minute is more than 20 % slower or larger than the first.
//!
//! `cargo run --release -p plantnav-ros2 --example soak -- --minutes 20`

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use plantnav::navigator::{CostmapConfig, NavigatorConfig};
use plantnav_ros2::config::NodeConfig;
use plantnav_ros2::convert::time_of;
use plantnav_ros2::core::{Incoming, NodeCore};
use ros2_interfaces_jazzy_serde::geometry_msgs::msg::{Point, PointStamped, PoseStamped};
use ros2_interfaces_jazzy_serde::std_msgs::msg::Header;

#[path = "../tests/support/sim_camera.rs"]
mod sim_camera;
use sim_camera::{CameraMessages, crate_frames};

#[derive(Parser)]
#[command(about = "Soak the ROS 2 node's core: 30 Hz frames, malformed messages, hands")]
struct Args {
    /// How long, minutes.
    #[arg(long, default_value_t = 20.0)]
    minutes: f64,
    /// Frame rate the stamps advance at, Hz.
    #[arg(long, default_value_t = 30.0)]
    hz: f64,
    /// Seed of the malformed messages and hands.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A small xorshift: the soak needs reproducible choices, not quality.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn chance(&mut self, p: f64) -> bool {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }
}

fn stamped(f: &CameraMessages, stamp: f64) -> CameraMessages {
    let mut f = f.clone();
    for h in [&mut f.colour.header, &mut f.depth.header, &mut f.info.header, &mut f.pose.header] {
        h.stamp = time_of(stamp);
    }
    f
}

/// A message the core must drop, of one of eight kinds.
fn malformed(f: &CameraMessages, kind: u64) -> Incoming {
    let f = f.clone();
    match kind % 8 {
        0 => Incoming::Colour(Box::new(ros2_interfaces_jazzy_serde::sensor_msgs::msg::Image {
            encoding: "mono8".into(),
            ..f.colour
        })),
        1 => {
            let mut c = f.colour;
            c.data.truncate(c.data.len() / 2);
            Incoming::Colour(Box::new(c))
        }
        2 => {
            let mut d = f.depth;
            d.step = d.width;
            Incoming::Depth(Box::new(d))
        }
        3 => {
            let mut d = f.depth;
            d.encoding = "32FC3".into();
            Incoming::Depth(Box::new(d))
        }
        4 => {
            let mut p = f.pose;
            p.pose.position.x = f64::NAN;
            Incoming::CameraPose(p)
        }
        5 => {
            let mut p = f.pose;
            p.pose.orientation.w = 0.0;
            (p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z) = (0.0, 0.0, 0.0);
            Incoming::CameraPose(p)
        }
        6 => {
            let mut i = f.info;
            i.k[0] = f64::NAN;
            Incoming::CameraInfo(Box::new(i))
        }
        _ => {
            Incoming::Hand(PointStamped { header: f.colour.header, point: Point { x: f64::INFINITY, y: 10.0, z: 0.9 } })
        }
    }
}

fn median_p99(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[((v.len() as f64 * 0.99) as usize).min(v.len() - 1)])
}

/// Resident memory, MB (Linux).
fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1).and_then(|p| p.parse::<f64>().ok()))
        .map_or(f64::NAN, |pages| pages * 4096.0 / 1e6)
}

fn main() -> ExitCode {
    let args = Args::parse();
    if !(args.minutes.is_finite() && args.minutes > 0.0 && args.hz.is_finite() && args.hz > 0.0) {
        eprintln!("soak: --minutes and --hz must be positive");
        return ExitCode::FAILURE;
    }
    let frames = match crate_frames(30, 0.0, 320, 240) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("soak: {e}");
            return ExitCode::FAILURE;
        }
    };
    let config = NodeConfig {
        navigator: NavigatorConfig {
            costmap: CostmapConfig { origin: [-1.0, -3.0], size: [6.0, 6.0], ..CostmapConfig::default() },
            ..NavigatorConfig::default()
        },
        ..NodeConfig::new(repo().join("models/plantnav_scene.onnx"), repo().join("models/plantnav_scene.head.json"))
    };
    let mut core = match NodeCore::new(config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("soak: {e}");
            return ExitCode::FAILURE;
        }
    };
    let goal = PoseStamped {
        header: Header { stamp: time_of(0.0), frame_id: "map".into() },
        pose: plantnav_ros2::convert::pose_of(&nalgebra::Isometry3::translation(2.5, 0.0, 0.0)),
    };
    core.handle(Incoming::Goal(goal));
    let (mut rng, budget, minute) = (Rng(args.seed.max(1) * 0x9e37_79b9_7f4a_7c15), args.minutes * 60.0, 60.0);
    let (mut valid_frames, mut malformed_sent, mut malformed_dropped, mut hands) = (0u64, 0u64, 0u64, 0u64);
    let (mut first, mut last) = (Vec::new(), std::collections::VecDeque::new());
    let (mut rss_first, mut rss_peak) = (f64::NAN, 0.0f64);
    let start = Instant::now();
    let mut report_at = Duration::from_secs(60);
    let mut i = 0u64;
    while start.elapsed().as_secs_f64() < budget {
        let stamp = i as f64 / args.hz;
        let f = stamped(&frames[(i % frames.len() as u64) as usize], stamp);
        let dropped_before = core.stats().dropped;
        let clock = Instant::now();
        let messages = [
            Incoming::CameraInfo(Box::new(f.info.clone())),
            Incoming::Colour(Box::new(f.colour.clone())),
            Incoming::Depth(Box::new(f.depth.clone())),
            Incoming::CameraPose(f.pose.clone()),
        ];
        let mut bad_here = 0u64;
        for m in messages {
            core.handle(m);
            if rng.chance(1.0 / 9.0) {
                core.handle(malformed(&f, rng.below(8)));
                bad_here += 1;
            }
        }
        let dropped_now = core.stats().dropped - dropped_before;
        malformed_dropped += dropped_now;
        if dropped_now != bad_here {
            eprintln!("soak: frame {i}: {bad_here} malformed sent, {dropped_now} dropped");
        }
        if rng.chance(1.0 / (3.0 * args.hz)) {
            let hand = PointStamped {
                header: f.colour.header.clone(),
                point: Point { x: rng.below(320) as f64, y: rng.below(240) as f64, z: 0.9 },
            };
            core.handle(Incoming::Hand(hand));
            hands += 1;
        }
        let ms = clock.elapsed().as_secs_f64() * 1e3;
        valid_frames += 1;
        malformed_sent += bad_here;
        let t = start.elapsed().as_secs_f64();
        if t < minute {
            first.push(ms);
            rss_first = rss_mb();
        }
        last.push_back((t, ms));
        while last.front().is_some_and(|(t0, _)| t - t0 > minute) {
            last.pop_front();
        }
        rss_peak = rss_peak.max(rss_mb());
        if start.elapsed() >= report_at {
            eprintln!(
                "soak: {:.0} min, {valid_frames} frames, {malformed_sent} malformed, rss {:.0} MB",
                t / 60.0,
                rss_mb()
            );
            report_at += Duration::from_secs(60);
        }
        i += 1;
    }
    let stats = core.stats();
    let rss_end = rss_mb();
    let (f50, f99) = median_p99(&mut first);
    let (l50, l99) = median_p99(&mut last.iter().map(|(_, ms)| *ms).collect::<Vec<_>>());
    println!(
        "soak: {:.1} min, {valid_frames} valid frames at {} Hz stamps, {malformed_sent} malformed messages ({:.1} % of all), {hands} hands",
        start.elapsed().as_secs_f64() / 60.0,
        args.hz,
        100.0 * malformed_sent as f64 / (4 * valid_frames + malformed_sent + hands).max(1) as f64
    );
    println!("| minute | frame ms median | frame ms p99 | resident MB |");
    println!("|---|---|---|---|");
    println!("| first | {f50:.1} | {f99:.1} | {rss_first:.0} |");
    println!("| last | {l50:.1} | {l99:.1} | {rss_end:.0} |");
    println!(
        "node: {} frames processed, {} dropped, {} costmaps, {} refinements; peak resident {rss_peak:.0} MB",
        stats.frames, stats.dropped, stats.costmaps, stats.refinements
    );
    let mut failed = Vec::new();
    if stats.frames != valid_frames {
        failed.push(format!("{} of {valid_frames} valid frames processed", stats.frames));
    }
    if malformed_dropped != malformed_sent {
        failed.push(format!("{malformed_dropped} dropped of {malformed_sent} malformed"));
    }
    if l50 > 1.2 * f50 {
        failed.push(format!("the last minute's median {l50:.1} ms is over 1.2 × the first's {f50:.1} ms"));
    }
    if rss_end > 1.2 * rss_first {
        failed.push(format!("resident memory grew from {rss_first:.0} MB to {rss_end:.0} MB"));
    }
    for f in &failed {
        println!("SOAK FAILED: {f}");
    }
    if failed.is_empty() {
        println!("soak: flat and nothing valid dropped");
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
