//! Fusing one frame: hits, free-space clearing, semantic updates.
//!
//! Like OctoMap's `insertPointCloud`, a frame updates each voxel at most
//! once, and a voxel hit in this frame is never cleared by it (occupied wins,
//! so grazing rays do not eat the floor). Unlike OctoMap, free voxels are
//! not collected into a hash set: each ray's DDA walk sets bits in a dense
//! frame-local bitset over the box the rays span, and only voxels that
//! already exist are looked up against it afterwards. A missing voxel cannot
//! be made "more free", so nothing is lost.
//!
//! Semantics: all depth pixels that land in one voxel in one frame are
//! averaged into one observation before the Bayesian update, because
//! neighbouring pixels of one image are not independent evidence.

use nalgebra::Point3;
use rustc_hash::FxHashMap;

use super::raycast::for_each_voxel_on_segment;
use super::voxel::Voxel;
use super::{VoxelKey, VoxelMap, VoxelMapError};
use crate::frame::{Frame, NUM_CLASSES};

/// What one call to [`VoxelMap::integrate`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IntegrationStats {
    /// Valid depth pixels within range that inserted a hit.
    pub points_inserted: usize,
    /// Rays traced for clearing (in-range hits plus returns beyond max_range).
    pub rays_cast: usize,
    /// Distinct voxels hit.
    pub voxels_hit: usize,
    /// Existing voxels that a ray passed through.
    pub voxels_missed: usize,
    /// Voxels dropped because they fell below the free threshold.
    pub voxels_removed: usize,
}

#[derive(Debug, Clone, Copy)]
struct HitSum {
    probs: [f32; NUM_CLASSES],
    traversability: f32,
    count: u32,
}

/// Buffers reused from frame to frame so integration does not allocate.
#[derive(Debug, Clone, Default)]
pub(super) struct Scratch {
    hits: FxHashMap<u64, HitSum>,
    /// Ray end points in voxel units, and whether the end voxel is free too.
    rays: Vec<([f64; 3], bool)>,
    free: Vec<u64>,
    bits: Vec<u64>,
}

/// A dense bitset over the key box `lo ..= lo + dims − 1`.
struct FreeBits<'a> {
    lo: [i32; 3],
    dims: [usize; 3],
    bits: &'a mut Vec<u64>,
}

impl FreeBits<'_> {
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

impl VoxelMap {
    /// Fuses one frame into the map.
    ///
    /// For every valid depth pixel at range `r` (Euclidean, from the camera):
    /// `r < min_range` is ignored; `r ≤ max_range` inserts a hit in its voxel
    /// and clears the voxels on the ray before it; beyond `max_range` only
    /// clears. Clearing never reaches past `max_ray_length`. Hit voxels get
    /// `L_occ += logit(prob_hit)`, the class and traversability updates with
    /// the frame's averaged observation; missed voxels `L_occ +=
    /// logit(prob_miss)`, and are dropped below `free_threshold`.
    pub fn integrate(&mut self, frame: &Frame) -> Result<IntegrationStats, VoxelMapError> {
        let stride = frame.validate()?;
        let cfg = self.config;
        let s = cfg.voxel_size;
        let t = frame.t_map_camera;
        let origin = Point3::from(t.translation.vector);
        // Everything a ray can reach lies within max_ray_length of the origin:
        // check that box once instead of every point.
        let reach = nalgebra::Vector3::repeat(cfg.max_ray_length.max(cfg.max_range) + s);
        self.key_of(&(origin - reach))?;
        self.key_of(&(origin + reach))?;

        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.hits.clear();
        scratch.rays.clear();
        let mut stats = IntegrationStats::default();
        let o = [origin.x / s, origin.y / s, origin.z / s];
        let mut lo = o.map(|v| v.floor() as i32);
        let mut hi = lo;

        let k = &frame.intrinsics;
        for row in 0..k.height {
            for col in 0..k.width {
                let Some(z) = frame.depth.get(col, row) else { continue };
                let p_c = k.back_project_pixel(col, row, z);
                let range = p_c.coords.norm();
                if range < cfg.min_range {
                    continue;
                }
                let p_m = t * p_c;
                let hit = range <= cfg.max_range;
                if hit {
                    let key = VoxelKey::new(
                        (p_m.x / s).floor() as i32,
                        (p_m.y / s).floor() as i32,
                        (p_m.z / s).floor() as i32,
                    );
                    let probs = frame.semantics.class_probs(col / stride, row / stride);
                    let trav = frame.semantics.traversability(col / stride, row / stride);
                    let e = scratch.hits.entry(key.pack()).or_insert(HitSum {
                        probs: [0.0; NUM_CLASSES],
                        traversability: 0.0,
                        count: 0,
                    });
                    for (a, b) in e.probs.iter_mut().zip(probs) {
                        *a += b;
                    }
                    e.traversability += trav;
                    e.count += 1;
                    stats.points_inserted += 1;
                }
                // Clearing segment, truncated at max_ray_length.
                let (end, include_end) = if range > cfg.max_ray_length {
                    (origin + (p_m - origin) * (cfg.max_ray_length / range), true)
                } else {
                    (p_m, !hit)
                };
                let e = [end.x / s, end.y / s, end.z / s];
                for a in 0..3 {
                    lo[a] = lo[a].min(e[a].floor() as i32);
                    hi[a] = hi[a].max(e[a].floor() as i32);
                }
                scratch.rays.push((e, include_end));
            }
        }
        stats.rays_cast = scratch.rays.len();

        // Free space: DDA every ray into the bitset.
        let dims = [0, 1, 2].map(|a| (hi[a] - lo[a] + 1) as usize);
        let words = (dims.iter().product::<usize>() + 63) / 64;
        scratch.bits.clear();
        scratch.bits.resize(words, 0);
        let mut free = FreeBits { lo, dims, bits: &mut scratch.bits };
        for &(e, include_end) in &scratch.rays {
            for_each_voxel_on_segment(o, e, include_end, |k| free.set(k));
        }

        // Misses on existing voxels not hit in this frame.
        scratch.free.clear();
        let (lo_k, hi_k) = (VoxelKey::new(lo[0], lo[1], lo[2]), VoxelKey::new(hi[0], hi[1], hi[2]));
        for &packed in self.voxels.keys() {
            let k = VoxelKey::unpack(packed);
            let in_box = (lo_k.x..=hi_k.x).contains(&k.x)
                && (lo_k.y..=hi_k.y).contains(&k.y)
                && (lo_k.z..=hi_k.z).contains(&k.z);
            if in_box && free.get(k) && !scratch.hits.contains_key(&packed) {
                scratch.free.push(packed);
            }
        }
        let free_l = super::logit(cfg.sensor.free_threshold) as f32;
        for &packed in &scratch.free {
            let key = VoxelKey::unpack(packed);
            let v = self.voxels.get_mut(&packed).expect("collected from the map above");
            v.fuse_occupancy(false, &cfg.sensor);
            v.last_update = frame.stamp;
            stats.voxels_missed += 1;
            if v.occupancy_log_odds() < free_l {
                self.voxels.remove(&packed);
                stats.voxels_removed += 1;
            }
            self.dirty_columns.insert(key.column());
        }

        // Hits.
        for (&packed, h) in &scratch.hits {
            let n = h.count as f32;
            let mean = h.probs.map(|p| p / n);
            let v = self.voxels.entry(packed).or_insert_with(|| Voxel::unobserved(frame.stamp));
            v.fuse_occupancy(true, &cfg.sensor);
            v.fuse_class(&mean, &cfg.sensor);
            v.fuse_traversability(f64::from(h.traversability / n), &cfg.sensor);
            v.hits = v.hits.saturating_add(h.count);
            v.last_update = frame.stamp;
            self.dirty_columns.insert(VoxelKey::unpack(packed).column());
        }
        stats.voxels_hit = scratch.hits.len();
        self.scratch = scratch;
        Ok(stats)
    }
}
