//! Replaying frames whose semantics changed (after the cosine head gained a
//! row): the class and traversability evidence of every voxel the frames
//! hit is superseded, i.e. reset to the prior and rebuilt from the replayed
//! frames alone. Occupancy is left as it is: the geometry did not change,
//! and counting the same depth twice would make voxels falsely certain.
//! Voxels outside the replayed views keep their evidence.

use rustc_hash::FxHashMap;

use super::integrate::{HitSum, depth_edges};
use super::{VoxelKey, VoxelMap, VoxelMapError};
use crate::frame::Frame;

impl VoxelMap {
    /// Re-fuses the semantics of `frames` (oldest first) into the voxels
    /// they hit. Returns the number of voxels rebuilt.
    pub fn replay_semantics(&mut self, frames: &[Frame]) -> Result<usize, VoxelMapError> {
        let cfg = self.config;
        let s = cfg.voxel_size;
        let mut per_frame: Vec<FxHashMap<u64, HitSum>> = Vec::with_capacity(frames.len());
        let mut edges = Vec::new();
        for frame in frames {
            let stride = frame.validate()?;
            let k = &frame.intrinsics;
            depth_edges(&frame.depth, cfg.depth_edge_threshold, cfg.depth_edge_margin, &mut edges);
            let mut hits: FxHashMap<u64, HitSum> = FxHashMap::default();
            for row in 0..k.height {
                for col in 0..k.width {
                    // A person's returns carry no class evidence (see `Frame::people`).
                    let i = (row * k.width + col) as usize;
                    if edges[i] || frame.is_person(i) {
                        continue;
                    }
                    let Some(z) = frame.depth.get(col, row) else { continue };
                    let p_c = k.back_project_pixel(col, row, z);
                    let range = p_c.coords.norm();
                    if range < cfg.min_range || range > cfg.max_range {
                        continue;
                    }
                    let p = frame.t_map_camera * p_c;
                    let key =
                        VoxelKey::new((p.x / s).floor() as i32, (p.y / s).floor() as i32, (p.z / s).floor() as i32);
                    if !self.voxels.contains(key) {
                        continue;
                    }
                    let e = hits.entry(key.pack()).or_default();
                    for (a, b) in e.probs.iter_mut().zip(frame.semantics.class_probs(col / stride, row / stride)) {
                        *a += b;
                    }
                    e.traversability += frame.semantics.traversability(col / stride, row / stride);
                    e.count += 1;
                }
            }
            per_frame.push(hits);
        }
        let mut reset = rustc_hash::FxHashSet::default();
        for hits in &per_frame {
            for (packed, h) in hits {
                let key = VoxelKey::unpack(*packed);
                let v = self.voxels.get_mut(key).expect("only existing voxels are collected");
                if reset.insert(*packed) {
                    v.reset_semantics();
                }
                let n = h.count as f32;
                v.fuse_class(&h.probs.map(|p| p / n), &cfg.sensor);
                v.fuse_traversability(f64::from(h.traversability / n), &cfg.sensor);
                self.dirty_columns.insert(key.column());
            }
        }
        let rebuilt = reset.len();
        Ok(rebuilt)
    }
}
