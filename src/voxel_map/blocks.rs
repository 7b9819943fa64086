//! Which voxels each block of 8³ holds, so that a frame and a box query
//! visit only the voxels near them: the map's size does not enter their
//! cost (voxblox and nvblox chunk their maps the same way).

use rustc_hash::FxHashMap;

use super::VoxelKey;

/// Edge of a block, voxels.
pub(super) const BLOCK: i32 = 8;

/// The block holding voxel `k` (block coordinates).
pub(super) fn block_of(k: VoxelKey) -> VoxelKey {
    VoxelKey::new(k.x.div_euclid(BLOCK), k.y.div_euclid(BLOCK), k.z.div_euclid(BLOCK))
}

/// `k`'s index inside its block, `0 .. 512`.
fn local(k: VoxelKey) -> u16 {
    let r = |v: i32| v.rem_euclid(BLOCK) as u16;
    (r(k.x) * BLOCK as u16 + r(k.y)) * BLOCK as u16 + r(k.z)
}

/// The voxel of block `b` with local index `i`.
fn voxel_of(b: VoxelKey, i: u16) -> VoxelKey {
    let (e, i) = (BLOCK as u16, i);
    let (x, y, z) = (i / (e * e), i / e % e, i % e);
    VoxelKey::new(b.x * BLOCK + i32::from(x), b.y * BLOCK + i32::from(y), b.z * BLOCK + i32::from(z))
}

/// Per block (packed block key), the local indices of the voxels it holds.
#[derive(Debug, Clone, Default)]
pub(super) struct BlockIndex {
    blocks: FxHashMap<u64, Vec<u16>>,
}

impl BlockIndex {
    /// Records a voxel the map did not hold before.
    pub fn insert(&mut self, k: VoxelKey) {
        self.blocks.entry(block_of(k).pack()).or_default().push(local(k));
    }

    /// Forgets a voxel the map held.
    pub fn remove(&mut self, k: VoxelKey) {
        let b = block_of(k).pack();
        let Some(v) = self.blocks.get_mut(&b) else { return };
        if let Some(at) = v.iter().position(|&i| i == local(k)) {
            v.swap_remove(at);
        }
        if v.is_empty() {
            self.blocks.remove(&b);
        }
    }

    /// Blocks that hold a voxel.
    pub fn len(&self) -> usize {
        self.blocks.len()
    }

    /// Calls `visit` for every voxel held inside `lo ..= hi`, block by
    /// block, walking whichever is smaller: the blocks the box spans or
    /// the blocks held.
    pub fn for_each_in_box(&self, lo: VoxelKey, hi: VoxelKey, mut visit: impl FnMut(VoxelKey)) {
        let (blo, bhi) = (block_of(lo), block_of(hi));
        let inside =
            |k: &VoxelKey| (lo.x..=hi.x).contains(&k.x) && (lo.y..=hi.y).contains(&k.y) && (lo.z..=hi.z).contains(&k.z);
        let mut block = |b: VoxelKey, held: &[u16]| {
            // Blocks wholly inside need no test per voxel.
            let whole = inside(&VoxelKey::new(b.x * BLOCK, b.y * BLOCK, b.z * BLOCK))
                && inside(&VoxelKey::new(b.x * BLOCK + BLOCK - 1, b.y * BLOCK + BLOCK - 1, b.z * BLOCK + BLOCK - 1));
            for &i in held {
                let k = voxel_of(b, i);
                if whole || inside(&k) {
                    visit(k);
                }
            }
        };
        let spanned = [bhi.x - blo.x, bhi.y - blo.y, bhi.z - blo.z].iter().map(|&d| d as u64 + 1).product::<u64>();
        if spanned <= self.blocks.len() as u64 {
            for x in blo.x..=bhi.x {
                for y in blo.y..=bhi.y {
                    for z in blo.z..=bhi.z {
                        let b = VoxelKey::new(x, y, z);
                        if let Some(held) = self.blocks.get(&b.pack()) {
                            block(b, held);
                        }
                    }
                }
            }
        } else {
            for (&b, held) in &self.blocks {
                let b = VoxelKey::unpack(b);
                if (blo.x..=bhi.x).contains(&b.x) && (blo.y..=bhi.y).contains(&b.y) && (blo.z..=bhi.z).contains(&b.z) {
                    block(b, held);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::BTreeSet;

    proptest! {
        #[test]
        fn a_box_query_finds_exactly_the_voxels_inside(
            keys in proptest::collection::vec((-40i32..40, -40i32..40, -20i32..20), 0..300),
            removed in proptest::collection::vec(0usize..300, 0..100),
            lo in (-45i32..45, -45i32..45, -25i32..25),
            size in (0i32..60, 0i32..60, 0i32..30),
        ) {
            let mut held = BTreeSet::new();
            let mut index = BlockIndex::default();
            for (x, y, z) in keys {
                let k = VoxelKey::new(x, y, z);
                if held.insert(k) {
                    index.insert(k);
                }
            }
            let list: Vec<_> = held.iter().copied().collect();
            for i in removed {
                if let Some(&k) = list.get(i) && held.remove(&k) {
                    index.remove(k);
                }
            }
            let lo = VoxelKey::new(lo.0, lo.1, lo.2);
            let hi = VoxelKey::new(lo.x + size.0, lo.y + size.1, lo.z + size.2);
            let mut found = Vec::new();
            index.for_each_in_box(lo, hi, |k| found.push(k));
            found.sort();
            let expected: Vec<_> = held
                .iter()
                .copied()
                .filter(|k| (lo.x..=hi.x).contains(&k.x) && (lo.y..=hi.y).contains(&k.y) && (lo.z..=hi.z).contains(&k.z))
                .collect();
            prop_assert_eq!(found, expected);
            prop_assert!(index.len() <= held.len());
        }
    }

    #[test]
    fn local_indices_round_trip_for_negative_keys() {
        for k in [VoxelKey::new(-1, -8, -9), VoxelKey::new(7, 8, -17), VoxelKey::new(0, 0, 0)] {
            assert_eq!(voxel_of(block_of(k), local(k)), k);
        }
    }
}
