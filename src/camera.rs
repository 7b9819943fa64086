//! Pinhole camera model, registered depth images and pose checks.
//!
//! Camera frames follow the optical convention (x right, y down, z forward);
//! poses are `nalgebra::Isometry3<f64>` named `t_<to>_<from>`, so
//! `p_map = t_map_camera * p_camera`.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// What is wrong with a camera, a depth image or a pose.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    /// A focal length or principal point is zero, negative or not finite.
    #[error("invalid intrinsics: {0}")]
    InvalidIntrinsics(String),
    /// The image has no pixels.
    #[error("image size {width}x{height} has no pixels")]
    EmptyImage {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// The pixel buffer does not hold width × height values.
    #[error("depth buffer holds {len} values, expected {width}x{height} = {expected}")]
    BufferSize {
        /// Values in the buffer.
        len: usize,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// width × height.
        expected: usize,
    },
    /// The depth image and the intrinsics disagree on the image size.
    #[error("depth image is {depth_w}x{depth_h} but the intrinsics describe {cam_w}x{cam_h}")]
    SizeMismatch {
        /// Depth width.
        depth_w: u32,
        /// Depth height.
        depth_h: u32,
        /// Intrinsics width.
        cam_w: u32,
        /// Intrinsics height.
        cam_h: u32,
    },
    /// A pose holds NaN or infinite values.
    #[error("pose {name} is not finite")]
    NonFinitePose {
        /// The pose's name, e.g. `t_map_camera`.
        name: &'static str,
    },
    /// A pose's rotation is not a unit quaternion (built unchecked), so it
    /// would scale points, not just turn them.
    #[error("pose {name}: its rotation quaternion has norm {norm}, not 1")]
    NotUnitRotation {
        /// The pose's name.
        name: &'static str,
        /// The quaternion's norm.
        norm: f64,
    },
}

/// Pinhole intrinsics of an undistorted (or rectified) camera, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinholeIntrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel centres are at integer + 0.5).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl PinholeIntrinsics {
    /// Checked constructor: focal lengths must be positive and finite, the
    /// principal point finite and the image non-empty.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Result<Self, CameraError> {
        let k = Self { fx, fy, cx, cy, width, height };
        k.validate()?;
        Ok(k)
    }

    /// Intrinsics of an ideal camera with the given horizontal field of view
    /// (radians), square pixels and the principal point at the image centre.
    pub fn from_fov(horizontal_fov: f64, width: u32, height: u32) -> Result<Self, CameraError> {
        if !(horizontal_fov > 0.0 && horizontal_fov < std::f64::consts::PI) {
            return Err(CameraError::InvalidIntrinsics(format!(
                "horizontal field of view {horizontal_fov} rad is not in (0, pi)"
            )));
        }
        let f = f64::from(width) / 2.0 / (horizontal_fov / 2.0).tan();
        Self::new(f, f, f64::from(width) / 2.0, f64::from(height) / 2.0, width, height)
    }

    /// Returns an error naming the first bad value.
    pub fn validate(&self) -> Result<(), CameraError> {
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(CameraError::InvalidIntrinsics(format!("{name} = {v} must be positive and finite")));
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(CameraError::InvalidIntrinsics(format!("{name} = {v} must be finite")));
            }
        }
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::EmptyImage { width: self.width, height: self.height });
        }
        Ok(())
    }

    /// Projects a point in the camera frame to continuous pixel coordinates
    /// `(u, v) = (fx·x/z + cx, fy·y/z + cy)`. `None` behind or on the image
    /// plane (z ≤ 0) or outside the image.
    pub fn project(&self, p_camera: &Point3<f64>) -> Option<(f64, f64)> {
        if p_camera.z <= 0.0 {
            return None;
        }
        let u = self.fx * p_camera.x / p_camera.z + self.cx;
        let v = self.fy * p_camera.y / p_camera.z + self.cy;
        let inside = u >= 0.0 && v >= 0.0 && u < f64::from(self.width) && v < f64::from(self.height);
        inside.then_some((u, v))
    }

    /// Back-projects continuous pixel `(u, v)` at depth `z` (metres along the
    /// optical axis, not range) to the camera frame:
    /// `((u − cx)·z/fx, (v − cy)·z/fy, z)`.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        Point3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// Back-projects the centre of integer pixel `(col, row)`.
    pub fn back_project_pixel(&self, col: u32, row: u32, z: f64) -> Point3<f64> {
        self.back_project(f64::from(col) + 0.5, f64::from(row) + 0.5, z)
    }
}

/// A depth image registered to the colour image: metres along the optical
/// axis, row-major. 0, NaN and ±inf mean "no return".
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    width: u32,
    height: u32,
    data: Vec<f32>,
}

impl DepthImage {
    /// Wraps a row-major buffer of `width × height` depths in metres.
    pub fn new(width: u32, height: u32, data: Vec<f32>) -> Result<Self, CameraError> {
        if width == 0 || height == 0 {
            return Err(CameraError::EmptyImage { width, height });
        }
        let expected = width as usize * height as usize;
        if data.len() != expected {
            return Err(CameraError::BufferSize { len: data.len(), width, height, expected });
        }
        Ok(Self { width, height, data })
    }

    /// Converts a 16-bit depth image in millimetres (the usual `16UC1`); 0 is
    /// no return.
    pub fn from_millimetres(width: u32, height: u32, mm: &[u16]) -> Result<Self, CameraError> {
        Self::new(width, height, mm.iter().map(|&d| f32::from(d) * 1e-3).collect())
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The raw row-major buffer.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// Valid depth at `(col, row)` in metres, `None` for no return or outside
    /// the image.
    pub fn get(&self, col: u32, row: u32) -> Option<f64> {
        if col >= self.width || row >= self.height {
            return None;
        }
        let d = self.data[row as usize * self.width as usize + col as usize];
        is_valid_depth(d).then_some(f64::from(d))
    }

    /// Checks that these intrinsics describe this image.
    pub fn check_matches(&self, k: &PinholeIntrinsics) -> Result<(), CameraError> {
        if self.width != k.width || self.height != k.height {
            return Err(CameraError::SizeMismatch {
                depth_w: self.width,
                depth_h: self.height,
                cam_w: k.width,
                cam_h: k.height,
            });
        }
        Ok(())
    }
}

/// A depth value is valid when finite and positive.
pub fn is_valid_depth(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// Returns an error when any component of the pose is NaN or infinite.
pub fn check_pose(name: &'static str, pose: &Isometry3<f64>) -> Result<(), CameraError> {
    let t = pose.translation.vector;
    let q = pose.rotation.coords;
    if !t.iter().chain(q.iter()).all(|v| v.is_finite()) {
        return Err(CameraError::NonFinitePose { name });
    }
    // Found by the navigator fuzz target: an unchecked quaternion of norm
    // 1e6 scaled every point far outside the voxel keys' range.
    let norm = q.norm();
    if (norm - 1.0).abs() > 1e-6 {
        return Err(CameraError::NotUnitRotation { name, norm });
    }
    Ok(())
}

/// The pose `t_map_camera` of an optical frame at `position` (map frame)
/// looking along heading `yaw` (radians, about map z, 0 = +x) tilted down by
/// `pitch` (radians, positive looks down), with no roll.
pub fn optical_pose(position: Point3<f64>, yaw: f64, pitch: f64) -> Isometry3<f64> {
    let forward = Vector3::new(yaw.cos() * pitch.cos(), yaw.sin() * pitch.cos(), -pitch.sin());
    let right = Vector3::new(yaw.sin(), -yaw.cos(), 0.0);
    let down = forward.cross(&right);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Isometry3::from_parts(Translation3::from(position.coords), UnitQuaternion::from_rotation_matrix(&r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_must_be_finite_and_rigid() {
        let mut p = optical_pose(Point3::new(1.0, 2.0, 0.5), 0.3, 0.3);
        assert!(check_pose("t", &p).is_ok());
        p.rotation = UnitQuaternion::new_unchecked(p.rotation.into_inner() * 1e6);
        assert!(matches!(check_pose("t", &p), Err(CameraError::NotUnitRotation { .. })));
        p.rotation = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
        assert!(matches!(check_pose("t", &p), Err(CameraError::NonFinitePose { .. })));
    }

    #[test]
    fn optical_pose_looks_where_asked() {
        let t = optical_pose(Point3::new(1.0, 2.0, 0.5), std::f64::consts::FRAC_PI_2, 0.3);
        let ahead = t * Point3::new(0.0, 0.0, 1.0);
        assert!((ahead.x - 1.0).abs() < 1e-9 && ahead.y > 2.9 && ahead.z < 0.5);
        let below = t * Point3::new(0.0, 1.0, 0.0);
        assert!(below.z < 0.5 - 0.9);
        let right = t * Point3::new(1.0, 0.0, 0.0);
        assert!((right.x - 2.0).abs() < 1e-9, "{right}");
    }

    fn cam() -> PinholeIntrinsics {
        PinholeIntrinsics::new(200.0, 210.0, 160.0, 120.0, 320, 240).unwrap()
    }

    #[test]
    fn projection_inverts_back_projection() {
        let k = cam();
        let p = k.back_project(37.25, 201.5, 2.5);
        let (u, v) = k.project(&p).unwrap();
        assert!((u - 37.25).abs() < 1e-9 && (v - 201.5).abs() < 1e-9);
    }

    #[test]
    fn points_behind_or_outside_do_not_project() {
        let k = cam();
        assert_eq!(k.project(&Point3::new(0.0, 0.0, -1.0)), None);
        assert_eq!(k.project(&Point3::new(100.0, 0.0, 1.0)), None);
    }

    #[test]
    fn bad_intrinsics_are_named() {
        let e = PinholeIntrinsics::new(0.0, 1.0, 0.0, 0.0, 10, 10).unwrap_err();
        assert!(e.to_string().contains("fx"), "{e}");
        let e = PinholeIntrinsics::new(1.0, 1.0, f64::NAN, 0.0, 10, 10).unwrap_err();
        assert!(e.to_string().contains("cx"), "{e}");
        assert!(matches!(PinholeIntrinsics::new(1.0, 1.0, 0.0, 0.0, 0, 10), Err(CameraError::EmptyImage { .. })));
    }

    #[test]
    fn invalid_depths_read_as_none() {
        let d = DepthImage::new(4, 1, vec![0.0, f32::NAN, f32::INFINITY, 1.5]).unwrap();
        assert_eq!(d.get(0, 0), None);
        assert_eq!(d.get(1, 0), None);
        assert_eq!(d.get(2, 0), None);
        assert_eq!(d.get(3, 0), Some(1.5));
        assert_eq!(d.get(4, 0), None);
    }

    #[test]
    fn depth_buffer_size_is_checked() {
        let e = DepthImage::new(4, 2, vec![1.0; 7]).unwrap_err();
        assert!(matches!(e, CameraError::BufferSize { len: 7, expected: 8, .. }));
    }

    #[test]
    fn millimetres_convert_to_metres() {
        let d = DepthImage::from_millimetres(2, 1, &[0, 1500]).unwrap();
        assert_eq!(d.get(0, 0), None);
        assert!((d.get(1, 0).unwrap() - 1.5).abs() < 1e-6);
    }

    #[test]
    fn nan_pose_is_rejected() {
        let mut p = Isometry3::identity();
        p.translation.vector.x = f64::NAN;
        assert_eq!(check_pose("t_map_camera", &p), Err(CameraError::NonFinitePose { name: "t_map_camera" }));
        assert!(check_pose("t_map_camera", &Isometry3::identity()).is_ok());
    }
}
