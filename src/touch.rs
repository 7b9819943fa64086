//! Touch: a hand keypoint and registered depth become a 3D point, and the
//! voxels around it are marked *interacted*; then, per frame, the pixels
//! whose depth lands in interacted voxels form the interaction mask.
//!
//! The keypoint comes from a pose detector outside this library (pixel,
//! confidence). Depth at a fingertip is noisy and often missing, so the 3D
//! point is the median of the valid depth in a small window around it.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use crate::camera::{DepthImage, PinholeIntrinsics};
use crate::voxel_map::{VoxelKey, VoxelMap, VoxelMapError};

/// How touches are lifted and marked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TouchConfig {
    /// Voxels within this distance of the hand are interacted, metres.
    pub radius: f64,
    /// Half-width of the depth window around the keypoint, pixels.
    pub window: u32,
    /// Keypoints below this confidence are ignored.
    pub min_confidence: f32,
    /// How far behind its visible surface the hand reaches, metres: depth
    /// at the keypoint is the hand's own surface, and what it touches lies
    /// behind it ([`HandReach`] is that segment).
    pub hand_depth: f64,
    /// How far in front of the surface a view from before the hand came
    /// saw there a return must lie to count as the hand or arm
    /// ([`without_foreground`]), metres: the default is three times the
    /// depth noise at 2 m, well under a hand's thickness.
    pub foreground_margin: f64,
    /// Pixels around the hand and arm that leave the training mask too:
    /// colour is registered to depth only to a few pixels, so the hand's
    /// colour lands on depth pixels of the leaf beside it. Set it to the
    /// camera's registration error (the simulator's is 2 px; 3 is a
    /// bound for the usual RGB-D cameras).
    pub foreground_dilate_px: u32,
}

impl Default for TouchConfig {
    fn default() -> Self {
        Self {
            radius: 0.05,
            window: 3,
            min_confidence: 0.5,
            hand_depth: 0.09,
            foreground_margin: 0.02,
            foreground_dilate_px: 3,
        }
    }
}

impl TouchConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(format!("touch radius {} must be > 0", self.radius));
        }
        if !(self.hand_depth.is_finite() && (0.0..=0.5).contains(&self.hand_depth)) {
            return Err(format!("touch hand_depth {} must lie in [0, 0.5] m", self.hand_depth));
        }
        if !(self.foreground_margin.is_finite() && (0.0..=0.5).contains(&self.foreground_margin)) {
            return Err(format!("touch foreground_margin {} must lie in [0, 0.5] m", self.foreground_margin));
        }
        if self.foreground_dilate_px > 50 {
            return Err(format!("touch foreground_dilate_px {} must be at most 50", self.foreground_dilate_px));
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(format!("min_confidence {} must lie in [0, 1]", self.min_confidence));
        }
        Ok(())
    }
}

/// A detected hand: pixel coordinates in the colour (= depth) image and the
/// detector's confidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandKeypoint {
    /// Column, pixels (may be fractional).
    pub u: f64,
    /// Row, pixels.
    pub v: f64,
    /// Detector confidence in [0, 1].
    pub confidence: f32,
}

/// The hand in the map frame: the median valid depth in a window around the
/// keypoint, back-projected through the keypoint. `None` when the keypoint
/// is outside the image, not confident, or has no valid depth nearby.
pub fn lift_keypoint(
    hand: &HandKeypoint,
    depth: &DepthImage,
    k: &PinholeIntrinsics,
    t_map_camera: &Isometry3<f64>,
    config: &TouchConfig,
) -> Option<Point3<f64>> {
    lift_at_quantile(hand, depth, k, t_map_camera, config, 0.5)
}

/// [`lift_keypoint`] at the `q` quantile of the window's valid depths.
fn lift_at_quantile(
    hand: &HandKeypoint,
    depth: &DepthImage,
    k: &PinholeIntrinsics,
    t_map_camera: &Isometry3<f64>,
    config: &TouchConfig,
    q: f64,
) -> Option<Point3<f64>> {
    if !(hand.confidence >= config.min_confidence && hand.u.is_finite() && hand.v.is_finite()) {
        return None;
    }
    let (w, h) = (i64::from(depth.width()), i64::from(depth.height()));
    let (c, r) = (hand.u.floor() as i64, hand.v.floor() as i64);
    if c < 0 || r < 0 || c >= w || r >= h {
        return None;
    }
    let win = i64::from(config.window);
    let mut values: Vec<f64> = Vec::new();
    for row in (r - win).max(0)..=(r + win).min(h - 1) {
        for col in (c - win).max(0)..=(c + win).min(w - 1) {
            if let Some(z) = depth.get(col as u32, row as u32) {
                values.push(z);
            }
        }
    }
    if values.is_empty() {
        return None;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    let z = values[((values.len() - 1) as f64 * q).round() as usize];
    Some(t_map_camera * k.back_project(hand.u, hand.v, z))
}

/// A touch lifted into the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Touch {
    /// The hand, map frame.
    pub point: Point3<f64>,
    /// The voxels marked interacted (empty when none was observed there).
    pub keys: Vec<VoxelKey>,
}

/// Marks the voxels within `config.radius` of the lifted hand as
/// interacted; `None` when the hand cannot be lifted.
pub fn mark_touch(
    map: &mut VoxelMap,
    hand: &HandKeypoint,
    depth: &DepthImage,
    k: &PinholeIntrinsics,
    t_map_camera: &Isometry3<f64>,
    config: &TouchConfig,
) -> Result<Option<Touch>, VoxelMapError> {
    let Some(point) = lift_keypoint(hand, depth, k, t_map_camera, config) else { return Ok(None) };
    let keys = map.mark_interacted(&point, config.radius)?;
    Ok(Some(Touch { point, keys }))
}

/// The hand in the map: its visible surface (the lifted keypoint) and the
/// segment `config.hand_depth` behind it along the camera ray, where what
/// it touches lies (depth at a keypoint is the hand's own surface).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandReach {
    /// The lifted keypoint, map frame.
    pub point: Point3<f64>,
    /// The far end of the hand, map frame.
    pub back: Point3<f64>,
}

impl HandReach {
    /// Lifts the keypoint (see [`lift_keypoint`]); `None` when it cannot be.
    pub fn lift(
        hand: &HandKeypoint,
        depth: &DepthImage,
        k: &PinholeIntrinsics,
        t_map_camera: &Isometry3<f64>,
        config: &TouchConfig,
    ) -> Option<Self> {
        // The near quartile: a small hand covers little of the window, and
        // the median may fall on what lies behind the touched plant.
        let point = lift_at_quantile(hand, depth, k, t_map_camera, config, 0.25)?;
        let camera = Point3::from(t_map_camera.translation.vector);
        let back = point + (point - camera).try_normalize(1e-9).unwrap_or_default() * config.hand_depth;
        Some(Self { point, back })
    }

    /// The map's voxels whose centre lies within `radius` of the hand.
    pub fn voxels(&self, map: &VoxelMap, radius: f64) -> Result<Vec<VoxelKey>, VoxelMapError> {
        let mid = nalgebra::center(&self.point, &self.back);
        let half = (self.back - self.point).norm() / 2.0;
        let mut keys = map.keys_in_sphere(&mid, radius + half)?;
        keys.retain(|&key| segment_distance(&map.centre_of(key), &self.point, &self.back) <= radius);
        Ok(keys)
    }
}

fn segment_distance(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let t = if ab.norm_squared() > 0.0 { ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
    (p - (a + ab * t)).norm()
}

/// Per depth pixel: does its 3D point fall into one of `keys`?
pub fn mask_of_voxels(
    map: &VoxelMap,
    keys: &std::collections::HashSet<VoxelKey>,
    depth: &DepthImage,
    k: &PinholeIntrinsics,
    t_map_camera: &Isometry3<f64>,
) -> Vec<bool> {
    if keys.is_empty() {
        return vec![false; (depth.width() * depth.height()) as usize];
    }
    mask_where(map, depth, k, t_map_camera, |key| keys.contains(&key))
}

/// Per depth pixel: does `inside` hold for the key of its 3D point?
fn mask_where(
    map: &VoxelMap,
    depth: &DepthImage,
    k: &PinholeIntrinsics,
    t_map_camera: &Isometry3<f64>,
    inside: impl Fn(VoxelKey) -> bool,
) -> Vec<bool> {
    let mut mask = vec![false; (depth.width() * depth.height()) as usize];
    for row in 0..depth.height() {
        for col in 0..depth.width() {
            let Some(z) = depth.get(col, row) else { continue };
            let p = t_map_camera * k.back_project_pixel(col, row, z);
            if let Ok(key) = map.key_of(&p) {
                mask[(row * depth.width() + col) as usize] = inside(key);
            }
        }
    }
    mask
}

/// Per depth pixel: does its 3D point fall into an interacted voxel?
pub fn interaction_mask(
    map: &VoxelMap,
    depth: &DepthImage,
    k: &PinholeIntrinsics,
    t_map_camera: &Isometry3<f64>,
) -> Vec<bool> {
    if map.iter().all(|(_, v)| !v.interacted()) {
        return vec![false; (depth.width() * depth.height()) as usize];
    }
    mask_where(map, depth, k, t_map_camera, |key| map.get(key).is_some_and(|v| v.interacted()))
}

/// A view from before the hand came: what it saw at each pixel.
#[derive(Debug, Clone, Copy)]
pub struct EarlierView<'a> {
    /// Its depth.
    pub depth: &'a DepthImage,
    /// Its intrinsics.
    pub intrinsics: &'a PinholeIntrinsics,
    /// Its camera pose.
    pub t_map_camera: &'a Isometry3<f64>,
}

impl EarlierView<'_> {
    /// Whether the map point `p` lies more than `margin` in front of the
    /// surface this view saw along the same ray: the view saw through
    /// where `p` is now, so what returned from `p` came since.
    fn saw_through(&self, p: &Point3<f64>, margin: f64) -> bool {
        let p_c = self.t_map_camera.inverse() * p;
        let Some((u, v)) = self.intrinsics.project(&p_c) else { return false };
        self.depth.get(u as u32, v as u32).is_some_and(|z| p_c.z < z - margin)
    }
}

/// `mask` (per pixel of `depth`) without what came in front of the
/// surfaces `earlier` views saw: a return more than
/// `config.foreground_margin` in front of what some earlier view saw along
/// its ray is new (the toucher's hand and arm), and so are the pixels
/// within `config.foreground_dilate_px` of one. Only pixels near the mask
/// are tested. The touched voxels hold the plant's surface and the hand
/// on it; this keeps the plant. Views may come from other poses.
pub fn without_foreground(
    mask: &[bool],
    depth: &DepthImage,
    k: &PinholeIntrinsics,
    t_map_camera: &Isometry3<f64>,
    earlier: &[EarlierView<'_>],
    config: &TouchConfig,
) -> Vec<bool> {
    let (w, h) = (depth.width(), depth.height());
    if earlier.is_empty() || mask.len() != (w * h) as usize {
        return mask.to_vec();
    }
    // Per pixel: not tested yet, or whether it is new.
    let mut new: Vec<Option<bool>> = vec![None; mask.len()];
    let mut is_new = |col: u32, row: u32| -> bool {
        let i = (row * w + col) as usize;
        *new[i].get_or_insert_with(|| {
            depth.get(col, row).is_some_and(|z| {
                let p = t_map_camera * k.back_project_pixel(col, row, z);
                earlier.iter().any(|e| e.saw_through(&p, config.foreground_margin))
            })
        })
    };
    let r = config.foreground_dilate_px;
    let mut out = mask.to_vec();
    for row in 0..h {
        for col in 0..w {
            let i = (row * w + col) as usize;
            if !mask[i] {
                continue;
            }
            let mut near = (row.saturating_sub(r)..=(row + r).min(h - 1))
                .flat_map(|y| (col.saturating_sub(r)..=(col + r).min(w - 1)).map(move |x| (x, y)));
            out[i] = !near.any(|(x, y)| is_new(x, y));
        }
    }
    out
}

/// The share of each `stride × stride` block that `mask` covers: the mask
/// brought to feature resolution by area.
pub fn coverage(mask: &[bool], width: u32, height: u32, stride: u32) -> Vec<f32> {
    let (fw, fh) = (width / stride, height / stride);
    let mut out = vec![0.0f32; (fw * fh) as usize];
    let area = (stride * stride) as f32;
    for row in 0..fh * stride {
        for col in 0..fw * stride {
            if mask[(row * width + col) as usize] {
                out[((row / stride) * fw + col / stride) as usize] += 1.0 / area;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::optical_pose;

    fn flat(z: f32) -> (DepthImage, PinholeIntrinsics, Isometry3<f64>) {
        let k = PinholeIntrinsics::new(100.0, 100.0, 32.0, 24.0, 64, 48).unwrap();
        (DepthImage::new(64, 48, vec![z; 64 * 48]).unwrap(), k, optical_pose(Point3::new(0.0, 0.0, 1.0), 0.0, 0.0))
    }

    #[test]
    fn the_hand_lifts_to_the_median_depth_in_its_window() {
        let (mut d, k, t) = flat(2.0);
        // Holes and a flying pixel next to the keypoint do not move the median.
        let mut data = d.data().to_vec();
        data[24 * 64 + 32] = 0.0;
        data[24 * 64 + 33] = 9.0;
        d = DepthImage::new(64, 48, data).unwrap();
        let hand = HandKeypoint { u: 32.0, v: 24.0, confidence: 0.9 };
        let p = lift_keypoint(&hand, &d, &k, &t, &TouchConfig::default()).unwrap();
        // Camera at z = 1 m looking along +x: 2 m ahead on the optical axis.
        assert!((p - Point3::new(2.0, 0.0, 1.0)).norm() < 0.02, "{p}");
    }

    #[test]
    fn no_point_without_depth_confidence_or_image() {
        let (d, k, t) = flat(0.0);
        let c = TouchConfig::default();
        assert!(lift_keypoint(&HandKeypoint { u: 10.0, v: 10.0, confidence: 0.9 }, &d, &k, &t, &c).is_none());
        let (d, k, t) = flat(2.0);
        assert!(lift_keypoint(&HandKeypoint { u: 10.0, v: 10.0, confidence: 0.1 }, &d, &k, &t, &c).is_none());
        assert!(lift_keypoint(&HandKeypoint { u: -1.0, v: 10.0, confidence: 0.9 }, &d, &k, &t, &c).is_none());
        assert!(lift_keypoint(&HandKeypoint { u: f64::NAN, v: 1.0, confidence: 0.9 }, &d, &k, &t, &c).is_none());
    }

    /// A leaf (a wall of depth 1 m) and, in the touch frame, a hand 5 cm
    /// in front of it over columns 30..35, rows 20..25; the mask covers
    /// columns 20..45, rows 15..35.
    fn hand_on_leaf(hand_z: f32) -> (DepthImage, Vec<bool>) {
        let mut data = vec![1.0f32; 64 * 48];
        let mut mask = vec![false; 64 * 48];
        for row in 0..48 {
            for col in 0..64 {
                let i = row * 64 + col;
                if (30..35).contains(&col) && (20..25).contains(&row) {
                    data[i] = hand_z;
                }
                mask[i] = (20..45).contains(&col) && (15..35).contains(&row);
            }
        }
        (DepthImage::new(64, 48, data).unwrap(), mask)
    }

    #[test]
    fn the_hand_and_a_ring_of_registration_leave_the_mask_and_the_leaf_stays() {
        let (before, k, t) = flat(1.0);
        let (touch, mask) = hand_on_leaf(0.95);
        let c = TouchConfig::default();
        let earlier = [EarlierView { depth: &before, intrinsics: &k, t_map_camera: &t }];
        let out = without_foreground(&mask, &touch, &k, &t, &earlier, &c);
        for row in 0..48u32 {
            for col in 0..64u32 {
                let i = (row * 64 + col) as usize;
                // The hand's pixels and 3 px around them.
                let near_hand = (27..38).contains(&col) && (17..28).contains(&row);
                assert_eq!(out[i], mask[i] && !near_hand, "pixel ({col}, {row})");
            }
        }
        assert_eq!(out.iter().filter(|m| **m).count(), 25 * 20 - 11 * 11);

        // Seen from 20 cm to the side before, the same.
        let beside = t * Isometry3::translation(0.2, 0.0, 0.0);
        let earlier = [EarlierView { depth: &before, intrinsics: &k, t_map_camera: &beside }];
        assert_eq!(without_foreground(&mask, &touch, &k, &t, &earlier, &c), out);

        // Without dilation only the hand goes.
        let tight = TouchConfig { foreground_dilate_px: 0, ..c };
        let earlier = [EarlierView { depth: &before, intrinsics: &k, t_map_camera: &t }];
        let n = without_foreground(&mask, &touch, &k, &t, &earlier, &tight).iter().filter(|m| **m).count();
        assert_eq!(n, 25 * 20 - 5 * 5);
    }

    #[test]
    fn without_evidence_of_a_newcomer_the_mask_is_kept() {
        let (before, k, t) = flat(1.0);
        let c = TouchConfig::default();
        let earlier = [EarlierView { depth: &before, intrinsics: &k, t_map_camera: &t }];
        // 1 cm in front: depth noise on the leaf, within the margin.
        let (touch, mask) = hand_on_leaf(0.99);
        assert_eq!(without_foreground(&mask, &touch, &k, &t, &earlier, &c), mask);
        // No view from before, or one without depth there: nothing to compare with.
        let (touch, mask) = hand_on_leaf(0.95);
        assert_eq!(without_foreground(&mask, &touch, &k, &t, &[], &c), mask);
        let (blind, _, _) = flat(0.0);
        let earlier = [EarlierView { depth: &blind, intrinsics: &k, t_map_camera: &t }];
        assert_eq!(without_foreground(&mask, &touch, &k, &t, &earlier, &c), mask);
        // A bad margin is named.
        let e = TouchConfig { foreground_margin: f64::NAN, ..c }.validate().unwrap_err();
        assert!(e.contains("foreground_margin"), "{e}");
    }

    #[test]
    fn coverage_is_the_area_share_per_block() {
        // 4x2 mask, stride 2: blocks (0..2) and (2..4).
        let mask = [true, true, false, false, true, false, false, true];
        assert_eq!(coverage(&mask, 4, 2, 2), vec![0.75, 0.25]);
    }
}
