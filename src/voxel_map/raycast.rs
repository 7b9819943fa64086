//! 3D DDA (Amanatides & Woo, 1987): the voxels a segment passes through.

use super::key::VoxelKey;

/// Calls `visit` for every voxel the segment from `start` to `end` passes
/// through, in order, both given in voxel units (`p / voxel_size`). The voxel
/// holding `end` is visited only when `include_end` is true: a depth return's
/// own voxel is a hit, not free space.
///
/// Exactly `|Δx| + |Δy| + |Δz|` face steps are taken between the start and
/// end voxels (each step crosses the nearest boundary along the segment), so
/// rounding can never overshoot or loop, and consecutive voxels always share
/// a face.
pub fn for_each_voxel_on_segment(start: [f64; 3], end: [f64; 3], include_end: bool, mut visit: impl FnMut(VoxelKey)) {
    let mut key = start.map(|v| v.floor() as i32);
    let end_key = end.map(|v| v.floor() as i32);
    let mut step = [0i32; 3];
    let mut t_max = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    let mut remaining = [0u32; 3];
    for a in 0..3 {
        let d = end[a] - start[a];
        remaining[a] = end_key[a].abs_diff(key[a]);
        if remaining[a] == 0 {
            continue;
        }
        step[a] = if d > 0.0 { 1 } else { -1 };
        // A key change along `a` with d == 0 is impossible (same floor), so d ≠ 0 here.
        let boundary = if d > 0.0 { f64::from(key[a]) + 1.0 } else { f64::from(key[a]) };
        t_delta[a] = 1.0 / d.abs();
        t_max[a] = (boundary - start[a]) / d;
    }
    let total: u32 = remaining.iter().sum();
    for _ in 0..total {
        visit(VoxelKey::new(key[0], key[1], key[2]));
        // Nearest boundary among the axes that still have steps left.
        let mut a = usize::MAX;
        for i in 0..3 {
            if remaining[i] > 0 && (a == usize::MAX || t_max[i] < t_max[a]) {
                a = i;
            }
        }
        key[a] += step[a];
        t_max[a] += t_delta[a];
        remaining[a] -= 1;
    }
    if include_end {
        visit(VoxelKey::new(key[0], key[1], key[2]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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
            let set: std::collections::HashSet<_> = v.iter().copied().collect();
            for i in 0..=400 {
                let t = f64::from(i) / 400.0;
                let p: [f64; 3] = std::array::from_fn(|a| s[a] + t * (e[a] - s[a]));
                let k = VoxelKey::new(p[0].floor() as i32, p[1].floor() as i32, p[2].floor() as i32);
                // Samples within 1e-9 of a boundary may round either way.
                let near_boundary = p.iter().any(|c| (c - c.round()).abs() < 1e-9);
                prop_assert!(set.contains(&k) || near_boundary, "sample {:?} in {:?} not visited", p, k);
            }
        }
    }
}
