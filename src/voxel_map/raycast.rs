//! 3D DDA (Amanatides & Woo, 1987): the voxels a segment passes through.

use super::key::VoxelKey;

/// Walks the cells of a unit grid that the segment from `start` to `end`
/// passes through, in order, yielding each cell with the segment parameters
/// `t ∈ [0, 1]` at which the segment enters and leaves it.
///
/// Exactly `|Δx| + |Δy| + |Δz|` face steps are taken between the start and
/// end cells (each step crosses the nearest boundary along the segment), so
/// rounding can never overshoot or loop, and consecutive cells share a face.
#[derive(Debug, Clone)]
pub struct SegmentWalk {
    key: [i32; 3],
    step: [i32; 3],
    t_max: [f64; 3],
    t_delta: [f64; 3],
    remaining: [u32; 3],
    t_enter: f64,
    t_end: f64,
    done: bool,
}

/// `floor` without a libm call (this is the innermost loop of fusion).
#[inline]
fn floor_i32(x: f64) -> i32 {
    let i = x as i32;
    if f64::from(i) > x { i - 1 } else { i }
}

/// The cell holding a point in cell units.
#[inline]
fn cell_of(p: [f64; 3]) -> [i32; 3] {
    [floor_i32(p[0]), floor_i32(p[1]), floor_i32(p[2])]
}

impl SegmentWalk {
    /// A walk from `start` to `end`, both in cell units (`p / cell_size`).
    pub fn new(start: [f64; 3], end: [f64; 3]) -> Self {
        let d = [end[0] - start[0], end[1] - start[1], end[2] - start[2]];
        Self::between(start, d, [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]], (0.0, start), (1.0, end))
    }

    /// The walk over the part `t0 ..= t1` of the segment `start + t·d`
    /// (`inv_d = 1/d` per axis, passed in so a ray's sub-walks share it), with
    /// `p0`, `p1` the points at `t0`, `t1`. Parameters stay those of the whole segment.
    fn between(
        start: [f64; 3],
        d: [f64; 3],
        inv_d: [f64; 3],
        (t0, p0): (f64, [f64; 3]),
        (t1, p1): (f64, [f64; 3]),
    ) -> Self {
        let key = cell_of(p0);
        let end_key = cell_of(p1);
        let mut w = Self {
            key,
            step: [0; 3],
            t_max: [f64::INFINITY; 3],
            t_delta: [f64::INFINITY; 3],
            remaining: [0; 3],
            t_enter: t0,
            t_end: t1,
            done: false,
        };
        for a in 0..3 {
            w.remaining[a] = end_key[a].abs_diff(key[a]);
            if w.remaining[a] == 0 {
                continue;
            }
            // Different cells imply d ≠ 0 along this axis.
            let up = d[a] > 0.0;
            w.step[a] = if up { 1 } else { -1 };
            let boundary = f64::from(if up { key[a] + 1 } else { key[a] });
            w.t_delta[a] = inv_d[a].abs();
            w.t_max[a] = (boundary - start[a]) * inv_d[a];
        }
        w
    }
}

impl Iterator for SegmentWalk {
    /// A cell and the parameters where the segment enters and leaves it.
    type Item = (VoxelKey, f64, f64);

    #[inline]
    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let key = VoxelKey::new(self.key[0], self.key[1], self.key[2]);
        // Nearest boundary among the axes that still have steps left.
        let mut a = usize::MAX;
        for i in 0..3 {
            if self.remaining[i] > 0 && (a == usize::MAX || self.t_max[i] < self.t_max[a]) {
                a = i;
            }
        }
        let t_enter = self.t_enter;
        if a == usize::MAX {
            self.done = true;
            return Some((key, t_enter, self.t_end));
        }
        let t_exit = self.t_max[a].clamp(t_enter, self.t_end);
        self.key[a] += self.step[a];
        self.t_max[a] += self.t_delta[a];
        self.remaining[a] -= 1;
        self.t_enter = t_exit;
        Some((key, t_enter, t_exit))
    }
}

/// The tight inner loop: visits the cells from the one holding `p0` to the
/// one holding `p1` along the segment `start + t·d` (`inv_d = 1/d`), both
/// included, in `|Δx| + |Δy| + |Δz|` face steps. The state lives in scalars
/// and the axis choice is a select, not a branch: DDA axis changes are
/// unpredictable, and indexed arrays would round-trip through memory.
#[inline]
fn walk_cells(start: [f64; 3], inv_d: [f64; 3], p0: [f64; 3], p1: [f64; 3], mut visit: impl FnMut([i32; 3]) -> bool) {
    let key = cell_of(p0);
    let end = cell_of(p1);
    let axis = |a: usize| -> (i32, f64, f64, u32) {
        let remaining = end[a].abs_diff(key[a]);
        if remaining == 0 {
            return (0, f64::INFINITY, 0.0, 0);
        }
        let up = inv_d[a] > 0.0;
        let t_max = (f64::from(if up { key[a] + 1 } else { key[a] }) - start[a]) * inv_d[a];
        (if up { 1 } else { -1 }, t_max, inv_d[a].abs(), remaining)
    };
    let (sx, mut tx, dx, mut rx) = axis(0);
    let (sy, mut ty, dy, mut ry) = axis(1);
    let (sz, mut tz, dz, mut rz) = axis(2);
    let [mut x, mut y, mut z] = key;
    if !visit([x, y, z]) {
        return;
    }
    for _ in 0..rx + ry + rz {
        let mx = tx < ty && tx < tz;
        let my = !mx && ty < tz;
        let mz = !mx && !my;
        x += i32::from(mx) * sx;
        y += i32::from(my) * sy;
        z += i32::from(mz) * sz;
        rx -= u32::from(mx);
        ry -= u32::from(my);
        rz -= u32::from(mz);
        tx = if rx == 0 {
            f64::INFINITY
        } else if mx {
            tx + dx
        } else {
            tx
        };
        ty = if ry == 0 {
            f64::INFINITY
        } else if my {
            ty + dy
        } else {
            ty
        };
        tz = if rz == 0 {
            f64::INFINITY
        } else if mz {
            tz + dz
        } else {
            tz
        };
        if !visit([x, y, z]) {
            return;
        }
    }
}

/// Calls `visit` for every voxel the segment from `start` to `end` passes
/// through, in order, both in voxel units (`p / voxel_size`). The voxel
/// holding `end` is visited only when `include_end` is true: a depth
/// return's own voxel is a hit, not free space.
pub fn for_each_voxel_on_segment(start: [f64; 3], end: [f64; 3], include_end: bool, mut visit: impl FnMut(VoxelKey)) {
    let end_key = cell_of(end);
    let inv_d = [1.0 / (end[0] - start[0]), 1.0 / (end[1] - start[1]), 1.0 / (end[2] - start[2])];
    walk_cells(start, inv_d, start, end, |k| {
        if k == end_key && !include_end {
            return false;
        }
        visit(VoxelKey::new(k[0], k[1], k[2]));
        true
    });
}

/// Like [`for_each_voxel_on_segment`], but skips the parts of the segment
/// that lie in blocks of `block` × `block` × `block` voxels for which
/// `block_wanted` is false: a coarse walk over blocks, then a fine walk
/// only inside wanted blocks. Visits exactly the voxels of the full walk
/// that lie in wanted blocks (up to ties on block faces, where a voxel the
/// segment only touches may also be visited).
pub fn for_each_voxel_on_segment_in_blocks(
    start: [f64; 3],
    end: [f64; 3],
    include_end: bool,
    block: i32,
    mut block_wanted: impl FnMut(VoxelKey) -> bool,
    mut visit: impl FnMut(VoxelKey),
) {
    let b = f64::from(block);
    let end_key = cell_of(end);
    let d = [end[0] - start[0], end[1] - start[1], end[2] - start[2]];
    let inv_d = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
    let at = |t: f64| -> [f64; 3] {
        if t >= 1.0 { end } else { [start[0] + t * d[0], start[1] + t * d[1], start[2] + t * d[2]] }
    };
    let coarse = SegmentWalk::between(
        start.map(|v| v / b),
        d.map(|v| v / b),
        inv_d.map(|v| v * b),
        (0.0, start.map(|v| v / b)),
        (1.0, end.map(|v| v / b)),
    );
    let mut reached_end = false;
    for (bk, t0, t1) in coarse {
        if !block_wanted(bk) {
            continue;
        }
        walk_cells(start, inv_d, at(t0), at(t1), |k| {
            reached_end = k == end_key && !include_end;
            if !reached_end {
                visit(VoxelKey::new(k[0], k[1], k[2]));
            }
            !reached_end
        });
        if reached_end {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::HashSet;

    fn collect(s: [f64; 3], e: [f64; 3], include_end: bool) -> Vec<VoxelKey> {
        let mut v = Vec::new();
        for_each_voxel_on_segment(s, e, include_end, |k| v.push(k));
        v
    }

    #[test]
    fn axis_aligned_ray() {
        let v = collect([0.5, 0.5, 0.5], [3.5, 0.5, 0.5], false);
        assert_eq!(v, (0..3).map(|x| VoxelKey::new(x, 0, 0)).collect::<Vec<_>>());
        let v = collect([0.5, 0.5, 0.5], [-2.5, 0.5, 0.5], true);
        assert_eq!(v, (-3..=0).rev().map(|x| VoxelKey::new(x, 0, 0)).collect::<Vec<_>>());
    }

    #[test]
    fn same_voxel() {
        assert!(collect([0.2, 0.2, 0.2], [0.8, 0.9, 0.1], false).is_empty());
        assert_eq!(collect([0.2, 0.2, 0.2], [0.8, 0.9, 0.1], true), vec![VoxelKey::new(0, 0, 0)]);
    }

    #[test]
    fn walk_reports_entry_and_exit() {
        let w: Vec<_> = SegmentWalk::new([0.5, 0.5, 0.5], [2.5, 0.5, 0.5]).collect();
        assert_eq!(w.len(), 3);
        assert_eq!(w[0], (VoxelKey::new(0, 0, 0), 0.0, 0.25));
        assert_eq!(w[1], (VoxelKey::new(1, 0, 0), 0.25, 0.75));
        assert_eq!(w[2], (VoxelKey::new(2, 0, 0), 0.75, 1.0));
    }

    proptest! {
        /// Every point sampled along the segment lies in a visited voxel, the
        /// walk is face-connected, and it ends at the end voxel.
        #[test]
        fn dda_covers_the_segment(
            s in prop::array::uniform3(-20.0f64..20.0),
            e in prop::array::uniform3(-20.0f64..20.0),
        ) {
            let v = collect(s, e, true);
            let end_key = VoxelKey::new(e[0].floor() as i32, e[1].floor() as i32, e[2].floor() as i32);
            prop_assert_eq!(*v.last().unwrap(), end_key);
            for w in v.windows(2) {
                let d = (w[0].x - w[1].x).abs() + (w[0].y - w[1].y).abs() + (w[0].z - w[1].z).abs();
                prop_assert_eq!(d, 1);
            }
            let set: HashSet<_> = v.iter().copied().collect();
            for i in 0..=400 {
                let t = f64::from(i) / 400.0;
                let p: [f64; 3] = std::array::from_fn(|a| s[a] + t * (e[a] - s[a]));
                let k = VoxelKey::new(p[0].floor() as i32, p[1].floor() as i32, p[2].floor() as i32);
                // Samples within 1e-9 of a boundary may round either way.
                let near_boundary = p.iter().any(|c| (c - c.round()).abs() < 1e-9);
                prop_assert!(set.contains(&k) || near_boundary, "sample {:?} in {:?} not visited", p, k);
            }
        }

        /// The two-level walk visits the full walk's voxels in wanted blocks, and nothing else
        /// but voxels the segment touches on a block face.
        #[test]
        fn block_walk_matches_the_full_walk(
            s in prop::array::uniform3(-40.0f64..40.0),
            e in prop::array::uniform3(-40.0f64..40.0),
            include_end in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let wanted = |k: VoxelKey| (k.x.wrapping_mul(73856093) ^ k.y.wrapping_mul(19349663) ^ k.z.wrapping_mul(83492791)) as u64 ^ seed;
            let wanted = |k: VoxelKey| wanted(k) % 3 != 0;
            let block_of = |k: VoxelKey| VoxelKey::new(k.x.div_euclid(8), k.y.div_euclid(8), k.z.div_euclid(8));
            let full: HashSet<_> = collect(s, e, include_end).into_iter().filter(|&k| wanted(block_of(k))).collect();
            let mut got = HashSet::new();
            for_each_voxel_on_segment_in_blocks(s, e, include_end, 8, wanted, |k| { got.insert(k); });
            for k in &full {
                prop_assert!(got.contains(k), "missed {:?}", k);
            }
            let end_key = VoxelKey::new(e[0].floor() as i32, e[1].floor() as i32, e[2].floor() as i32);
            for k in got.difference(&full) {
                prop_assert!(*k != end_key || include_end, "visited the end voxel");
                // Extra voxels are face neighbours of full-walk voxels.
                let touching = full.iter().chain(collect(s, e, true).iter()).any(|f| (f.x - k.x).abs() + (f.y - k.y).abs() + (f.z - k.z).abs() == 1);
                prop_assert!(touching, "visited {:?} off the segment", k);
            }
        }
    }
}
