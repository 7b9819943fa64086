//! Where the pipeline shows its work: a sink that every stage reports to,
//! so a viewer (the `plantnav-rerun` plugin) can show why the robot thinks
//! a plant is a wall. The core depends on no viewer; every method has a
//! default that does nothing, and [`NullSink`] is the sink that ignores all.

use nalgebra::Isometry3;

use crate::camera::{DepthImage, PinholeIntrinsics};
use crate::costmap::Costmap2D;
use crate::frame::SemanticImage;
use crate::voxel_map::VoxelMap;

/// How serious an event is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventLevel {
    /// Routine.
    Info,
    /// The robot needs help or a guard refused something.
    Warning,
}

/// Receives every stage of the pipeline, frame by frame.
pub trait LogSink {
    /// The frame about to be reported: its index and time, seconds.
    fn set_time(&mut self, _frame: u64, _seconds: f64) {}

    /// The camera's intrinsics and pose.
    fn camera(&mut self, _intrinsics: &PinholeIntrinsics, _t_map_camera: &Isometry3<f64>) {}

    /// The colour image, row-major sRGB.
    fn rgb(&mut self, _width: u32, _height: u32, _rgb: &[[u8; 3]]) {}

    /// The registered depth image.
    fn depth(&mut self, _depth: &DepthImage) {}

    /// Which pixels of the next [`LogSink::semantics`] image an imprinted
    /// head row wins (`width × height` of that image), so that viewers can
    /// show them as their own label. Only called once the head has one.
    fn imprinted_pixels(&mut self, _width: u32, _height: u32, _won: &[bool]) {}

    /// The scene model's output: classes and traversability.
    fn semantics(&mut self, _semantics: &SemanticImage) {}

    /// A detected hand keypoint, pixels.
    fn hand_keypoint(&mut self, _u: f64, _v: f64, _confidence: f64) {}

    /// A mask over the camera image, `width × height`, row-major, values in
    /// [0, 1]: `"interaction"` (depth pixels in touched voxels, OR-ed over
    /// the touch frames) or `"training"` (the training mask at feature
    /// resolution, the weights imprinting used).
    fn mask(&mut self, _name: &str, _width: u32, _height: u32, _values: &[f32]) {}

    /// The voxel map after fusing a frame; `changed` are the columns
    /// (x, y keys) whose voxels changed since the previous call.
    fn voxels(&mut self, _map: &VoxelMap, _changed: &[(i32, i32)]) {}

    /// The combined costmap.
    fn costmap(&mut self, _costmap: &Costmap2D) {}

    /// The robot's base pose and its footprint `[length, width]`, metres.
    fn robot(&mut self, _t_map_base: &Isometry3<f64>, _footprint: [f64; 2]) {}

    /// The planned path, map frame.
    fn path(&mut self, _waypoints: &[(f64, f64)]) {}

    /// Something happened: a stuck moment, a refinement decision.
    fn event(&mut self, _level: EventLevel, _text: &str) {}

    /// How long a stage took, milliseconds.
    fn timing(&mut self, _stage: &str, _ms: f64) {}
}

/// The sink that ignores everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct NullSink;

impl LogSink for NullSink {}

/// A borrowed sink is a sink: a driver lends its sink to a
/// [`Navigator`](crate::navigator::Navigator) for one run.
impl<T: LogSink + ?Sized> LogSink for &mut T {
    fn set_time(&mut self, frame: u64, seconds: f64) {
        (**self).set_time(frame, seconds);
    }
    fn camera(&mut self, intrinsics: &PinholeIntrinsics, t_map_camera: &Isometry3<f64>) {
        (**self).camera(intrinsics, t_map_camera);
    }
    fn rgb(&mut self, width: u32, height: u32, rgb: &[[u8; 3]]) {
        (**self).rgb(width, height, rgb);
    }
    fn depth(&mut self, depth: &DepthImage) {
        (**self).depth(depth);
    }
    fn imprinted_pixels(&mut self, width: u32, height: u32, won: &[bool]) {
        (**self).imprinted_pixels(width, height, won);
    }
    fn semantics(&mut self, semantics: &SemanticImage) {
        (**self).semantics(semantics);
    }
    fn hand_keypoint(&mut self, u: f64, v: f64, confidence: f64) {
        (**self).hand_keypoint(u, v, confidence);
    }
    fn mask(&mut self, name: &str, width: u32, height: u32, values: &[f32]) {
        (**self).mask(name, width, height, values);
    }
    fn voxels(&mut self, map: &VoxelMap, changed: &[(i32, i32)]) {
        (**self).voxels(map, changed);
    }
    fn costmap(&mut self, costmap: &Costmap2D) {
        (**self).costmap(costmap);
    }
    fn robot(&mut self, t_map_base: &Isometry3<f64>, footprint: [f64; 2]) {
        (**self).robot(t_map_base, footprint);
    }
    fn path(&mut self, waypoints: &[(f64, f64)]) {
        (**self).path(waypoints);
    }
    fn event(&mut self, level: EventLevel, text: &str) {
        (**self).event(level, text);
    }
    fn timing(&mut self, stage: &str, ms: f64) {
        (**self).timing(stage, ms);
    }
}
