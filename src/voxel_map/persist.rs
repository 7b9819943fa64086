//! Maps that persist and travel: the voxel map saved and loaded whole
//! (atomic, versioned, bounded reads), and its occupancy exported as an
//! OctoMap binary tree (`.bt`) that OctoMap's own tools read.
//!
//! The saved file is a header line (`plantnav voxel map 3`), the map's
//! configuration as one line of JSON, the map's epoch (seconds, the stamps'
//! zero), the voxel count, and then one little-endian record a voxel: its
//! key (3 × i32) and its fused state as it lives in memory
//! (`Voxel::to_record`, 24 bytes). Version 2 files (the same records
//! before contact flags) and version 1 files (full-precision floats, 60
//! bytes a voxel) are still read.

use std::io::Read;
use std::path::Path;

use super::voxel::{RECORD_BYTES, Voxel};
use super::{VoxelKey, VoxelMap, VoxelMapConfig};
use crate::atomic_file::write_atomically;

/// First line of a saved map, with its format version. Version 3 is
/// version 2 with contact flags (`Voxel::contact`), which builds that read
/// only version 2 would refuse as unknown bits.
const MAGIC: &str = "plantnav voxel map 3";

/// First line of a version 2 map (the same records, no contacts).
const MAGIC_V2: &str = "plantnav voxel map 2";

/// First line of a version 1 map.
const MAGIC_V1: &str = "plantnav voxel map 1";

/// Bytes of one voxel in a saved map, key included.
const ENTRY_BYTES: usize = 12 + RECORD_BYTES;

/// Bytes of one voxel in a version 1 map, key included.
const ENTRY_BYTES_V1: usize = 12 + 60;

/// The most voxels a saved map may hold (a 100 m × 40 m greenhouse holds a
/// few million); keeps a corrupt count from asking for unbounded memory.
pub const MAX_SAVED_VOXELS: u64 = 50_000_000;

/// Longest configuration line read, bytes.
const MAX_CONFIG_BYTES: usize = 64 << 10;

/// What is wrong with a saved map or an export.
#[derive(Debug, thiserror::Error)]
pub enum MapFileError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// The file is not a saved map of this version, or is damaged.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong, and where.
        reason: String,
    },
    /// The map cannot be written in the asked format.
    #[error("{0}")]
    Unsupported(String),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> MapFileError + '_ {
    move |source| MapFileError::Io { path: path.display().to_string(), source }
}

fn format_error(path: &Path, reason: impl Into<String>) -> MapFileError {
    MapFileError::Format { path: path.display().to_string(), reason: reason.into() }
}

impl VoxelMap {
    /// Saves the whole map (configuration and every voxel) to `path`,
    /// through a temporary file, so a crash never leaves a broken map.
    pub fn save(&self, path: &Path) -> Result<(), MapFileError> {
        let config = serde_json::to_string(&self.config).expect("a config serialises");
        let epoch = self.epoch.unwrap_or(0.0);
        let mut bytes = format!("{MAGIC}\n{config}\n{epoch:?}\n{}\n", self.voxels.len()).into_bytes();
        bytes.reserve(self.voxels.len() * ENTRY_BYTES);
        // Sorted, so that the same map always gives the same file.
        let mut voxels: Vec<(VoxelKey, &Voxel)> = self.voxels.iter().collect();
        voxels.sort_unstable_by_key(|(k, _)| k.pack());
        for (k, v) in voxels {
            for c in [k.x, k.y, k.z] {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
            bytes.extend_from_slice(&v.to_record());
        }
        write_atomically(path, &bytes).map_err(io(path))
    }

    /// Loads a map saved by [`save`](Self::save). Every value is checked:
    /// the configuration as [`VoxelMap::new`] checks it, each voxel against
    /// what fusion can produce, keys in range and unique, and the file's
    /// length against its count, so a damaged file is an error naming what
    /// and where, never a wrong map.
    pub fn load(path: &Path) -> Result<Self, MapFileError> {
        let meta = crate::input_file::check_regular(path).map_err(io(path))?;
        let limit = MAX_SAVED_VOXELS * ENTRY_BYTES_V1 as u64 + MAX_CONFIG_BYTES as u64 + 128;
        if meta.len() > limit {
            return Err(format_error(
                path,
                format!("is {} bytes, more than a map of {MAX_SAVED_VOXELS} voxels", meta.len()),
            ));
        }
        let mut bytes = Vec::new();
        std::fs::File::open(path).map_err(io(path))?.take(limit + 1).read_to_end(&mut bytes).map_err(io(path))?;
        let mut rest: &[u8] = &bytes;
        let mut line = |what: &str| -> Result<String, MapFileError> {
            let end = rest.iter().take(MAX_CONFIG_BYTES).position(|&b| b == b'\n');
            let end = end.ok_or_else(|| format_error(path, format!("no {what} line")))?;
            let text =
                std::str::from_utf8(&rest[..end]).map_err(|_| format_error(path, format!("{what} is not text")))?;
            rest = &rest[end + 1..];
            Ok(text.to_string())
        };
        let magic = line("header")?;
        if magic != MAGIC && magic != MAGIC_V2 && magic != MAGIC_V1 {
            let shown: String = magic.chars().take(40).collect();
            return Err(format_error(
                path,
                format!("starts with {shown:?}, not {MAGIC:?} (not a saved map, or another version)"),
            ));
        }
        let config: VoxelMapConfig = serde_json::from_str(&line("configuration")?)
            .map_err(|e| format_error(path, format!("configuration: {e}")))?;
        let mut map = VoxelMap::new(config).map_err(|e| format_error(path, format!("configuration: {e}")))?;
        let v1 = magic == MAGIC_V1;
        if !v1 {
            let epoch: f64 = line("epoch")?.trim().parse().map_err(|e| format_error(path, format!("epoch: {e}")))?;
            if !epoch.is_finite() {
                return Err(format_error(path, format!("epoch {epoch} is not finite")));
            }
            map.epoch = Some(epoch);
        }
        let entry_bytes = if v1 { ENTRY_BYTES_V1 } else { ENTRY_BYTES };
        let count: u64 = line("count")?.trim().parse().map_err(|e| format_error(path, format!("voxel count: {e}")))?;
        if count > MAX_SAVED_VOXELS {
            return Err(format_error(path, format!("voxel count {count} exceeds {MAX_SAVED_VOXELS}")));
        }
        if rest.len() as u64 != count * entry_bytes as u64 {
            return Err(format_error(
                path,
                format!(
                    "{count} voxels need {} bytes of records, the file has {}",
                    count * entry_bytes as u64,
                    rest.len()
                ),
            ));
        }
        for (i, entry) in rest.chunks_exact(entry_bytes).enumerate() {
            let int = |at: usize| i32::from_le_bytes(entry[at..at + 4].try_into().expect("4 bytes"));
            let key = VoxelKey::new(int(0), int(4), int(8));
            let bad = |reason: String| {
                format_error(path, format!("voxel {i} at key ({}, {}, {}): {reason}", key.x, key.y, key.z))
            };
            if !key.in_range() {
                return Err(bad("key out of range".into()));
            }
            let voxel = if v1 {
                voxel_from_v1(&mut map, &entry[12..]).map_err(bad)?
            } else {
                Voxel::from_record(entry[12..].try_into().expect("record size"), &map.config.sensor).map_err(bad)?
            };
            if map.voxels.contains(key) {
                return Err(bad("appears twice".into()));
            }
            map.insert(key, voxel).map_err(|e| bad(e.to_string()))?;
        }
        Ok(map)
    }

    /// Writes the map's occupancy as an OctoMap binary tree (`.bt`, tree
    /// depth 16, OctoMap's `readBinary` reads it): a voxel at or above
    /// `occupied_threshold` is an occupied leaf, any other voxel a free
    /// leaf, and what the map does not hold is unknown. Class and
    /// traversability do not travel (OctoMap has no place for them).
    pub fn write_octomap_bt(&self, path: &Path) -> Result<(), MapFileError> {
        // OctoMap's keys are 16 bits with the origin at 2^15.
        const HALF: i32 = 1 << 15;
        let occupied = super::logit(self.config.sensor.occupied_threshold) as f32;
        let mut leaves = Vec::with_capacity(self.voxels.len());
        for (k, v) in self.voxels.iter() {
            let o = [k.x, k.y, k.z].map(|c| c + HALF);
            if o.iter().any(|c| !(0..2 * HALF).contains(c)) {
                return Err(MapFileError::Unsupported(format!(
                    "voxel ({}, {}, {}) lies beyond OctoMap's ±{} m at {} m voxels",
                    k.x,
                    k.y,
                    k.z,
                    f64::from(HALF) * self.config.voxel_size,
                    self.config.voxel_size
                )));
            }
            leaves.push((morton(o.map(|c| c as u16)), v.occupancy_log_odds() >= occupied));
        }
        leaves.sort_unstable_by_key(|l| l.0);
        let mut data = Vec::new();
        let nodes = if leaves.is_empty() { 0 } else { 1 + write_node(&leaves, 16, &mut data) };
        let mut bytes = format!(
            "# Octomap OcTree binary file\n# written by plantnav\nid OcTree\nsize {nodes}\nres {}\ndata\n",
            self.config.voxel_size
        )
        .into_bytes();
        bytes.extend_from_slice(&data);
        write_atomically(path, &bytes).map_err(io(path))
    }
}

/// A version 1 record (class log-probabilities, traversability and
/// occupancy as f32, hits and person hits as u32, then four f64 stamps:
/// last update, created, interacted, person seen, NaN for none) fused
/// into a voxel by replaying its state: values are checked as fusion under
/// the map's sensor model would produce them. The first record's creation
/// sets the map's epoch.
fn voxel_from_v1(map: &mut VoxelMap, b: &[u8]) -> Result<Voxel, String> {
    let f32_at = |i: usize| f32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
    let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
    let f64_at = |i: usize| f64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
    let [last_update, created, interacted, person_seen] = [28, 36, 44, 52].map(f64_at);
    if !(last_update.is_finite() && created.is_finite()) {
        return Err(format!("stamps {last_update}, {created} must be finite"));
    }
    if [interacted, person_seen].iter().any(|t| t.is_infinite()) {
        return Err("an optional stamp is infinite".into());
    }
    let created = map.observation_stamp(created).map_err(|e| e.to_string())?;
    let mut v = Voxel::unobserved(created);
    v.set_state([f32_at(0), f32_at(4), f32_at(8)], f32_at(12), f32_at(16))?;
    let (hits, person_hits) = (u32_at(20), u32_at(24));
    let seen = if person_seen.is_nan() { created } else { map.map_stamp(person_seen) };
    v.add_hits(hits.saturating_sub(person_hits), person_hits, seen);
    if !interacted.is_nan() {
        v.mark_interacted();
    }
    v.set_last_update(map.map_stamp(last_update));
    v.check(&map.config.sensor)?;
    Ok(v)
}

/// Interleaves the key's bits, x lowest, from the top level down: the
/// child index at each level is OctoMap's (`x + 2y + 4z`).
fn morton(k: [u16; 3]) -> u64 {
    let mut m = 0u64;
    for bit in (0..16).rev() {
        let child = u64::from(k[0] >> bit & 1) | u64::from(k[1] >> bit & 1) << 1 | u64::from(k[2] >> bit & 1) << 2;
        m = m << 3 | child;
    }
    m
}

/// Writes the inner node whose (sorted) leaves are `leaves`, `depth`
/// levels above the leaves, as OctoMap does: two bytes of two bits per
/// child (`01` occupied leaf, `10` free leaf, `11` inner), then the inner
/// children in order. Returns the nodes below this one.
fn write_node(leaves: &[(u64, bool)], depth: u32, out: &mut Vec<u8>) -> usize {
    let shift = 3 * (depth - 1);
    let child_of = |m: u64| (m >> shift & 7) as usize;
    let mut parts: [&[(u64, bool)]; 8] = [&[]; 8];
    let mut rest = leaves;
    for (c, part) in parts.iter_mut().enumerate() {
        let n = rest.iter().take_while(|l| child_of(l.0) == c).count();
        (*part, rest) = rest.split_at(n);
    }
    let mut bits = 0u16;
    for (c, part) in parts.iter().enumerate() {
        let code = match part {
            [] => 0b00,
            [(_, occupied)] if depth == 1 => {
                if *occupied {
                    0b10
                } else {
                    0b01
                }
            }
            _ => 0b11,
        };
        bits |= code << (2 * c);
    }
    out.extend_from_slice(&bits.to_le_bytes());
    let mut nodes = parts.iter().filter(|p| !p.is_empty()).count();
    if depth > 1 {
        for part in parts.iter().filter(|p| !p.is_empty()) {
            nodes += write_node(part, depth - 1, out);
        }
    }
    nodes
}
