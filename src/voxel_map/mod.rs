//! Sparse hashed voxel map with semantic Bayesian fusion and free-space
//! clearing.
//!
//! Every voxel (default 0.05 m) fuses a categorical class distribution, a
//! traversability probability and occupancy evidence in 24 bytes. Voxels
//! live in blocks of 8³ in a hash table of blocks; only voxels that have
//! been hit exist, and voxels cleared below the free threshold are dropped,
//! so memory follows the observed surfaces, not the volume, and a frame's
//! cost follows what it sees, not the map's size.

mod blocks;
mod clearing;
mod integrate;
mod key;
mod persist;
mod raycast;
mod replay;
mod voxel;

pub use clearing::ClearingMethod;
pub use integrate::IntegrationStats;
pub use key::{KEY_LIMIT, VoxelKey};
/// The axis-aligned box type of the queries (parry3d's).
pub use parry3d_f64::bounding_volume::Aabb;
pub use persist::{MAX_SAVED_VOXELS, MapFileError};
pub use raycast::{SegmentWalk, for_each_voxel_on_segment, for_each_voxel_on_segment_in_blocks};
pub use voxel::{FLAT_FACE_FRAMES, FLAT_FACE_MAX, LOG_LIMIT, MapStamp, SensorModel, Voxel, logit, sigmoid};

use nalgebra::{Point3, Vector3};
use parry3d_f64::query::PointQuery;
use rustc_hash::FxHashSet;
use serde::{Deserialize, Serialize};

use crate::frame::FrameError;

/// Largest clearing buffer one frame may need, in bits (128 MiB).
pub const MAX_CLEARING_BITS: u64 = 1 << 30;

/// What is wrong with a map configuration, a query or a frame.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VoxelMapError {
    /// The frame itself is malformed.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// The voxel size is zero, negative or not finite.
    #[error("voxel_size = {0} must be positive and finite")]
    BadResolution(f64),
    /// A range setting is inconsistent.
    #[error("invalid range limits: {0}")]
    BadRange(String),
    /// A sensor-model parameter is out of range.
    #[error("invalid sensor model: {0}")]
    BadSensorModel(String),
    /// `clearing_core` is not in (0, 1].
    #[error("clearing_core = {0} must be in (0, 1]")]
    BadClearingCore(f64),
    /// `no_return_clearing` is not `0 <= near <= far <= max_ray_length`.
    #[error(
        "invalid range limits: no_return_clearing [{near}, {far}] needs 0 <= near <= far <= max_ray_length ({ray})"
    )]
    BadNoReturnClearing {
        /// Its near end, metres.
        near: f64,
        /// Its far end, metres.
        far: f64,
        /// `max_ray_length`, metres.
        ray: f64,
    },
    /// The clearing buffer for one frame would not fit in memory.
    #[error(
        "max_ray_length / voxel_size = {cells} cells per axis needs a {bits}-bit clearing buffer, over the {MAX_CLEARING_BITS}-bit limit"
    )]
    TooLarge {
        /// Voxels per axis of the buffer.
        cells: u64,
        /// Bits the buffer would need.
        bits: u64,
    },
    /// A point lies outside the key range `±KEY_LIMIT · voxel_size`.
    #[error("point ({x}, {y}, {z}) is outside the map's key range of ±{limit} m")]
    OutOfKeyRange {
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
        /// z, metres.
        z: f64,
        /// Half-extent of the key range, metres.
        limit: f64,
    },
    /// A query radius or box is negative or not finite.
    #[error("invalid query: {0}")]
    BadQuery(String),
    /// A frame's stamp is not finite.
    #[error("stamp {0} s is not finite")]
    BadStamp(f64),
}

/// Voxel map settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VoxelMapConfig {
    /// Edge length of a voxel, metres.
    pub voxel_size: f64,
    /// Returns closer than this to the camera are ignored (the robot's own body), metres.
    pub min_range: f64,
    /// Returns farther than this insert no hit (depth noise grows with z²); their ray still clears, metres.
    pub max_range: f64,
    /// Free-space clearing stops this far from the camera, metres.
    pub max_ray_length: f64,
    /// Depth edges: neighbouring pixels whose inverse depths differ by more
    /// than this (1/m) are edge pixels (0 disables). 0.03 catches 2 m
    /// against 2.13 m, and not a floor at a grazing angle.
    pub depth_edge_threshold: f64,
    /// Pixels within this many pixels of an edge pixel insert no return:
    /// flying pixels and the worst of the colour–depth registration error
    /// live there, and they paint plant labels onto pots and back. Their
    /// rays still clear, up to one voxel short of the nearest depth within
    /// this margin and one pixel (the nearer surface at the edge), so that
    /// where a person stood in front of foliage clears once they leave.
    pub depth_edge_margin: u32,
    /// How free space along the rays is found (both methods agree).
    pub clearing: ClearingMethod,
    /// A ray clears a voxel only through its core, the central cube of
    /// this fraction of the voxel's edge, in (0, 1]: rays beside a thin
    /// obstacle that cut the corners of its voxels leave it (1 is
    /// OctoMap's rule, every voxel the ray touches). A camera that does not
    /// move still crosses every core while its rays lie closer than the
    /// core's edge: 0.5 of a 5 cm voxel is 2.5 cm, which a 320-pixel-wide
    /// 87° camera's rays are apart at about 4 m.
    pub clearing_core: f64,
    /// `[near, far]`, metres: a pixel without a depth return clears the
    /// voxels along its ray between these distances from the camera, as a
    /// return beyond `far` would (nav2's `inf_is_valid`). This is what
    /// clears where a person stood once the camera sees past them into
    /// open space; voxels nearer than `near` are never cleared this way,
    /// because a depth camera also reports no return for what is too
    /// close. Nor is a pixel whose ray would meet the floor (z = 0) within
    /// `far`, where a missing return means something hides the floor, nor
    /// any pixel of a frame with returns on fewer than half its pixels (a
    /// blind sensor: something right in front of the lens). `[0, 0]`
    /// (default) disables it.
    pub no_return_clearing: [f64; 2],
    /// Occupancy, class and traversability update parameters.
    pub sensor: SensorModel,
}

impl Default for VoxelMapConfig {
    fn default() -> Self {
        Self {
            voxel_size: 0.05,
            min_range: 0.1,
            max_range: 5.0,
            max_ray_length: 5.0,
            depth_edge_threshold: 0.03,
            depth_edge_margin: 3,
            clearing: ClearingMethod::default(),
            clearing_core: 0.5,
            no_return_clearing: [0.0, 0.0],
            sensor: SensorModel::default(),
        }
    }
}

impl VoxelMapConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), VoxelMapError> {
        if !(self.voxel_size.is_finite() && self.voxel_size > 0.0) {
            return Err(VoxelMapError::BadResolution(self.voxel_size));
        }
        let (lo, hi, ray) = (self.min_range, self.max_range, self.max_ray_length);
        if !(lo.is_finite() && hi.is_finite() && ray.is_finite() && lo >= 0.0 && lo < hi && ray > 0.0) {
            return Err(VoxelMapError::BadRange(format!(
                "need 0 <= min_range ({lo}) < max_range ({hi}) and max_ray_length ({ray}) > 0, all finite"
            )));
        }
        if !(self.depth_edge_threshold.is_finite() && self.depth_edge_threshold >= 0.0) || self.depth_edge_margin > 64 {
            return Err(VoxelMapError::BadRange(format!(
                "depth_edge_threshold ({}) must be finite and >= 0, depth_edge_margin ({}) at most 64",
                self.depth_edge_threshold, self.depth_edge_margin
            )));
        }
        if !(self.clearing_core > 0.0 && self.clearing_core <= 1.0) {
            return Err(VoxelMapError::BadClearingCore(self.clearing_core));
        }
        let [near, far] = self.no_return_clearing;
        if !(near.is_finite() && far.is_finite() && 0.0 <= near && near <= far && far <= ray) {
            return Err(VoxelMapError::BadNoReturnClearing { near, far, ray });
        }
        self.sensor.validate().map_err(VoxelMapError::BadSensorModel)?;
        // Saturating: a subnormal voxel size makes the ratio infinite.
        let cells = ((2.0 * ray / self.voxel_size).ceil() as u64).saturating_add(3);
        let bits = cells.saturating_mul(cells).saturating_mul(cells);
        if bits > MAX_CLEARING_BITS {
            return Err(VoxelMapError::TooLarge { cells, bits });
        }
        Ok(())
    }
}

/// The sparse semantic voxel map.
#[derive(Debug, Clone)]
pub struct VoxelMap {
    config: VoxelMapConfig,
    voxels: blocks::VoxelStore,
    /// Seconds at [`MapStamp`] 0; set by the first stamp the map is given.
    epoch: Option<f64>,
    dirty_columns: FxHashSet<(i32, i32)>,
    scratch: integrate::Scratch,
    /// Voxels a detected person returned from (see `forget_people`).
    person_voxels: FxHashSet<u64>,
}

impl VoxelMap {
    /// An empty map; fails on an invalid configuration.
    pub fn new(config: VoxelMapConfig) -> Result<Self, VoxelMapError> {
        config.validate()?;
        Ok(Self {
            config,
            voxels: blocks::VoxelStore::default(),
            epoch: None,
            dirty_columns: FxHashSet::default(),
            scratch: integrate::Scratch::default(),
            person_voxels: FxHashSet::default(),
        })
    }

    /// The configuration the map was built with.
    pub fn config(&self) -> &VoxelMapConfig {
        &self.config
    }

    /// Voxel edge length, metres.
    pub fn voxel_size(&self) -> f64 {
        self.config.voxel_size
    }

    /// Number of voxels held.
    pub fn len(&self) -> usize {
        self.voxels.len()
    }

    /// Number of blocks (8³ voxels each) that hold a voxel.
    pub fn block_count(&self) -> usize {
        self.voxels.block_count()
    }

    /// Bytes the voxels and their index hold on the heap (the voxels'
    /// 24 bytes each, their blocks and the block table).
    pub fn voxel_bytes(&self) -> usize {
        self.voxels.heap_bytes()
    }

    /// `stamp` (seconds) as a stamp of this map, for comparing with the
    /// voxels' stamps: milliseconds since the map's epoch, saturating.
    pub fn map_stamp(&self, stamp: f64) -> MapStamp {
        let ms = ((stamp - self.epoch.unwrap_or(0.0)) * 1000.0).floor();
        MapStamp(ms.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32)
    }

    /// A voxel's stamp in seconds.
    pub fn seconds(&self, stamp: MapStamp) -> f64 {
        self.epoch.unwrap_or(0.0) + f64::from(stamp.0) / 1000.0
    }

    /// `stamp` as a stamp of this map for a new observation: the first
    /// sets the epoch, and one more than 12 days from it moves the epoch
    /// there (older stamps saturate, which only ever compare as "long ago").
    fn observation_stamp(&mut self, stamp: f64) -> Result<MapStamp, VoxelMapError> {
        if !stamp.is_finite() {
            return Err(VoxelMapError::BadStamp(stamp));
        }
        const MOVE_AFTER_MS: f64 = (1u32 << 30) as f64;
        let epoch = *self.epoch.get_or_insert(stamp.floor());
        let ms = (stamp - epoch) * 1000.0;
        if ms.abs() > MOVE_AFTER_MS {
            let by = ((stamp.floor() - epoch) * 1000.0).round() as i64;
            self.voxels.iter_mut().for_each(|v| v.shift_stamps(by));
            self.epoch = Some(stamp.floor());
        }
        Ok(self.map_stamp(stamp))
    }

    /// Whether the map holds no voxel.
    pub fn is_empty(&self) -> bool {
        self.voxels.len() == 0
    }

    /// Key of the voxel containing `p` (map frame, metres).
    pub fn key_of(&self, p: &Point3<f64>) -> Result<VoxelKey, VoxelMapError> {
        let s = self.config.voxel_size;
        let k = [p.x, p.y, p.z].map(|v| (v / s).floor());
        let limit = f64::from(KEY_LIMIT);
        if k.iter().all(|v| v.is_finite() && *v >= -limit && *v < limit) {
            Ok(VoxelKey::new(k[0] as i32, k[1] as i32, k[2] as i32))
        } else {
            Err(VoxelMapError::OutOfKeyRange { x: p.x, y: p.y, z: p.z, limit: limit * s })
        }
    }

    /// Centre of a voxel, map frame.
    pub fn centre_of(&self, key: VoxelKey) -> Point3<f64> {
        key.centre(self.config.voxel_size)
    }

    /// Axis-aligned box of a voxel, map frame.
    pub fn aabb_of(&self, key: VoxelKey) -> Aabb {
        let s = self.config.voxel_size;
        let mins = Point3::new(f64::from(key.x) * s, f64::from(key.y) * s, f64::from(key.z) * s);
        Aabb::new(mins, mins + Vector3::repeat(s))
    }

    /// The voxel with this key, if observed.
    pub fn get(&self, key: VoxelKey) -> Option<&Voxel> {
        key.in_range().then(|| self.voxels.get(key)).flatten()
    }

    /// Counts one frame's view of a flat face (see [`crate::surface`]) in
    /// the existing voxels holding `points` (each voxel once); returns how
    /// many voxels became [`Voxel::on_flat_face`] by it.
    pub fn add_flat_faces(&mut self, points: &[Point3<f64>]) -> usize {
        let mut keys: Vec<VoxelKey> = points.iter().filter_map(|p| self.key_of(p).ok()).collect();
        keys.sort_by_key(|k| k.pack());
        keys.dedup();
        let mut became = 0;
        for key in keys {
            // Only a count that still moves changes the column.
            if self.get(key).is_some_and(|v| v.flat_face_frames() < FLAT_FACE_MAX)
                && let Some(v) = self.get_mut(key)
            {
                let was = v.on_flat_face();
                v.add_flat_face();
                became += usize::from(!was && v.on_flat_face());
            }
        }
        became
    }

    /// Records that the robot's body met something rigid at `p` (map
    /// frame) at `stamp` seconds: the voxel holding `p` is created if the
    /// camera never saw it, and is occupied and [`Voxel::contact`] from
    /// now on; rays do not clear it and forgetting a person does not drop
    /// it. Returns its key.
    pub fn add_contact(&mut self, p: &Point3<f64>, stamp: f64) -> Result<VoxelKey, VoxelMapError> {
        let key = self.key_of(p)?;
        // The first observation sets the epoch; a contact never moves it
        // (its stamp only saturates, as any stamp far from the epoch).
        let stamp = match self.epoch {
            None => self.observation_stamp(stamp)?,
            Some(_) if stamp.is_finite() => self.map_stamp(stamp),
            Some(_) => return Err(VoxelMapError::BadStamp(stamp)),
        };
        let model = self.config.sensor;
        let (v, _) = self.voxels.get_or_insert_with(key, || Voxel::unobserved(stamp));
        v.mark_contact(&model);
        v.set_last_update(stamp);
        self.dirty_columns.insert(key.column());
        Ok(key)
    }

    /// Mutable access to a voxel; its column is marked changed.
    pub fn get_mut(&mut self, key: VoxelKey) -> Option<&mut Voxel> {
        if !key.in_range() {
            return None;
        }
        let v = self.voxels.get_mut(key);
        if v.is_some() {
            self.dirty_columns.insert(key.column());
        }
        v
    }

    /// The voxel containing `p`, if observed.
    pub fn voxel_at(&self, p: &Point3<f64>) -> Result<Option<&Voxel>, VoxelMapError> {
        Ok(self.get(self.key_of(p)?))
    }

    /// Every voxel, in no particular order.
    pub fn iter(&self) -> impl Iterator<Item = (VoxelKey, &Voxel)> {
        self.voxels.iter()
    }

    /// Keys of the observed voxels whose box intersects the ball
    /// (exact: distance from the centre to the voxel's AABB ≤ radius).
    pub fn keys_in_sphere(&self, centre: &Point3<f64>, radius: f64) -> Result<Vec<VoxelKey>, VoxelMapError> {
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(VoxelMapError::BadQuery(format!("sphere radius {radius} must be finite and >= 0")));
        }
        let r = Vector3::repeat(radius);
        let bounds = Aabb::new(centre - r, centre + r);
        let mut keys = self.keys_in_aabb(&bounds)?;
        keys.retain(|&k| self.aabb_of(k).distance_to_local_point(centre, true) <= radius);
        Ok(keys)
    }

    /// Observed voxels whose box intersects the ball.
    pub fn voxels_in_sphere(
        &self,
        centre: &Point3<f64>,
        radius: f64,
    ) -> Result<Vec<(VoxelKey, &Voxel)>, VoxelMapError> {
        Ok(self.keys_in_sphere(centre, radius)?.into_iter().filter_map(|k| Some((k, self.get(k)?))).collect())
    }

    /// Keys of the observed voxels whose box intersects `aabb` (touching counts).
    pub fn keys_in_aabb(&self, aabb: &Aabb) -> Result<Vec<VoxelKey>, VoxelMapError> {
        if !(aabb.mins.iter().chain(aabb.maxs.iter()).all(|v| v.is_finite()))
            || (0..3).any(|i| aabb.mins[i] > aabb.maxs[i])
        {
            return Err(VoxelMapError::BadQuery(format!(
                "box {:?}..{:?} must be finite with mins <= maxs",
                aabb.mins, aabb.maxs
            )));
        }
        let lo = self.key_of(&aabb.mins)?;
        let hi = self.key_of(&aabb.maxs)?;
        let mut keys = Vec::new();
        self.voxels.for_each_in_box(lo, hi, |k| keys.push(k));
        keys.sort_unstable();
        Ok(keys)
    }

    /// Observed voxels whose box intersects `aabb`.
    pub fn voxels_in_aabb(&self, aabb: &Aabb) -> Result<Vec<(VoxelKey, &Voxel)>, VoxelMapError> {
        Ok(self.keys_in_aabb(aabb)?.into_iter().filter_map(|k| Some((k, self.get(k)?))).collect())
    }

    /// Marks every observed voxel within `radius` of `centre` as interacted
    /// (the touch step). Returns the keys marked.
    pub fn mark_interacted(&mut self, centre: &Point3<f64>, radius: f64) -> Result<Vec<VoxelKey>, VoxelMapError> {
        let keys = self.keys_in_sphere(centre, radius)?;
        for &k in &keys {
            if let Some(v) = self.get_mut(k) {
                v.mark_interacted();
            }
        }
        Ok(keys)
    }

    /// Columns (x, y keys) whose voxels changed since the last call; the
    /// costmap's plant layer drains this to update incrementally.
    pub fn take_dirty_columns(&mut self) -> Vec<(i32, i32)> {
        let mut v: Vec<_> = self.dirty_columns.drain().collect();
        v.sort_unstable();
        v
    }

    /// Marks every column that holds a voxel as changed (e.g. after the
    /// costmap was rebuilt from scratch).
    pub fn mark_all_dirty(&mut self) {
        let cols: Vec<_> = self.voxels.iter().map(|(k, _)| k.column()).collect();
        self.dirty_columns.extend(cols);
    }

    /// Inserts or replaces a voxel directly (tests, loading a saved map);
    /// its stamps are this map's.
    pub fn insert(&mut self, key: VoxelKey, voxel: Voxel) -> Result<(), VoxelMapError> {
        if !key.in_range() {
            let s = self.config.voxel_size;
            let c = self.centre_of(key);
            return Err(VoxelMapError::OutOfKeyRange { x: c.x, y: c.y, z: c.z, limit: f64::from(KEY_LIMIT) * s });
        }
        if voxel.person_seen().is_some() {
            self.person_voxels.insert(key.pack());
        }
        self.voxels.insert(key, voxel);
        self.dirty_columns.insert(key.column());
        Ok(())
    }
}
