//! Bad input returns an error that names the problem.

use nalgebra::{Isometry3, Point3};
use plantnav::camera::{CameraError, DepthImage, PinholeIntrinsics, optical_pose};
use plantnav::costmap::{CostmapError, CostmapGeometry, PlantLayer, PlantLayerConfig};
use plantnav::frame::{Frame, FrameError, SemanticClass, SemanticImage};
use plantnav::synthetic::SyntheticScene;
use plantnav::voxel_map::{VoxelMap, VoxelMapConfig, VoxelMapError};

fn good_frame() -> Frame {
    let k = PinholeIntrinsics::from_fov(1.2, 64, 48).unwrap();
    let pose = optical_pose(Point3::new(0.0, 0.0, 0.6), 0.0, 0.35);
    SyntheticScene::ground_only().render(&k, &pose, 4, 0.9, 0.0).unwrap()
}

fn map() -> VoxelMap {
    VoxelMap::new(VoxelMapConfig::default()).unwrap()
}

#[test]
fn depth_and_probability_size_mismatch() {
    let mut f = good_frame();
    f.semantics = SemanticImage::uniform(15, 12, SemanticClass::Ground, 0.9, 0.5).unwrap();
    let e = map().integrate(&f).unwrap_err();
    assert!(matches!(e, VoxelMapError::Frame(FrameError::ResolutionMismatch { prob_w: 15, .. })), "{e}");
    assert!(e.to_string().contains("15x12"), "{e}");
}

#[test]
fn depth_and_intrinsics_size_mismatch() {
    let mut f = good_frame();
    f.depth = DepthImage::new(32, 24, vec![1.0; 32 * 24]).unwrap();
    let e = map().integrate(&f).unwrap_err();
    assert!(matches!(e, VoxelMapError::Frame(FrameError::Camera(CameraError::SizeMismatch { .. }))), "{e}");
}

#[test]
fn probabilities_that_do_not_sum_to_one() {
    let e = SemanticImage::new(2, 1, vec![[0.3, 0.3, 0.4], [0.6, 0.6, 0.0]], vec![0.5, 0.5]).unwrap_err();
    assert!(matches!(e, FrameError::NotADistribution { col: 1, row: 0, .. }), "{e}");
    assert!(e.to_string().contains("(1, 0)"), "{e}");
}

#[test]
fn nan_or_infinite_poses() {
    let mut f = good_frame();
    f.t_map_camera.translation.vector.y = f64::INFINITY;
    let e = map().integrate(&f).unwrap_err();
    assert!(e.to_string().contains("t_map_camera"), "{e}");
    let mut f = good_frame();
    f.t_map_camera.rotation =
        nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    assert!(map().integrate(&f).is_err());
    let mut f = good_frame();
    f.stamp = f64::NAN;
    assert!(map().integrate(&f).unwrap_err().to_string().contains("stamp"));
}

#[test]
fn resolution_not_positive() {
    for s in [0.0, -0.05, f64::NAN] {
        let e = VoxelMap::new(VoxelMapConfig { voxel_size: s, ..Default::default() }).unwrap_err();
        assert!(matches!(e, VoxelMapError::BadResolution(_)), "{e}");
        assert!(e.to_string().contains("voxel_size"));
        assert!(matches!(CostmapGeometry::new(0.0, 0.0, s, 10, 10), Err(CostmapError::BadResolution(_))));
    }
}

#[test]
fn grids_too_large_for_memory() {
    let e = CostmapGeometry::new(0.0, 0.0, 0.01, 50_000, 50_000).unwrap_err();
    assert!(matches!(e, CostmapError::TooLarge { cells: 2_500_000_000, .. }), "{e}");
    let e = VoxelMap::new(VoxelMapConfig {
        voxel_size: 0.005,
        max_ray_length: 20.0,
        max_range: 20.0,
        ..Default::default()
    })
    .unwrap_err();
    assert!(matches!(e, VoxelMapError::TooLarge { .. }), "{e}");
    // A subnormal voxel size (found by fuzzing a saved map) is too large
    // as well, not an overflow.
    let e = VoxelMap::new(VoxelMapConfig { voxel_size: 1e-320, ..Default::default() }).unwrap_err();
    assert!(matches!(e, VoxelMapError::TooLarge { .. }), "{e}");
}

#[test]
fn points_outside_the_key_range() {
    let m = map();
    let e = m.voxel_at(&Point3::new(1.0e6, 0.0, 0.0)).unwrap_err();
    assert!(matches!(e, VoxelMapError::OutOfKeyRange { .. }), "{e}");
    assert!(m.voxel_at(&Point3::new(f64::NAN, 0.0, 0.0)).is_err());
    let mut f = good_frame();
    f.t_map_camera = Isometry3::translation(52_426.0, 0.0, 0.0) * f.t_map_camera;
    assert!(matches!(map().integrate(&f), Err(VoxelMapError::OutOfKeyRange { .. })));
}

#[test]
fn bad_map_and_layer_settings() {
    let e = VoxelMap::new(VoxelMapConfig { min_range: 6.0, ..Default::default() }).unwrap_err();
    assert!(e.to_string().contains("min_range"), "{e}");
    let mut cfg = VoxelMapConfig::default();
    cfg.sensor.prob_miss = 0.7;
    assert!(matches!(VoxelMap::new(cfg), Err(VoxelMapError::BadSensorModel(_))));
    let e = PlantLayer::try_new(PlantLayerConfig { passable_cost: 0, ..Default::default() }).err().unwrap();
    assert!(e.to_string().contains("passable_cost"), "{e}");
    let e = PlantLayer::try_new(PlantLayerConfig { robot_height: 0.0, ..Default::default() }).err().unwrap();
    assert!(e.to_string().contains("robot_height"), "{e}");
    for core in [0.0, 1.5, f64::NAN] {
        let e = VoxelMap::new(VoxelMapConfig { clearing_core: core, ..Default::default() }).unwrap_err();
        assert!(e.to_string().contains("clearing_core"), "{e}");
    }
}

#[test]
fn bad_queries() {
    let m = map();
    assert!(matches!(m.keys_in_sphere(&Point3::origin(), -1.0), Err(VoxelMapError::BadQuery(_))));
    assert!(matches!(m.keys_in_sphere(&Point3::origin(), f64::NAN), Err(VoxelMapError::BadQuery(_))));
    let inverted = parry3d_f64::bounding_volume::Aabb::new(Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 1.0));
    assert!(matches!(m.keys_in_aabb(&inverted), Err(VoxelMapError::BadQuery(_))));
}
