//! Median latency of the shipped scene model through ONNX Runtime at
//! 320x240 and 640x480 with 1 and 2 threads, and of the whole frame
//! (inference + cosine head + voxel fusion + costmap update) at 320x240.
//!
//! `cargo run --release -p plantnav-ort --example bench_inference`
//! Targets: <= 40 ms inference at 320x240 with 2 threads; whole frame >= 15 Hz.

use plantnav::stats::median;
use std::time::Instant;

use plantnav::camera::PinholeIntrinsics;
use plantnav::costmap::{CostmapGeometry, InflationLayer, LayeredCostmap, PlantLayer};
use plantnav::frame::Frame;
use plantnav::head::CosineHead;
use plantnav::scene_model::{RgbImage, SceneModel};
use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::dataset::DatasetConfig;
use plantnav_sim::robot::Robot;
use plantnav_sim::scenario::Scenario;
use plantnav_sim::{CameraRig, RenderedFrame, Renderer};

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let runs = 30;
    let head = CosineHead::load(&shipped().head)?;
    for (w, h) in [(320, 240), (640, 480)] {
        let config = DatasetConfig { width: w, height: h, ..Default::default() };
        let sample = config.sample(7, 0)?;
        let rgb = RgbImage::new(w, h, sample.frame.rgb.clone())?;
        for threads in [1, 2] {
            let mut model = OrtSceneModel::load(&OrtConfig { threads, ..OrtConfig::new(shipped().onnx) })?;
            model.infer(&rgb)?;
            let times: Vec<f64> = (0..runs)
                .map(|_| {
                    let t = Instant::now();
                    model.infer(&rgb).expect("inference");
                    t.elapsed().as_secs_f64() * 1e3
                })
                .collect::<Vec<_>>();
            println!("inference {w}x{h}, {threads} thread(s): median {:.2} ms over {runs} runs", median(times));
        }
    }

    // The whole frame at 320x240: a camera driving up the demo's cross aisle.
    let scenario =
        Scenario::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../sim_scenarios/row_end_touch.toml").as_ref())?;
    let world = scenario.world.build()?;
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), 320, 240)?;
    let renderer = Renderer { seed: 3, ..Default::default() };
    let samples: Vec<(RenderedFrame, CameraRig)> = (0..runs)
        .map(|i| {
            let robot = Robot::new(scenario.spec.robot.body, [6.75, -2.4 + 0.05 * i as f64, 90.0]);
            let rig = CameraRig { intrinsics: k, t_map_camera: robot.t_map_camera() };
            (renderer.render(&world, &rig, i as u64), rig)
        })
        .collect();
    let mut model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx))?;
    let mut map = VoxelMap::new(VoxelMapConfig { voxel_size: 0.05, ..Default::default() })?;
    let mut costmap = LayeredCostmap::new(CostmapGeometry::new(-0.9, -3.0, 0.05, 166, 120)?);
    costmap.add_layer(PlantLayer::new(Default::default())).add_layer(InflationLayer::new(Default::default()));
    let (mut total, mut stages) = (Vec::new(), [Vec::new(), Vec::new(), Vec::new(), Vec::new()]);
    for (i, (f, rig)) in samples.iter().enumerate() {
        let rgb = RgbImage::new(f.width, f.height, f.rgb.clone())?;
        let t0 = Instant::now();
        let out = model.infer(&rgb)?;
        let t1 = Instant::now();
        let semantics = head.semantic_image(&out)?;
        let t2 = Instant::now();
        let frame = Frame {
            depth: f.depth.clone(),
            intrinsics: rig.intrinsics,
            t_map_camera: rig.t_map_camera,
            semantics,
            stamp: i as f64,
            people: None,
        };
        map.integrate(&frame)?;
        let t3 = Instant::now();
        let changed = map.take_dirty_columns();
        costmap.update_columns(&map, &changed);
        let t4 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        for (v, x) in stages.iter_mut().zip([ms(t0, t1), ms(t1, t2), ms(t2, t3), ms(t3, t4)]) {
            v.push(x);
        }
        total.push(ms(t0, t4));
    }
    let [a, b, c, d] = stages.map(median);
    let whole = median(total);
    println!(
        "whole frame 320x240, 2 threads: median {whole:.1} ms ({:.0} Hz): inference {a:.1}, head {b:.1}, fusion {c:.1}, costmap {d:.2} ms",
        1e3 / whole
    );
    Ok(())
}
