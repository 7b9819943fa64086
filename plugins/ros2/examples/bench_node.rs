//! What a frame costs the node without the network: message conversion,
//! stamp matching, inference, fusion and the costmap, per 320×240 frame.
//!
//! `cargo run --release -p plantnav-ros2 --example bench_node`

use plantnav::stats::median;
use std::path::Path;
use std::time::Instant;

use plantnav::navigator::{CostmapConfig, NavigatorConfig};
use plantnav_ros2::config::{NodeConfig, PublishConfig};
use plantnav_ros2::convert;
use plantnav_ros2::core::{Incoming, NodeCore};
#[path = "../tests/support/sim_camera.rs"]
mod sim_camera;
use sim_camera::crate_frames;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let config = NodeConfig {
        navigator: NavigatorConfig {
            costmap: CostmapConfig { origin: [-10.0, -10.0], size: [20.0, 20.0], ..CostmapConfig::default() },
            ..NavigatorConfig::default()
        },
        publish: PublishConfig { voxels_every: 0, ..PublishConfig::default() },
        ..NodeConfig::new(repo.join("models/plantnav_scene.onnx"), repo.join("models/plantnav_scene.head.json"))
    };
    let mut core = NodeCore::new(config)?;
    let frames = crate_frames(40, 10.0, 320, 240)?;
    let (mut whole, mut conversion) = (Vec::new(), Vec::new());
    for (i, f) in frames.iter().enumerate() {
        let clock = Instant::now();
        let rgb = convert::rgb_image("c", &f.colour)?;
        let depth = convert::depth_image("d", &f.depth)?;
        conversion.push(clock.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box((rgb, depth));
        let clock = Instant::now();
        core.handle(Incoming::CameraInfo(Box::new(f.info.clone())));
        core.handle(Incoming::Colour(Box::new(f.colour.clone())));
        core.handle(Incoming::Depth(Box::new(f.depth.clone())));
        let out = core.handle(Incoming::CameraPose(f.pose.clone()));
        if i >= 5 {
            whole.push(clock.elapsed().as_secs_f64() * 1e3);
        }
        assert!(!out.is_empty(), "frame {i} produced no costmap");
    }
    let w = median(whole);
    println!("plantnav node core, 320x240, 20 m x 20 m costmap at 0.05 m, medians over {} frames:", frames.len() - 5);
    println!("  conversion (rgb8 + 16UC1 to plantnav images): {:.2} ms", median(conversion));
    println!(
        "  whole frame (conversion, sync, inference, fusion, costmap, OccupancyGrid): {w:.1} ms = {:.0} Hz",
        1e3 / w
    );
    Ok(())
}
