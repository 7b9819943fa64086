//! Workloads shared by `benches/fusion.rs` and `examples/bench_fusion.rs`,
//! so that the criterion figures and the printed line measure the same thing.

use std::path::Path;

use plantnav::camera::PinholeIntrinsics;
use plantnav::costmap::{
    CostmapGeometry, InflationConfig, InflationLayer, LayeredCostmap, OccupancyGridData, PlantLayer, StaticLayer,
};
use plantnav::frame::Frame;
use plantnav::synthetic::{aisle_camera_pose, aisle_scene};
use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};

/// A rendered aisle frame at `width × height` (an 87° RGB-D camera), with
/// scene-model output at 1/4 resolution.
pub fn aisle_frame(width: u32, height: u32) -> Frame {
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), width, height).expect("valid camera");
    aisle_scene().render(&k, &aisle_camera_pose(), 4, 0.85, 0.0).expect("valid frame")
}

/// A map at 0.05 m that has already fused `frame` a few times.
pub fn warm_map(frame: &Frame) -> VoxelMap {
    let mut map = VoxelMap::new(VoxelMapConfig::default()).expect("valid config");
    for _ in 0..3 {
        map.integrate(frame).expect("valid frame");
    }
    map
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
