//! Integer voxel keys and their packing into one `u64` for hashing.

/// Keys run over `-KEY_LIMIT .. KEY_LIMIT` on each axis (21 bits each), so at
/// 0.05 m a map spans ±52 km around its origin.
pub const KEY_LIMIT: i32 = 1 << 20;

const BITS: u32 = 21;
const MASK: u64 = (1 << BITS) - 1;

/// Index of a voxel: `floor(p / voxel_size)` per axis in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VoxelKey {
    /// Index along map x.
    pub x: i32,
    /// Index along map y.
    pub y: i32,
    /// Index along map z.
    pub z: i32,
}

impl VoxelKey {
    /// A key from its indices.
    pub const fn new(x: i32, y: i32, z: i32) -> Self {
        Self { x, y, z }
    }

    /// Whether every index lies in `-KEY_LIMIT .. KEY_LIMIT`.
    pub fn in_range(&self) -> bool {
        [self.x, self.y, self.z].iter().all(|&v| (-KEY_LIMIT..KEY_LIMIT).contains(&v))
    }

    /// The centre of this key's voxel for voxels of edge `voxel_size`, map frame.
    pub fn centre(&self, voxel_size: f64) -> nalgebra::Point3<f64> {
        let c = |v: i32| (f64::from(v) + 0.5) * voxel_size;
        nalgebra::Point3::new(c(self.x), c(self.y), c(self.z))
    }

    /// The key's column (x, y) in the 2D projection.
    pub fn column(&self) -> (i32, i32) {
        (self.x, self.y)
    }

    /// Packs an in-range key into 63 bits (offset binary per axis).
    pub(crate) fn pack(self) -> u64 {
        debug_assert!(self.in_range());
        let f = |v: i32| ((v + KEY_LIMIT) as u64) & MASK;
        f(self.x) << (2 * BITS) | f(self.y) << BITS | f(self.z)
    }

    /// Inverse of [`pack`](Self::pack).
    pub(crate) fn unpack(p: u64) -> Self {
        let f = |s: u32| ((p >> s) & MASK) as i32 - KEY_LIMIT;
        Self { x: f(2 * BITS), y: f(BITS), z: f(0) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn pack_round_trips(x in -KEY_LIMIT..KEY_LIMIT, y in -KEY_LIMIT..KEY_LIMIT, z in -KEY_LIMIT..KEY_LIMIT) {
            let k = VoxelKey::new(x, y, z);
            prop_assert_eq!(VoxelKey::unpack(k.pack()), k);
        }
    }

    #[test]
    fn range_edges() {
        assert!(VoxelKey::new(KEY_LIMIT - 1, -KEY_LIMIT, 0).in_range());
        assert!(!VoxelKey::new(KEY_LIMIT, 0, 0).in_range());
        assert!(!VoxelKey::new(0, 0, -KEY_LIMIT - 1).in_range());
    }
}
