//! Free-space clearing: which existing voxels the rays of one frame pass
//! through before their end points.
//!
//! A miss can only change a voxel that already exists (a missing voxel
//! cannot be made "more free"), and a voxel hit in the same frame is never
//! missed by it (occupied wins, as in OctoMap, so grazing rays do not eat
//! the floor). A ray clears a voxel only when it passes through the voxel's
//! core, the central cube of `clearing_core` times its edge: a ray that
//! cuts a corner of a voxel mostly saw the free space beside the surface,
//! and rays passing beside a thin obstacle (an arm, a pipe) through the
//! corners of its voxels would otherwise erase it (OctoMap's erosion of
//! thin structure). Two methods give the same set, up to rays that only
//! touch a core's face:
//!
//! - [`ClearingMethod::RayWalk`] walks every ray with 3D DDA. It walks over
//!   blocks of 8³ voxels first and voxel by voxel only inside blocks that
//!   hold an existing voxel, setting bits in a dense frame-local bitset that
//!   the existing voxels are then looked up in. Cost ∝ rays × length.
//! - [`ClearingMethod::Projective`] turns the question round: for each
//!   existing voxel not hit in this frame, project its core into the image;
//!   it is missed when the segment from the camera to the end of any pixel's
//!   ray inside that footprint crosses the core (slab test). Cost ∝ existing
//!   voxels in view, which is why it is the default.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use super::VoxelKey;
use super::blocks::{BLOCK, block_of};
use super::raycast::for_each_voxel_on_segment_in_blocks;
use crate::camera::PinholeIntrinsics;

/// How a frame finds the voxels its rays clear (both give the same result).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClearingMethod {
    /// Per existing voxel, test the rays through its image footprint.
    #[default]
    Projective,
    /// Per ray, walk the voxels it crosses (3D DDA, two-level).
    RayWalk,
}

/// One frame's rays: per pixel, where the ray ends along its direction.
pub(super) struct FrameRays<'a> {
    /// Camera intrinsics: pixel `(col, row)` looks along `R · ((col + ½ − cx)/fx, (row + ½ − cy)/fy, 1)`.
    pub intrinsics: &'a PinholeIntrinsics,
    /// Camera pose.
    pub t_map_camera: &'a Isometry3<f64>,
    /// Per pixel (row-major), the ray's end as depth along the optical axis; NaN for no ray.
    pub t_end: &'a [f32],
    /// Per ray, its end in voxel units and whether the end voxel is cleared too
    /// (only truncated rays: a return's own voxel is a hit).
    pub ends: &'a [([f64; 3], bool)],
    /// Voxel size, metres.
    pub voxel_size: f64,
    /// Edge of the core a ray must cross, as a fraction of the voxel's edge.
    pub core: f64,
}

/// The corners of `key`'s core, with voxels of edge `edge`.
fn core_box(key: VoxelKey, edge: f64, core: f64) -> (Point3<f64>, Point3<f64>) {
    let inset = edge * (1.0 - core) / 2.0;
    let lo = Point3::new(f64::from(key.x), f64::from(key.y), f64::from(key.z)) * edge;
    (lo + nalgebra::Vector3::repeat(inset), lo + nalgebra::Vector3::repeat(edge - inset))
}

/// A dense bitset over the key box `lo ..= lo + dims − 1`.
pub(super) struct BoxBits<'a> {
    lo: [i32; 3],
    dims: [usize; 3],
    bits: &'a mut Vec<u64>,
}

impl<'a> BoxBits<'a> {
    /// A cleared bitset over `lo ..= hi`, reusing `bits`.
    fn new(lo: VoxelKey, hi: VoxelKey, bits: &'a mut Vec<u64>) -> Self {
        let dims = [(hi.x - lo.x + 1) as usize, (hi.y - lo.y + 1) as usize, (hi.z - lo.z + 1) as usize];
        bits.clear();
        bits.resize(dims.iter().product::<usize>().div_ceil(64), 0);
        Self { lo: [lo.x, lo.y, lo.z], dims, bits }
    }

    fn index(&self, k: VoxelKey) -> Option<usize> {
        let d = [k.x - self.lo[0], k.y - self.lo[1], k.z - self.lo[2]];
        if d.iter().zip(&self.dims).any(|(&v, &n)| v < 0 || v as usize >= n) {
            return None;
        }
        Some((d[0] as usize * self.dims[1] + d[1] as usize) * self.dims[2] + d[2] as usize)
    }

    fn set(&mut self, k: VoxelKey) {
        if let Some(i) = self.index(k) {
            self.bits[i >> 6] |= 1 << (i & 63);
        }
    }

    fn get(&self, k: VoxelKey) -> bool {
        self.index(k).is_some_and(|i| self.bits[i >> 6] & (1 << (i & 63)) != 0)
    }
}

/// Ray walk: the candidates (existing voxels inside `lo ..= hi`, the box
/// the rays span, not hit this frame) whose core some ray passes through.
pub(super) fn missed_by_walk(
    rays: &FrameRays<'_>,
    (lo, hi): (VoxelKey, VoxelKey),
    candidates: &[VoxelKey],
    (bits, block_bits): (&mut Vec<u64>, &mut Vec<u64>),
    missed: &mut Vec<VoxelKey>,
) {
    let mut blocks = BoxBits::new(block_of(lo), block_of(hi), block_bits);
    for &k in candidates {
        blocks.set(block_of(k));
    }
    let mut free = BoxBits::new(lo, hi, bits);
    let o = Point3::from(rays.t_map_camera.translation.vector / rays.voxel_size);
    for &(e, include_end) in rays.ends {
        // In voxel units the segment runs over t in [0, 1).
        let inv = [1.0 / (e[0] - o.x), 1.0 / (e[1] - o.y), 1.0 / (e[2] - o.z)];
        let through_core = |k: VoxelKey| {
            let (mins, maxs) = core_box(k, 1.0, rays.core);
            segment_crosses_box(&o, &inv, 1.0, &mins, &maxs)
        };
        for_each_voxel_on_segment_in_blocks(
            [o.x, o.y, o.z],
            e,
            include_end,
            BLOCK,
            |b| blocks.get(b),
            |k| {
                if through_core(k) {
                    free.set(k)
                }
            },
        );
    }
    missed.extend(candidates.iter().copied().filter(|&k| free.get(k)));
}

/// A box's 12 edges as pairs of corner indices (bit 0: x, bit 1: y, bit 2: z).
const BOX_EDGES: [(usize, usize); 12] =
    [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)];

/// Edge of the tiles over which the deepest ray end is kept, pixels.
const TILE: i64 = 8;

/// Where a box lands in the image: the pixel rectangle that the part of
/// the box in front of the near plane spans (all pixels when the box
/// reaches the camera itself) and the nearest depth of that part; `None`
/// when no pixel centre sees it.
struct Footprint {
    cols: (i64, i64),
    rows: (i64, i64),
    z_min: f64,
}

/// The view of one frame's rays for the projective test.
struct Projector<'a> {
    rays: &'a FrameRays<'a>,
    t_camera_map: Isometry3<f64>,
    /// Per 8 × 8 tile, the deepest ray end (−∞ for none).
    tile_max: &'a [f32],
    tiles_wide: i64,
    /// Depth of the near plane the boxes are clipped at, metres.
    near: f64,
    /// The farthest from the camera a ray is at depth `near`, metres.
    reach: f64,
}

impl Projector<'_> {
    fn footprint(&self, mins: &Point3<f64>, maxs: &Point3<f64>) -> Option<Footprint> {
        let k = self.rays.intrinsics;
        let (w, h) = (k.width as i64, k.height as i64);
        let corners: [Point3<f64>; 8] = std::array::from_fn(|c| {
            self.t_camera_map
                * Point3::new(
                    if c & 1 == 0 { mins.x } else { maxs.x },
                    if c & 2 == 0 { mins.y } else { maxs.y },
                    if c & 4 == 0 { mins.z } else { maxs.z },
                )
        });
        let near = self.near;
        // The projection of a convex box is the hull of its corners; a box
        // that reaches behind the near plane is clipped there first (its
        // corners in front, and where its 12 edges cross the plane). A ray
        // crosses the part behind the near plane only within 2 · near of
        // `reach` of the camera: such a box is tested against every pixel.
        let (mut u0, mut v0, mut u1, mut v1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        let mut add = |p: &Point3<f64>| {
            let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        };
        let z_min = corners.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        if z_min < near {
            let origin = Point3::from(self.rays.t_map_camera.translation.vector);
            let nearest = Point3::new(
                origin.x.clamp(mins.x, maxs.x),
                origin.y.clamp(mins.y, maxs.y),
                origin.z.clamp(mins.z, maxs.z),
            );
            if (nearest - origin).norm() <= self.reach {
                return Some(Footprint { cols: (0, w - 1), rows: (0, h - 1), z_min });
            }
            for (a, b) in BOX_EDGES {
                let (p, q) = (corners[a], corners[b]);
                if (p.z - near) * (q.z - near) < 0.0 {
                    add(&(p + (q - p) * ((near - p.z) / (q.z - p.z))));
                }
            }
        }
        corners.iter().filter(|p| p.z >= near).for_each(&mut add);
        if u0 > u1 {
            return None;
        }
        // Pixel centres at col + ½ inside [u0, u1].
        let (c0, r0, c1, r1) = (
            (u0 - 0.5).ceil().max(0.0) as i64,
            (v0 - 0.5).ceil().max(0.0) as i64,
            ((u1 - 0.5).floor().min(w as f64)) as i64,
            ((v1 - 0.5).floor().min(h as f64)) as i64,
        );
        let (c1, r1) = (c1.min(w - 1), r1.min(h - 1));
        (c0 <= c1 && r0 <= r1).then_some(Footprint { cols: (c0, c1), rows: (r0, r1), z_min: z_min.max(near) })
    }

    /// Whether every ray in the footprint ends before the box begins: a
    /// ray's parameter is its camera-frame depth, so a ray that ends at
    /// depth `t_end` cannot reach a box whose nearest corner lies deeper.
    fn occluded(&self, f: &Footprint) -> bool {
        let deepest = (f.rows.0 / TILE..=f.rows.1 / TILE)
            .flat_map(|tr| (f.cols.0 / TILE..=f.cols.1 / TILE).map(move |tc| (tr, tc)))
            .map(|(tr, tc)| self.tile_max[(tr * self.tiles_wide + tc) as usize])
            .fold(f32::NEG_INFINITY, f32::max);
        f64::from(deepest) <= f.z_min
    }
}

/// Projective: the candidates whose core the segment of some pixel's ray crosses.
///
/// Candidates come block by block (8³ voxels); a block that no pixel sees,
/// or that every ray in its footprint ends before, is passed over whole,
/// which is what keeps rows behind rows cheap. Then, per voxel, the
/// deepest ray end per 8 × 8 tile rejects most occluded voxels before any
/// pixel is looked at.
pub(super) fn missed_by_projection(
    rays: &FrameRays<'_>,
    candidates: &[VoxelKey],
    tile_max: &mut Vec<f32>,
    missed: &mut Vec<VoxelKey>,
) {
    let k = rays.intrinsics;
    let (tw, th) = ((k.width as i64 + TILE - 1) / TILE, (k.height as i64 + TILE - 1) / TILE);
    tile_max.clear();
    tile_max.resize((tw * th) as usize, f32::NEG_INFINITY);
    for (i, &t) in rays.t_end.iter().enumerate() {
        if t.is_finite() {
            let (col, row) = (i as i64 % k.width as i64, i as i64 / k.width as i64);
            let tile = &mut tile_max[((row / TILE) * tw + col / TILE) as usize];
            *tile = tile.max(t);
        }
    }
    let near = rays.voxel_size;
    // A ray's length over its depth is largest through an image corner.
    let slope = |a: f64, c: f64, f: f64| ((0.0 - c) / f).abs().max((a - c) / f);
    let corner_ray =
        (1.0 + slope(f64::from(k.width), k.cx, k.fx).powi(2) + slope(f64::from(k.height), k.cy, k.fy).powi(2)).sqrt();
    let reach = near * corner_ray * (1.0 + 1e-9);
    let view = Projector { rays, t_camera_map: rays.t_map_camera.inverse(), tile_max, tiles_wide: tw, near, reach };
    let r = rays.t_map_camera.rotation.to_rotation_matrix().into_inner();
    let o = Point3::from(rays.t_map_camera.translation.vector);
    // Each pixel's ray direction (map frame) inverted once per frame: a
    // footprint's pixels are tested many times over, and three divisions
    // a test were most of its cost.
    let inverse_dirs: Vec<[f64; 3]> = (0..k.height as usize * k.width as usize)
        .map(|i| {
            let (col, row) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
            let d = r * nalgebra::Vector3::new((col + 0.5 - k.cx) / k.fx, (row + 0.5 - k.cy) / k.fy, 1.0);
            [1.0 / d.x, 1.0 / d.y, 1.0 / d.z]
        })
        .collect();
    let s = rays.voxel_size;
    let w = k.width as i64;
    let corner =
        |k: VoxelKey, edge: f64| Point3::new(f64::from(k.x) * edge, f64::from(k.y) * edge, f64::from(k.z) * edge);
    for run in candidates.chunk_by(|a, b| block_of(*a) == block_of(*b)) {
        let block = corner(block_of(run[0]), s * f64::from(BLOCK));
        let block_max = block + nalgebra::Vector3::repeat(s * f64::from(BLOCK));
        if view.footprint(&block, &block_max).is_none_or(|f| view.occluded(&f)) {
            continue;
        }
        for &key in run {
            let (mins, maxs) = core_box(key, s, rays.core);
            let Some(f) = view.footprint(&mins, &maxs) else { continue };
            if view.occluded(&f) {
                continue;
            }
            'pixels: for row in f.rows.0..=f.rows.1 {
                for col in f.cols.0..=f.cols.1 {
                    let pixel = (row * w + col) as usize;
                    let t_end = rays.t_end[pixel];
                    if t_end.is_nan() || f64::from(t_end) <= f.z_min {
                        continue;
                    }
                    if segment_crosses_box(&o, &inverse_dirs[pixel], f64::from(t_end), &mins, &maxs) {
                        missed.push(key);
                        break 'pixels;
                    }
                }
            }
        }
    }
}

/// Whether `o + t·d`, `0 ≤ t < t_end`, crosses the box (slab method),
/// given `1 / d` per axis. The end is open, so a ray that stops on a face
/// does not clear the voxel behind it.
fn segment_crosses_box(o: &Point3<f64>, inv: &[f64; 3], t_end: f64, mins: &Point3<f64>, maxs: &Point3<f64>) -> bool {
    let (mut t0, mut t1) = (0.0f64, t_end);
    for a in 0..3 {
        if inv[a].is_infinite() {
            // Parallel to this slab: inside it or never.
            if o[a] < mins[a] || o[a] > maxs[a] {
                return false;
            }
            continue;
        }
        let inv = inv[a];
        let (ta, tb) = ((mins[a] - o[a]) * inv, (maxs[a] - o[a]) * inv);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    t0 <= t1 && t0 < t_end * (1.0 - 1e-9)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::optical_pose;

    /// Whether one ray along +x at height `z` and offset `y` clears the
    /// voxel (40, 0, 10) (x 2.0–2.05, y 0–0.05, z 0.5–0.55), per method.
    fn clears(y: f64, z: f64, core: f64) -> [bool; 2] {
        clears_ray(Point3::new(0.0, y, z), (0.0, 0.0), 5.0, false, core)
    }

    /// Whether the ray from `origin` along (yaw, pitch), ending at depth
    /// `t_end` (its end voxel cleared too when `truncated`), clears the
    /// voxel (40, 0, 10), per method.
    fn clears_ray(origin: Point3<f64>, (yaw, pitch): (f64, f64), t_end: f64, truncated: bool, core: f64) -> [bool; 2] {
        let k = PinholeIntrinsics { fx: 1.0, fy: 1.0, cx: 0.5, cy: 0.5, width: 1, height: 1 };
        let pose = optical_pose(origin, yaw, pitch);
        let s = 0.05;
        let p = pose * Point3::new(0.0, 0.0, t_end);
        let end = [p.x / s, p.y / s, p.z / s];
        let t = [t_end as f32];
        let ends = [(end, truncated)];
        let rays = FrameRays { intrinsics: &k, t_map_camera: &pose, t_end: &t, ends: &ends, voxel_size: s, core };
        let key = VoxelKey::new(40, 0, 10);
        let span = (VoxelKey::new(0, -1, 9), VoxelKey::new(101, 1, 12));
        let mut tile_max = Vec::new();
        let (mut bits, mut block_bits, mut by_projection, mut by_walk) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        missed_by_projection(&rays, &[key], &mut tile_max, &mut by_projection);
        missed_by_walk(&rays, span, &[key], (&mut bits, &mut block_bits), &mut by_walk);
        [by_projection == [key], by_walk == [key]]
    }

    #[test]
    fn a_ray_clears_a_voxel_through_its_core_only() {
        // Through the centre: cleared under either rule, by either method.
        assert_eq!(clears(0.025, 0.525, 0.5), [true, true]);
        assert_eq!(clears(0.025, 0.525, 1.0), [true, true]);
        // Through a corner (5 mm from two faces): only the whole-voxel rule clears it.
        assert_eq!(clears(0.005, 0.505, 1.0), [true, true]);
        assert_eq!(clears(0.005, 0.505, 0.5), [false, false]);
        // Just inside the core's edge (12.5 mm in from the faces).
        assert_eq!(clears(0.013, 0.513, 0.5), [true, true]);
        assert_eq!(clears(0.012, 0.513, 0.5), [false, false]);
    }

    #[test]
    fn an_oblique_ray_clears_the_voxels_whose_core_it_crosses_and_stops_at_its_end() {
        // From 0.6 m up at the origin, aimed at the voxel's centre (2.025, 0.025, 0.525).
        let o = Point3::new(0.0, 0.0, 0.6);
        let (dx, dy, dz) = (2.025f64, 0.025f64, 0.525f64 - 0.6);
        let (yaw, pitch) = (dy.atan2(dx), -dz.atan2(dx.hypot(dy)));
        // The depth (along the optical axis, which is the ray) of the centre.
        let centre = (dx * dx + dy * dy + dz * dz).sqrt();
        for core in [0.5, 1.0] {
            assert_eq!(clears_ray(o, (yaw, pitch), 5.0, false, core), [true, true], "core {core}: through the centre");
        }
        // A return 30 mm short of the centre ends before the voxel (25 mm
        // along x, the ray's main axis): nothing of it is cleared.
        for core in [0.5, 1.0] {
            assert_eq!(clears_ray(o, (yaw, pitch), centre - 0.03, false, core), [false, false], "core {core}");
        }
        // A truncated ray (no return, cut at max_ray_length) ending at the
        // centre clears it (a return there would make the voxel a hit).
        assert_eq!(clears_ray(o, (yaw, pitch), centre, true, 0.5), [true, true]);
        // The same direction 20 mm to the side cuts only the voxel's rim.
        let side = Point3::new(0.0, 0.02, 0.6);
        assert_eq!(clears_ray(side, (yaw, pitch), 5.0, false, 0.5), [false, false]);
        assert_eq!(clears_ray(side, (yaw, pitch), 5.0, false, 1.0), [true, true]);
    }
}
