//! Flat faces: geometry that no pushable plant has.
//!
//! A head's verdict rests on appearance alone, and appearance is what an
//! unfamiliar flowering variety and a box painted like it share. Depth
//! gives evidence that does not: a square patch of surface wider than any
//! leaf (`patch_m`) that lies on one plane, within what the sensor's noise
//! allows, is a face of something made (a box, a crate, a shelf board, a
//! wall), never foliage, whose leaves are smaller, curved and overlap with
//! gaps between them. The floor is flat too and is left out: a level
//! plane near the floor's height.
//!
//! [`flat_cells`] finds, per feature pixel of a keyframe, whether its
//! surface lies on such a face: every feature pixel whose patch is planar,
//! and every feature pixel within that patch whose surface lies on the
//! same plane, so a face counts up to its rims. [`veto_flat`] then calls
//! those pixels artificial whatever the head said: what the map fuses from
//! them stays lethal, no refinement can free it, and no touch trains on it.
//!
//! Beyond `max_range_m` the depth noise hides the curvature of a leaf, so
//! nothing is judged there (the head decides). A plant with leaves broad
//! and flat enough to pass is kept lethal: the safe way to be wrong.

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use crate::frame::{SemanticClass, SemanticImage, one_hot};
use crate::keyframes::Keyframe;

/// How flat faces are found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlatSurfaceConfig {
    /// Whether flat faces are found and vetoed at all.
    pub enabled: bool,
    /// Edge of the square patch that must lie on one plane, metres: wider
    /// than the largest leaf, so no single leaf can hold it.
    pub patch_m: f64,
    /// Depth samples per side of the patch.
    pub samples: u32,
    /// The depth sensor's noise σ at 1 m (it grows with the square of the
    /// depth).
    pub depth_sigma_at_1m: f64,
    /// A patch is planar when the RMS distance of its samples from their
    /// best plane is at most this many σ at the patch's depth …
    pub tolerance_sigmas: f64,
    /// … or at most this, metres, whichever is larger.
    pub min_tolerance_m: f64,
    /// Farther than this (metres along the optical axis) nothing is judged.
    pub max_range_m: f64,
    /// A level plane whose centre lies below this height in the map is
    /// floor, metres.
    pub floor_height_m: f64,
    /// … level meaning its normal within this many degrees of vertical.
    pub floor_tilt_deg: f64,
    /// The probability of the artificial class a flat pixel is given.
    pub confidence: f32,
}

impl Default for FlatSurfaceConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            patch_m: 0.24,
            samples: 7,
            depth_sigma_at_1m: 0.002,
            tolerance_sigmas: 2.0,
            min_tolerance_m: 0.003,
            max_range_m: 2.0,
            floor_height_m: 0.1,
            floor_tilt_deg: 25.0,
            confidence: 0.9,
        }
    }
}

impl FlatSurfaceConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("patch_m", self.patch_m),
            ("depth_sigma_at_1m", self.depth_sigma_at_1m),
            ("tolerance_sigmas", self.tolerance_sigmas),
            ("min_tolerance_m", self.min_tolerance_m),
            ("max_range_m", self.max_range_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("flat_surfaces.{name} = {v} must be finite and > 0"));
            }
        }
        if !(self.floor_height_m.is_finite() && (0.0..90.0).contains(&self.floor_tilt_deg)) {
            return Err(format!(
                "flat_surfaces.floor_height_m = {} must be finite and floor_tilt_deg = {} in [0, 90)",
                self.floor_height_m, self.floor_tilt_deg
            ));
        }
        if !(3..=32).contains(&self.samples) {
            return Err(format!("flat_surfaces.samples = {} must be in 3..=32", self.samples));
        }
        if !(self.confidence > 0.5 && self.confidence <= 1.0) {
            return Err(format!("flat_surfaces.confidence = {} must be in (0.5, 1]", self.confidence));
        }
        Ok(())
    }
}

/// Largest half-window, as a share of the image's height: a closer patch
/// (at 87° horizontal field of view, 0.32 m for 0.24 m) is not judged,
/// which bounds the work of marking a face's rims (the window's area per
/// core). A share, not pixels, so that a camera of higher resolution
/// judges the same range.
const MAX_HALF_SHARE: f64 = 64.0 / 240.0;

/// Share of a patch's samples that must have a return.
const MIN_VALID_SHARE: f64 = 0.8;

/// Per feature pixel of `k`, the median valid depth of its block of depth
/// pixels; `None` where the block has no return.
pub fn block_depths(k: &Keyframe) -> Vec<Option<f64>> {
    let f = &k.output.features;
    let (fw, fh) = (f.width(), f.height());
    let stride = (k.depth.width() / fw).max(1);
    let mut depths = Vec::with_capacity((stride * stride) as usize);
    let mut out = Vec::with_capacity((fw * fh) as usize);
    for r in 0..fh {
        for c in 0..fw {
            depths.clear();
            for dr in 0..stride {
                for dc in 0..stride {
                    depths.extend(k.depth.get(c * stride + dc, r * stride + dr));
                }
            }
            depths.sort_by(f64::total_cmp);
            out.push(depths.get(depths.len() / 2).copied());
        }
    }
    out
}

/// The centre of feature pixel `(c, r)` in depth pixels.
pub(crate) fn block_centre(c: u32, r: u32, stride: u32) -> (f64, f64) {
    (f64::from(c * stride) + f64::from(stride) / 2.0, f64::from(r * stride) + f64::from(stride) / 2.0)
}

/// A plane through `centroid` with unit `normal`, and the RMS distance of
/// the samples it was fitted to.
struct Plane {
    centroid: Point3<f64>,
    normal: Vector3<f64>,
    rms: f64,
}

/// The least-squares plane of `points` (at least 3).
fn fit_plane(points: &[Point3<f64>]) -> Plane {
    let n = points.len() as f64;
    let centroid = Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov / n);
    let (i, smallest) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).expect("3 eigenvalues");
    Plane { centroid, normal: eig.eigenvectors.column(i).into_owned(), rms: smallest.max(0.0).sqrt() }
}

/// Per feature pixel of `k`, whether its surface lies on a flat face that
/// is not floor (see the module docs). All `false` when disabled.
pub fn flat_cells(k: &Keyframe, config: &FlatSurfaceConfig) -> Vec<bool> {
    flat_faces(k, config).0
}

/// [`flat_cells`], and per feature pixel whether its own patch is planar:
/// the face without its rims, half a patch in from its edges, away from
/// most of what rests against it (a leaf lying within the tolerance of a
/// core's plane, a few centimetres in front of a box, still counts).
pub fn flat_faces(k: &Keyframe, config: &FlatSurfaceConfig) -> (Vec<bool>, Vec<bool>) {
    let f = &k.output.features;
    let (fw, fh) = (f.width(), f.height());
    let mut flat = vec![false; (fw * fh) as usize];
    let mut cores = flat.clone();
    if !config.enabled {
        return (flat, cores);
    }
    let stride = (k.depth.width() / fw).max(1);
    let depths = block_depths(k);
    let intr = &k.intrinsics;
    let (w, h) = (f64::from(k.depth.width()), f64::from(k.depth.height()));
    let level = config.floor_tilt_deg.to_radians().cos();
    let max_half = MAX_HALF_SHARE * h;
    // Each feature pixel's surface point (camera frame) and whether it lies
    // below the floor's height, once: the rims of every core test them.
    let points: Vec<Option<(Point3<f64>, bool)>> = depths
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let (bu, bv) = block_centre(i as u32 % fw, i as u32 / fw, stride);
            d.map(|d| {
                let p = intr.back_project(bu, bv, d);
                (p, (k.t_map_camera * p).z < config.floor_height_m)
            })
        })
        .collect();
    let n = config.samples;
    let mut samples = Vec::with_capacity((n * n) as usize);
    for r in 0..fh {
        for c in 0..fw {
            let Some(z) = depths[(r * fw + c) as usize] else { continue };
            if z > config.max_range_m {
                continue;
            }
            let (u, v) = block_centre(c, r, stride);
            let half = config.patch_m / 2.0 * intr.fx.max(intr.fy) / z;
            if half > max_half || u - half < 0.0 || v - half < 0.0 || u + half >= w || v + half >= h {
                continue;
            }
            samples.clear();
            for i in 0..n {
                for j in 0..n {
                    let su = u - half + 2.0 * half * f64::from(i) / f64::from(n - 1);
                    let sv = v - half + 2.0 * half * f64::from(j) / f64::from(n - 1);
                    if let Some(d) = k.depth.get(su as u32, sv as u32) {
                        samples.push(intr.back_project(su, sv, d));
                    }
                }
            }
            // Sensors drop single returns (dark spots, grazing angles): a
            // few holes are no gap between leaves.
            if (samples.len() as f64) < MIN_VALID_SHARE * f64::from(n * n) {
                continue;
            }
            let plane = fit_plane(&samples);
            let tolerance = (config.tolerance_sigmas * config.depth_sigma_at_1m * z * z).max(config.min_tolerance_m);
            if plane.rms > tolerance {
                continue;
            }
            let up = k.t_map_camera.rotation.inverse() * Vector3::z();
            let height = (k.t_map_camera * plane.centroid).z;
            if plane.normal.dot(&up).abs() >= level && height < config.floor_height_m {
                continue;
            }
            cores[(r * fw + c) as usize] = true;
            // The face up to its rims: every feature pixel in the patch whose
            // surface lies on this plane, save the floor where a wall meets it.
            let reach = (half / f64::from(stride)).ceil() as i64;
            for rr in (i64::from(r) - reach).max(0)..=(i64::from(r) + reach).min(i64::from(fh) - 1) {
                for cc in (i64::from(c) - reach).max(0)..=(i64::from(c) + reach).min(i64::from(fw) - 1) {
                    let i = (rr * i64::from(fw) + cc) as usize;
                    let Some((p, on_floor)) = points[i] else { continue };
                    if !on_floor && (p - plane.centroid).dot(&plane.normal).abs() <= 3.0 * tolerance {
                        flat[i] = true;
                    }
                }
            }
        }
    }
    // A core below the floor's height (a wall's foot) is no face either.
    for (c, f) in cores.iter_mut().zip(&flat) {
        *c &= *f;
    }
    (flat, cores)
}

/// The map points of every depth return in the `flat` feature pixels of
/// `k` (as [`flat_cells`] gives them): where the map's voxels lie on a face.
pub fn flat_points(k: &Keyframe, flat: &[bool]) -> Vec<Point3<f64>> {
    let fw = k.output.features.width();
    let stride = (k.depth.width() / fw).max(1);
    let mut points = Vec::new();
    for (i, _) in flat.iter().enumerate().filter(|(_, f)| **f) {
        let (c, r) = (i as u32 % fw, i as u32 / fw);
        for row in r * stride..(r + 1) * stride {
            for col in c * stride..(c + 1) * stride {
                if let Some(z) = k.depth.get(col, row) {
                    points.push(k.t_map_camera * k.intrinsics.back_project_pixel(col, row, z));
                }
            }
        }
    }
    points
}

/// Calls the `flat` pixels of `semantics` artificial with `confidence`, and
/// not traversable; returns how many there were.
pub fn veto_flat(semantics: &mut SemanticImage, flat: &[bool], confidence: f32) -> usize {
    let w = semantics.width();
    let mut vetoed = 0;
    for (i, _) in flat.iter().enumerate().filter(|(_, f)| **f) {
        let (col, row) = ((i as u32) % w, (i as u32) / w);
        if row < semantics.height() {
            semantics.set(col, row, one_hot(SemanticClass::ArtificialObject, confidence), 0.0);
            vetoed += 1;
        }
    }
    vetoed
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, UnitQuaternion};

    use super::*;
    use crate::camera::{DepthImage, PinholeIntrinsics};
    use crate::scene_model::{FeatureMap, SceneOutput};

    const W: u32 = 320;
    const H: u32 = 240;

    /// A keyframe whose depth is `depth(u, v)`, camera looking along the
    /// map's +x axis from 0.5 m up (optical z forward, x right, y down).
    fn keyframe(depth: impl Fn(f64, f64, &PinholeIntrinsics) -> f32) -> Keyframe {
        let intrinsics = PinholeIntrinsics::from_fov(87f64.to_radians(), W, H).unwrap();
        let data = (0..H)
            .flat_map(|v| (0..W).map(move |u| (u, v)))
            .map(|(u, v)| depth(f64::from(u) + 0.5, f64::from(v) + 0.5, &intrinsics));
        let depth = DepthImage::new(W, H, data.collect()).unwrap();
        let rotation = UnitQuaternion::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
        let features = FeatureMap::new(W / 4, H / 4, 2, vec![1.0; (W / 4 * H / 4 * 2) as usize]).unwrap();
        Keyframe {
            output: SceneOutput { features, traversability: vec![0.5; (W / 4 * H / 4) as usize] },
            depth,
            intrinsics,
            t_map_camera: Isometry3::from_parts(Vector3::new(0.0, 0.0, 0.5).into(), rotation),
            stamp: 0.0,
            people: None,
        }
    }

    /// Deterministic noise of σ ≈ `sigma` (a sum of three uniform values).
    fn noise(u: f64, v: f64, sigma: f64) -> f64 {
        let hash = |s: f64| ((u * 12.9898 + v * 78.233 + s).sin() * 43758.5453).rem_euclid(1.0);
        (hash(0.0) + hash(1.0) + hash(2.0) - 1.5) * 2.0 * sigma
    }

    #[test]
    fn a_wall_is_flat_and_a_leaf_is_not() {
        let config = FlatSurfaceConfig::default();
        let wall = keyframe(|u, v, _| (1.2 + noise(u, v, 0.002 * 1.44)) as f32);
        let centre = ((H / 8) * (W / 4) + W / 8) as usize;
        let flat = flat_cells(&wall, &config);
        assert!(flat[centre], "a face-on wall at 1.2 m");
        assert!(flat.iter().filter(|f| **f).count() > flat.len() / 2);
        let (faces, cores) = flat_faces(&wall, &config);
        assert!(cores[centre], "the centre is a core");
        assert!(cores.iter().zip(&faces).all(|(c, f)| !c || *f), "cores lie on faces");
        assert!(cores.iter().filter(|c| **c).count() < faces.iter().filter(|f| **f).count(), "rims are no cores");
        // A ball of radius 0.13 m (the largest leaf) at 1 m, face-on, before
        // a wall at 3 m.
        let leaf = keyframe(|u, v, k| {
            let ray = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
            let (c, r) = (Vector3::new(0.0, 0.0, 1.13), 0.13);
            let b = ray.dot(&c);
            let disc = b * b - ray.norm_squared() * (c.norm_squared() - r * r);
            let t = if disc >= 0.0 { (b - disc.sqrt()) / ray.norm_squared() } else { 3.0 };
            (t + noise(u, v, 0.002 * t * t)) as f32
        });
        assert!(!flat_cells(&leaf, &config)[centre], "a leaf");
        assert!(flat_cells(&wall, &FlatSurfaceConfig { enabled: false, ..config }).iter().all(|f| !f));
        assert!(
            flat_cells(&wall, &FlatSurfaceConfig { max_range_m: 1.0, ..config }).iter().all(|f| !f),
            "beyond max_range_m nothing is judged"
        );
    }

    #[test]
    fn the_floor_is_not_a_face_but_a_box_top_is() {
        let config = FlatSurfaceConfig::default();
        // The camera 0.5 m up looks along +x; a level plane at height `top`
        // meets the ray of image row v at depth (0.5 − top)·fy/(v − cy).
        let plane_at = |top: f64| {
            keyframe(move |u, v, k| {
                let dy = (v - k.cy) / k.fy;
                let z = if dy > 0.05 { (0.5 - top) / dy } else { 9.0 };
                (z + noise(u, v, 0.002 * z * z)) as f32
            })
        };
        let lower = |flat: &[bool]| flat[(W / 4 * H / 4 * 7 / 8) as usize..].iter().filter(|f| **f).count();
        assert_eq!(lower(&flat_cells(&plane_at(0.0), &config)), 0, "the floor");
        assert!(lower(&flat_cells(&plane_at(0.3), &config)) > 0, "a level face 0.3 m up");
    }

    #[test]
    fn vetoed_pixels_are_artificial_and_not_traversable() {
        let mut s = SemanticImage::uniform(2, 1, SemanticClass::Plant, 0.9, 0.9).unwrap();
        assert_eq!(veto_flat(&mut s, &[false, true], 0.9), 1);
        assert_eq!(SemanticClass::most_probable(s.class_probs(0, 0)), SemanticClass::Plant);
        assert_eq!(SemanticClass::most_probable(s.class_probs(1, 0)), SemanticClass::ArtificialObject);
        assert_eq!(s.traversability(1, 0), 0.0);
    }

    #[test]
    fn bad_configs_are_errors() {
        let ok = FlatSurfaceConfig::default();
        assert!(ok.validate().is_ok());
        for (bad, what) in [
            (FlatSurfaceConfig { patch_m: 0.0, ..ok }, "patch_m"),
            (FlatSurfaceConfig { samples: 2, ..ok }, "samples"),
            (FlatSurfaceConfig { confidence: 0.4, ..ok }, "confidence"),
            (FlatSurfaceConfig { floor_tilt_deg: f64::NAN, ..ok }, "floor_tilt_deg"),
        ] {
            assert!(bad.validate().unwrap_err().contains(what), "{what}");
        }
    }
}
