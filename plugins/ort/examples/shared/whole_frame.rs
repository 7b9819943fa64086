//! The whole frame as a robot runs it (inference, cosine head, voxel
//! fusion, costmap update), timed on a camera driving up the demo's cross
//! aisle; shared by `bench_inference` and `gpu_check`.

use std::time::Instant;

use plantnav::camera::PinholeIntrinsics;
use plantnav::costmap::{CostmapGeometry, InflationLayer, LayeredCostmap, PlantLayer};
use plantnav::frame::Frame;
use plantnav::head::CosineHead;
use plantnav::scene_model::{RgbImage, SceneModel};
use plantnav::stats::median;
use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};
use plantnav_ort::OrtSceneModel;
use plantnav_sim::robot::Robot;
use plantnav_sim::scenario::Scenario;
use plantnav_sim::{CameraRig, Renderer};

/// Median milliseconds of each stage and of the whole frame.
pub struct WholeFrame {
    pub total: f64,
    pub inference: f64,
    pub head: f64,
    pub fusion: f64,
    pub costmap: f64,
}

impl WholeFrame {
    /// Frames a second at the median.
    pub fn hz(&self) -> f64 {
        1e3 / self.total
    }
}

/// Renders `runs` frames of `width × height` up the demo's cross aisle and
/// times the whole frame on each (the renderer is not timed).
pub fn whole_frame(
    model: &mut OrtSceneModel,
    head: &CosineHead,
    width: u32,
    height: u32,
    runs: usize,
) -> Result<WholeFrame, Box<dyn std::error::Error>> {
    let scenario =
        Scenario::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../sim_scenarios/row_end_touch.toml").as_ref())?;
    let world = scenario.world.build()?;
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), width, height)?;
    let renderer = Renderer { seed: 3, ..Default::default() };
    let mut map = VoxelMap::new(VoxelMapConfig { voxel_size: 0.05, ..Default::default() })?;
    let mut costmap = LayeredCostmap::new(CostmapGeometry::new(-0.9, -3.0, 0.05, 166, 120)?);
    costmap.add_layer(PlantLayer::new(Default::default())).add_layer(InflationLayer::new(Default::default()));
    let (mut total, mut stages) = (Vec::new(), [Vec::new(), Vec::new(), Vec::new(), Vec::new()]);
    for i in 0..runs {
        let robot = Robot::new(scenario.spec.robot.body, [6.75, -2.4 + 0.05 * i as f64, 90.0]);
        let rig = CameraRig { intrinsics: k, t_map_camera: robot.t_map_camera() };
        let f = renderer.render(&world, &rig, i as u64);
        let rgb = RgbImage::new(f.width, f.height, f.rgb.clone())?;
        let t0 = Instant::now();
        let out = model.infer(&rgb)?;
        let t1 = Instant::now();
        let semantics = head.semantic_image(&out)?;
        let t2 = Instant::now();
        let frame = Frame {
            depth: f.depth,
            intrinsics: k,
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
    let [inference, head, fusion, costmap] = stages.map(median);
    Ok(WholeFrame { total: median(total), inference, head, fusion, costmap })
}
