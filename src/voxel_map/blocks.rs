//! The map's storage: voxels by block of 8³, so that a frame and a box
//! query visit only the voxels near them and the map's size does not enter
//! their cost (voxblox and nvblox chunk their maps the same way).

use rustc_hash::FxHashMap;

use super::{Voxel, VoxelKey};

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

/// One block's voxels: a bit per local index and the voxels held, in local
/// index order, so a voxel's place is the count of bits below its own.
#[derive(Debug, Clone, Default)]
struct Block {
    held: [u64; 8],
    /// Exactly as long as its capacity: a block holds a few dozen voxels,
    /// and doubling would leave a third of the map's memory unused.
    voxels: Vec<Voxel>,
}

impl Block {
    fn holds(&self, i: u16) -> bool {
        self.held[usize::from(i / 64)] & (1 << (i % 64)) != 0
    }

    /// Where local index `i` is (or would be) in `voxels`.
    fn rank(&self, i: u16) -> usize {
        let w = usize::from(i / 64);
        let below: u32 = self.held[..w].iter().map(|b| b.count_ones()).sum();
        (below + (self.held[w] & ((1u64 << (i % 64)) - 1)).count_ones()) as usize
    }

    /// The local indices held, ascending.
    fn locals(&self) -> impl Iterator<Item = u16> + '_ {
        self.held.iter().enumerate().flat_map(|(w, &bits)| {
            let mut rest = bits;
            std::iter::from_fn(move || {
                (rest != 0).then(|| {
                    let b = rest.trailing_zeros() as u16;
                    rest &= rest - 1;
                    w as u16 * 64 + b
                })
            })
        })
    }
}

/// The map's voxels, by block of 8³: a hash table of blocks, each holding
/// only the voxels observed. Lookups cost one hash and a bit count, a box
/// query visits only the blocks it spans, and a voxel costs its 24 bytes
/// plus its share of its block (≈ 2–4 bytes at the few dozen voxels a
/// surface leaves in a block).
#[derive(Debug, Clone, Default)]
pub(super) struct VoxelStore {
    blocks: FxHashMap<u64, Box<Block>>,
    len: usize,
}

impl VoxelStore {
    /// Voxels held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Blocks that hold a voxel.
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Bytes the store holds on the heap: the table, the blocks and their voxels.
    pub fn heap_bytes(&self) -> usize {
        let table = self.blocks.capacity() * (size_of::<u64>() + size_of::<Box<Block>>() + 1);
        let blocks: usize =
            self.blocks.values().map(|b| size_of::<Block>() + b.voxels.capacity() * size_of::<Voxel>()).sum();
        table + blocks
    }

    /// The voxel with key `k`.
    pub fn get(&self, k: VoxelKey) -> Option<&Voxel> {
        let b = self.blocks.get(&block_of(k).pack())?;
        let i = local(k);
        b.holds(i).then(|| &b.voxels[b.rank(i)])
    }

    /// The voxel with key `k`, mutable.
    pub fn get_mut(&mut self, k: VoxelKey) -> Option<&mut Voxel> {
        let b = self.blocks.get_mut(&block_of(k).pack())?;
        let i = local(k);
        if !b.holds(i) {
            return None;
        }
        let at = b.rank(i);
        Some(&mut b.voxels[at])
    }

    /// Whether a voxel with key `k` is held.
    pub fn contains(&self, k: VoxelKey) -> bool {
        self.blocks.get(&block_of(k).pack()).is_some_and(|b| b.holds(local(k)))
    }

    /// The voxel with key `k`, made by `make` if not held; `true` when it is new.
    pub fn get_or_insert_with(&mut self, k: VoxelKey, make: impl FnOnce() -> Voxel) -> (&mut Voxel, bool) {
        let b = self.blocks.entry(block_of(k).pack()).or_default();
        let i = local(k);
        let at = b.rank(i);
        let new = !b.holds(i);
        if new {
            b.held[usize::from(i / 64)] |= 1 << (i % 64);
            b.voxels.reserve_exact(1);
            b.voxels.insert(at, make());
            self.len += 1;
        }
        (&mut b.voxels[at], new)
    }

    /// Inserts or replaces the voxel with key `k`; `true` when it is new.
    pub fn insert(&mut self, k: VoxelKey, voxel: Voxel) -> bool {
        let mut voxel = Some(voxel);
        let (slot, new) = self.get_or_insert_with(k, || voxel.take().expect("made once"));
        if let Some(v) = voxel {
            *slot = v;
        }
        new
    }

    /// Removes the voxel with key `k`, if held.
    pub fn remove(&mut self, k: VoxelKey) -> Option<Voxel> {
        let packed = block_of(k).pack();
        let b = self.blocks.get_mut(&packed)?;
        let i = local(k);
        if !b.holds(i) {
            return None;
        }
        b.held[usize::from(i / 64)] &= !(1 << (i % 64));
        let v = b.voxels.remove(b.rank(i));
        b.voxels.shrink_to_fit();
        if b.voxels.is_empty() {
            self.blocks.remove(&packed);
        }
        self.len -= 1;
        Some(v)
    }

    /// Every voxel, block by block.
    pub fn iter(&self) -> impl Iterator<Item = (VoxelKey, &Voxel)> {
        self.blocks.iter().flat_map(|(&b, block)| {
            let b = VoxelKey::unpack(b);
            block.locals().map(move |i| voxel_of(b, i)).zip(block.voxels.iter())
        })
    }

    /// Every voxel, mutable, block by block.
    pub fn iter_mut(&mut self) -> impl Iterator<Item = &mut Voxel> {
        self.blocks.values_mut().flat_map(|b| b.voxels.iter_mut())
    }

    /// Calls `visit` for every voxel held inside `lo ..= hi`, block by
    /// block, walking whichever is smaller: the blocks the box spans or
    /// the blocks held.
    pub fn for_each_in_box(&self, lo: VoxelKey, hi: VoxelKey, mut visit: impl FnMut(VoxelKey)) {
        let (blo, bhi) = (block_of(lo), block_of(hi));
        let inside =
            |k: &VoxelKey| (lo.x..=hi.x).contains(&k.x) && (lo.y..=hi.y).contains(&k.y) && (lo.z..=hi.z).contains(&k.z);
        let mut block = |b: VoxelKey, held: &Block| {
            // Blocks wholly inside need no test per voxel.
            let whole = inside(&VoxelKey::new(b.x * BLOCK, b.y * BLOCK, b.z * BLOCK))
                && inside(&VoxelKey::new(b.x * BLOCK + BLOCK - 1, b.y * BLOCK + BLOCK - 1, b.z * BLOCK + BLOCK - 1));
            for i in held.locals() {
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
    use crate::voxel_map::voxel::MapStamp;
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
            let mut index = VoxelStore::default();
            for (x, y, z) in keys {
                let k = VoxelKey::new(x, y, z);
                let v = Voxel::unobserved(MapStamp(x * 1000 + y * 10 + z));
                prop_assert_eq!(index.insert(k, v), held.insert(k));
            }
            let list: Vec<_> = held.iter().copied().collect();
            for i in removed {
                if let Some(&k) = list.get(i) {
                    prop_assert_eq!(index.remove(k).is_some(), held.remove(&k));
                }
            }
            // Each key still finds its own voxel.
            for k in &held {
                prop_assert_eq!(index.get(*k).map(|v| v.created()), Some(MapStamp(k.x * 1000 + k.y * 10 + k.z)));
            }
            prop_assert_eq!(index.len(), held.len());
            prop_assert_eq!(index.iter().count(), held.len());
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
            prop_assert!(index.block_count() <= held.len());
        }
    }

    #[test]
    fn local_indices_round_trip_for_negative_keys() {
        for k in [VoxelKey::new(-1, -8, -9), VoxelKey::new(7, 8, -17), VoxelKey::new(0, 0, 0)] {
            assert_eq!(voxel_of(block_of(k), local(k)), k);
        }
    }
}
