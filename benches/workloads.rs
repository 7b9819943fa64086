//! Workloads shared by `benches/fusion.rs` and `examples/bench_fusion.rs`,
//! so that the criterion figures and the printed line measure the same thing.

use std::path::Path;

use nalgebra::{Isometry3, Vector3};
use plantnav::camera::PinholeIntrinsics;
use plantnav::costmap::{
    CostmapGeometry, InflationConfig, InflationLayer, LayeredCostmap, OccupancyGridData, PlantLayer, StaticLayer,
};
use plantnav::frame::Frame;
use plantnav::synthetic::{aisle_camera_pose, aisle_scene};
use plantnav::voxel_map::{MapStamp, Voxel, VoxelKey, VoxelMap, VoxelMapConfig};

/// Eight frames of a robot driving 0.7 m into the aisle while its camera
/// sways ±0.15 rad, at `width × height` (an 87° RGB-D camera), scene-model
/// output at 1/4 resolution. Each frame sees voxels the others made, so
/// fusing them in turn exercises clearing as driving does.
pub fn aisle_frames(width: u32, height: u32) -> Vec<Frame> {
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), width, height).expect("valid camera");
    (0..8)
        .map(|i| {
            let x = 0.1 * f64::from(i);
            let yaw = 0.15 * (f64::from(i) * 1.3).sin();
            let pose = Isometry3::translation(x, 0.0, 0.0) * aisle_camera_pose() * rotation_about_y(yaw);
            aisle_scene().render(&k, &pose, 4, 0.85, f64::from(i) / 30.0).expect("valid frame")
        })
        .collect()
}

/// Pans an optical frame by `angle` (about its own y axis, which points down).
fn rotation_about_y(angle: f64) -> Isometry3<f64> {
    Isometry3::rotation(Vector3::y() * angle)
}

/// A map at 0.05 m that has already fused every frame twice.
pub fn warm_map(frames: &[Frame]) -> VoxelMap {
    let mut map = VoxelMap::new(VoxelMapConfig::default()).expect("valid config");
    for f in frames.iter().chain(frames) {
        map.integrate(f).expect("valid frame");
    }
    map
}

/// Adds `n` occupied voxels 50 m and more from the aisle, in 2 m tall
/// walls one voxel thick, as the rest of a big greenhouse would hold them.
pub fn add_far_voxels(map: &mut VoxelMap, n: usize) {
    let mut v = Voxel::unobserved(MapStamp::default());
    v.fuse_occupancy(true, &map.config().sensor);
    for i in 0..n as i32 {
        let (z, along) = (i % 40, i / 40);
        let key = VoxelKey::new(1000 + along % 2000, 40 * (along / 2000), z);
        map.insert(key, v.clone()).expect("in range");
    }
}

/// The 20 m × 20 m greenhouse costmap (static walls, plant layer,
/// inflation) at 0.05 m: 400 × 400 cells.
pub fn greenhouse_costmap() -> LayeredCostmap {
    let static_layer = StaticLayer::from_file(Path::new("maps/greenhouse_20x20.yaml")).expect("shipped map");
    let mut cm = LayeredCostmap::new(*static_layer.geometry());
    cm.add_layer(static_layer)
        .add_layer(PlantLayer::new(Default::default()))
        .add_layer(InflationLayer::new(InflationConfig::default()));
    cm
}

/// 400 × 400 cells of greenhouse benches: eight 0.3 m rows across the bay,
/// open at alternate ends, so the way from one corner to the other snakes
/// through every aisle. Inflated; the hard case for A*.
pub fn serpentine_costmap() -> LayeredCostmap {
    let g = CostmapGeometry::new(-10.0, -10.0, 0.05, 400, 400).expect("valid geometry");
    let data = (0..g.height)
        .flat_map(|j| (0..g.width).map(move |i| (i, j)))
        .map(|(i, j)| {
            let row = (j as i32 - 20) / 45;
            let in_row = (j as i32 - 20) % 45 < 6 && (0..8).contains(&row) && j >= 20;
            let gap = if row % 2 == 0 { i >= 370 } else { i < 30 };
            if in_row && !gap { 100 } else { 0 }
        })
        .collect();
    let mut cm = LayeredCostmap::new(g);
    cm.add_layer(StaticLayer::new(OccupancyGridData { geometry: g, data }))
        .add_layer(InflationLayer::new(InflationConfig::default()));
    cm.update_without_map();
    cm
}
