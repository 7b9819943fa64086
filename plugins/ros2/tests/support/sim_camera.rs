#![allow(dead_code)] // shared by the tests and the examples; each uses a part
//! A stand-in RGB-D camera: simulator frames as the ROS 2 messages a real
//! camera driver and localisation would publish (`rgb8` colour, `16UC1`
//! depth in millimetres, camera info, the optical frame's pose), for the
//! tests and the DDS interop check.
//!
//! The scene ([`crate_scene`]) is a crate standing on open floor ahead and
//! to the left of a camera that creeps towards it: the cells under the
//! crate must come out lethal and the open floor to the right free.

use nalgebra::Point3;
use plantnav::camera::{PinholeIntrinsics, is_valid_depth, optical_pose};
use plantnav_sim::SimError;
use plantnav_sim::Variety;
use plantnav_sim::render::{CameraRig, Renderer, SensorNoise};
use plantnav_sim::world::{GroundKind, ObjectSpec, RowSpec, WorldSpec};
use ros2_interfaces_jazzy_serde::geometry_msgs::msg::PoseStamped;
use ros2_interfaces_jazzy_serde::sensor_msgs::msg::{CameraInfo, Image};
use ros2_interfaces_jazzy_serde::std_msgs::msg::Header;

use plantnav_ros2::convert::{pose_of, time_of};

/// One frame's messages.
#[derive(Debug, Clone)]
pub struct CameraMessages {
    /// `rgb8`.
    pub colour: Image,
    /// `16UC1`, millimetres, 0 = no return.
    pub depth: Image,
    /// Intrinsics (plumb bob, no distortion).
    pub info: CameraInfo,
    /// The optical frame in `map`.
    pub pose: PoseStamped,
}

/// Where the scene's cells must end up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Expected {
    /// Points (map frame, metres) that must be lethal: the crate's seen faces.
    pub lethal: [[f64; 2]; 2],
    /// Points that must be free: open floor.
    pub free: [[f64; 2]; 2],
}

/// The crate scene and what its costmap must show.
pub fn crate_scene() -> (WorldSpec, Expected) {
    let world = WorldSpec {
        seed: 3,
        ground: GroundKind::Concrete,
        rows: Vec::new(),
        objects: vec![ObjectSpec::Box { at: [2.2, 0.55], size: [0.6, 0.6, 0.7], yaw_deg: 0.0 }],
    };
    // The faces the camera sees (front at x = 1.9, right at y = 0.25) are
    // lethal; the crate's hidden inside is inscribed (99), which nav2 treats
    // as impassable for the robot's centre too.
    let expected = Expected { lethal: [[1.92, 0.55], [2.3, 0.24]], free: [[1.6, -0.8], [2.2, -0.9]] };
    (world, expected)
}

/// `n` frames of the crate scene, 0.1 s apart from `t0`, the camera
/// moving from x = 0 towards the crate; `width × height` images.
pub fn crate_frames(n: usize, t0: f64, width: u32, height: u32) -> Result<Vec<CameraMessages>, SimError> {
    let (spec, _) = crate_scene();
    let world = spec.build()?;
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), width, height)
        .map_err(|e| SimError::Invalid { field: "camera".into(), message: e.to_string() })?;
    let renderer = Renderer { noise: SensorNoise::default(), seed: 11, ..Renderer::default() };
    (0..n)
        .map(|i| {
            let stamp = t0 + 0.1 * i as f64;
            let rig = CameraRig {
                intrinsics: k,
                t_map_camera: optical_pose(Point3::new(0.03 * i as f64, 0.0, 0.6), 0.1, 0.3),
            };
            let f = renderer.render(&world, &rig, i as u64);
            Ok(messages(&f.rgb, f.depth.data(), &k, &rig, stamp))
        })
        .collect()
}

/// A frame's messages and the pixel `(u, v)` of the plant part a hand touches.
pub type TouchFrame = (CameraMessages, (f64, f64));

/// `n` frames of a row whose end is overgrown by the flowering variety
/// (the one the shipped model was not trained on), seen from the cross
/// aisle, with the pixel of a flowering plant part in each frame: where a
/// person's hand would be when touching it.
pub fn flowering_frames(n: usize, t0: f64) -> Result<Vec<TouchFrame>, SimError> {
    let world = WorldSpec {
        seed: 5,
        ground: GroundKind::Concrete,
        rows: vec![RowSpec {
            from: [-3.0, 0.0],
            to: [1.0, 0.0],
            spacing: 0.5,
            height: 1.0,
            leaf_reach: 0.45,
            variety: Variety::Common,
            end_overgrowth: 0.8,
            end_variety: Some(Variety::Flowering),
        }],
        objects: Vec::new(),
    }
    .build()?;
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), 320, 240)
        .map_err(|e| SimError::Invalid { field: "camera".into(), message: e.to_string() })?;
    let flowering = Variety::ALL.iter().position(|v| *v == Variety::Flowering).unwrap_or(2) as u8;
    let renderer = Renderer { noise: SensorNoise::default(), seed: 5, ..Renderer::default() };
    (0..n)
        .map(|i| {
            let rig = CameraRig {
                intrinsics: k,
                t_map_camera: optical_pose(Point3::new(3.2, 0.0, 0.7), std::f64::consts::PI, 0.3),
            };
            let f = renderer.render(&world, &rig, i as u64);
            // The flowering pixel nearest the image centre.
            let (w, h) = (f.width as i64, f.height as i64);
            let best = (0..f.variety.len())
                .filter(|&j| f.variety[j] == flowering && f.depth.data()[j] > 0.0)
                .min_by_key(|&j| {
                    let (c, r) = (j as i64 % w - w / 2, j as i64 / w - h / 2);
                    c * c + r * r
                })
                .ok_or_else(|| SimError::Invalid {
                    field: "scene".into(),
                    message: "no flowering pixel in view".into(),
                })?;
            let hand = ((best as i64 % w) as f64, (best as i64 / w) as f64);
            Ok((messages(&f.rgb, f.depth.data(), &k, &rig, t0 + 0.1 * i as f64), hand))
        })
        .collect()
}

/// The messages of one frame.
pub fn messages(
    rgb: &[[u8; 3]],
    depth_m: &[f32],
    k: &PinholeIntrinsics,
    rig: &CameraRig,
    stamp: f64,
) -> CameraMessages {
    let header = |frame: &str| Header { stamp: time_of(stamp), frame_id: frame.into() };
    let (w, h) = (k.width, k.height);
    let colour = Image {
        header: header("camera_color_optical_frame"),
        height: h,
        width: w,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: w * 3,
        data: rgb.iter().flatten().copied().collect(),
    };
    let depth = Image {
        header: header("camera_color_optical_frame"),
        height: h,
        width: w,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: w * 2,
        data: depth_m
            .iter()
            .flat_map(|&d| {
                let mm = if is_valid_depth(d) { (f64::from(d) * 1000.0).round().min(65535.0) as u16 } else { 0 };
                mm.to_le_bytes()
            })
            .collect(),
    };
    let info = CameraInfo {
        header: header("camera_color_optical_frame"),
        height: h,
        width: w,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..CameraInfo::default()
    };
    let pose = PoseStamped { header: header("map"), pose: pose_of(&rig.t_map_camera) };
    CameraMessages { colour, depth, info, pose }
}
