//! The two clearing methods agree: projective footprints and the 3D DDA
//! ray walk clear the same voxels over a moving camera's frames.

use nalgebra::Point3;
use plantnav::camera::{PinholeIntrinsics, optical_pose};
use plantnav::frame::SemanticClass;
use plantnav::synthetic::{LabelledBox, aisle_scene};
use plantnav::voxel_map::{ClearingMethod, VoxelMap, VoxelMapConfig};
use proptest::prelude::*;

fn map(clearing: ClearingMethod) -> VoxelMap {
    VoxelMap::new(VoxelMapConfig { clearing, ..Default::default() }).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]

    #[test]
    fn projective_and_ray_walk_clear_the_same_voxels(
        poses in prop::collection::vec((-0.3f64..1.5, -0.4f64..0.4, 0.3f64..1.0, -0.6f64..0.6, 0.0f64..0.6), 2..6),
        obstacle in (0.8f64..3.0, -0.5f64..0.5),
        max_ray_length in 1.5f64..5.0,
        clearing_core in prop_oneof![Just(1.0), Just(0.5), 0.2f64..=1.0],
    ) {
        let k = PinholeIntrinsics::from_fov(1.4, 96, 72).unwrap();
        let mut projective = map(ClearingMethod::Projective);
        let mut walk = map(ClearingMethod::RayWalk);
        for m in [&mut projective, &mut walk] {
            let mut cfg = *m.config();
            cfg.max_ray_length = max_ray_length;
            cfg.clearing_core = clearing_core;
            *m = VoxelMap::new(cfg).unwrap();
        }
        let mut scene = aisle_scene();
        let (bx, by) = obstacle;
        let with_box = scene.clone().with_box(LabelledBox::new([bx, by, 0.0], [bx + 0.2, by + 0.3, 0.7], SemanticClass::ArtificialObject, 0.0));
        scene.max_depth = 6.0;
        for (i, &(x, y, z, yaw, pitch)) in poses.iter().enumerate() {
            // The obstacle is there for the first frames only, so later ones clear it.
            let s = if i < poses.len() / 2 { &with_box } else { &scene };
            let f = s.render(&k, &optical_pose(Point3::new(x, y, z), yaw, pitch), 4, 0.9, i as f64).unwrap();
            let a = projective.integrate(&f).unwrap();
            let b = walk.integrate(&f).unwrap();
            prop_assert_eq!(a, b, "frame {}", i);
        }
        let mut pa: Vec<_> = projective.iter().map(|(k, v)| (k, v.occupancy_log_odds())).collect();
        let mut pb: Vec<_> = walk.iter().map(|(k, v)| (k, v.occupancy_log_odds())).collect();
        pa.sort_by_key(|x| x.0);
        pb.sort_by_key(|x| x.0);
        prop_assert_eq!(pa, pb);
    }
}
