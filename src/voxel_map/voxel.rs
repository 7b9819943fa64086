//! One voxel's fused state and the sensor model that updates it.

use serde::{Deserialize, Serialize};

use crate::frame::{NUM_CLASSES, SemanticClass};

/// `ln(p / (1 − p))`.
pub fn logit(p: f64) -> f64 {
    (p / (1.0 - p)).ln()
}

/// `1 / (1 + e^−l)`.
pub fn sigmoid(l: f64) -> f64 {
    1.0 / (1.0 + (-l).exp())
}

/// Sensor-model parameters, in one place (OctoMap's defaults for occupancy).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModel {
    /// P(occupied | a depth return in the voxel).
    pub prob_hit: f64,
    /// P(occupied | a ray passed through the voxel's core).
    pub prob_miss: f64,
    /// Lower clamp on occupancy probability, so a voxel can become occupied again quickly.
    pub clamp_min: f64,
    /// Upper clamp on occupancy probability, so a voxel can be cleared again.
    pub clamp_max: f64,
    /// Occupancy probability above which a voxel counts as occupied.
    pub occupied_threshold: f64,
    /// Occupancy probability below which a cleared voxel is dropped from the map.
    pub free_threshold: f64,
    /// Class clamp: after each update every class keeps at least this
    /// fraction of the leading class's probability. With 0.01 and C = 3 no
    /// class falls below ≈0.0098, so three confident contrary observations
    /// (p = 0.8 against 0.1) can still flip a voxel's label.
    pub class_ratio_floor: f64,
    /// Observed class probabilities are floored here before their logarithm.
    pub min_observation_prob: f64,
    /// Clamp on the fused traversability probability (symmetric: [c, 1 − c]).
    pub traversability_clamp: f64,
}

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            prob_hit: 0.7,
            prob_miss: 0.4,
            clamp_min: 0.1192,
            clamp_max: 0.971,
            occupied_threshold: 0.5,
            free_threshold: 0.25,
            class_ratio_floor: 0.01,
            min_observation_prob: 1e-3,
            traversability_clamp: 0.05,
        }
    }
}

impl SensorModel {
    /// Checks that every probability is in (0, 1) and the order is sane.
    pub fn validate(&self) -> Result<(), String> {
        let probs = [
            ("prob_hit", self.prob_hit),
            ("prob_miss", self.prob_miss),
            ("clamp_min", self.clamp_min),
            ("clamp_max", self.clamp_max),
            ("occupied_threshold", self.occupied_threshold),
            ("free_threshold", self.free_threshold),
            ("class_ratio_floor", self.class_ratio_floor),
            ("min_observation_prob", self.min_observation_prob),
        ];
        for (name, p) in probs {
            if !(p > 0.0 && p < 1.0) {
                return Err(format!("{name} = {p} must be in (0, 1)"));
            }
        }
        if !(self.traversability_clamp > 0.0 && self.traversability_clamp < 0.5) {
            return Err(format!("traversability_clamp = {} must be in (0, 0.5)", self.traversability_clamp));
        }
        if self.prob_hit <= 0.5 || self.prob_miss >= 0.5 {
            return Err(format!(
                "prob_hit = {} must exceed 0.5 and prob_miss = {} be below it",
                self.prob_hit, self.prob_miss
            ));
        }
        let c = self.traversability_clamp;
        let extremes = [
            ("class_ratio_floor", self.class_ratio_floor.ln()),
            ("clamp_min", logit(self.clamp_min)),
            ("clamp_max", logit(self.clamp_max)),
            ("traversability_clamp", logit(1.0 - c)),
        ];
        for (name, l) in extremes {
            if l.abs() > LOG_LIMIT {
                return Err(format!("{name} gives the log-value {l:.1}, beyond the ±{LOG_LIMIT:.1} a voxel stores"));
            }
        }
        if !(self.clamp_min < self.free_threshold
            && self.free_threshold < self.occupied_threshold
            && self.occupied_threshold < self.clamp_max)
        {
            return Err("need clamp_min < free_threshold < occupied_threshold < clamp_max".into());
        }
        Ok(())
    }
}

/// Log-values (class log-probabilities, traversability and occupancy
/// log-odds) are kept in 16 bits as multiples of `1 / LOG_SCALE`: the
/// rounding after an update (±1/4096) is far below what the sensor model
/// distinguishes, and every clamp of a valid [`SensorModel`] fits `±LOG_LIMIT`.
const LOG_SCALE: f32 = 2048.0;

/// Largest magnitude a stored log-value can take.
pub const LOG_LIMIT: f64 = i16::MAX as f64 / LOG_SCALE as f64;

fn encode(l: f32) -> i16 {
    (l * LOG_SCALE).round().clamp(f32::from(i16::MIN), f32::from(i16::MAX)) as i16
}

fn decode(q: i16) -> f32 {
    f32::from(q) / LOG_SCALE
}

/// A stamp inside one map: milliseconds since the map's epoch (see
/// [`VoxelMap::map_stamp`](super::VoxelMap::map_stamp)). 32 bits span
/// ±24 days; a map that lives longer moves its epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct MapStamp(pub(super) i32);

/// Bytes of one voxel in a saved map (its key not included): the voxel as it
/// lives in memory.
pub(super) const RECORD_BYTES: usize = 24;

const LEADING_MASK: u8 = 0b11;
const INTERACTED: u8 = 1 << 2;
const PERSON_SEEN: u8 = 1 << 3;
/// Bits 4–5: frames in which a flat face (see [`crate::surface`]) lay
/// here, saturating at 3.
const FLAT_SHIFT: u8 = 4;
const FLAT_MASK: u8 = 0b11 << FLAT_SHIFT;
/// Bit 6: the robot's body met rigid resistance here (see [`Voxel::contact`]).
const CONTACT: u8 = 1 << 6;

/// The most frames the count holds (its two bits full).
pub const FLAT_FACE_MAX: u8 = FLAT_MASK >> FLAT_SHIFT;

/// Frames that must have seen a flat face in a voxel before it counts as
/// one: a single frame's chance arrangement of leaves does not.
pub const FLAT_FACE_FRAMES: u8 = 2;

/// The fused state of one voxel, in 24 bytes: class evidence, traversability
/// and occupancy as 16-bit log-values, hit counts, and three stamps.
#[derive(Debug, Clone, PartialEq)]
pub struct Voxel {
    /// The log-probabilities of the two classes other than the leading one
    /// (which is 0 after the shift), in channel order.
    class_rest: [i16; 2],
    traversability_log_odds: i16,
    occupancy_log_odds: i16,
    /// Returns of anything but a detected person (saturating).
    object_hits: u16,
    /// Returns of a detected person, which carry no class evidence (saturating).
    person_hits: u8,
    /// Bits 0–1: the leading class; bit 2: interacted; bit 3: a person was
    /// seen; bits 4–5: frames that saw a flat face here; bit 6: contact.
    flags: u8,
    last_update: MapStamp,
    created: MapStamp,
    person_seen: MapStamp,
}

impl Voxel {
    /// A voxel with no evidence yet: uniform classes, traversability 0.5,
    /// occupancy 0.5, created and updated at `stamp`.
    pub fn unobserved(stamp: MapStamp) -> Self {
        Self {
            class_rest: [0; 2],
            traversability_log_odds: 0,
            occupancy_log_odds: 0,
            object_hits: 0,
            person_hits: 0,
            flags: 0,
            last_update: stamp,
            created: stamp,
            person_seen: MapStamp(0),
        }
    }

    /// Depth returns that fell in this voxel, over all frames.
    pub fn hits(&self) -> u32 {
        u32::from(self.object_hits) + u32::from(self.person_hits)
    }

    /// Counts one frame's returns in this voxel: `objects` of anything
    /// but a person, `people` of a detected person seen at `stamp`.
    pub fn add_hits(&mut self, objects: u32, people: u32, stamp: MapStamp) {
        self.object_hits = self.object_hits.saturating_add(objects.min(u32::from(u16::MAX)) as u16);
        if people > 0 {
            self.person_hits = self.person_hits.saturating_add(people.min(255) as u8);
            self.person_seen = stamp;
            self.flags |= PERSON_SEEN;
        }
    }

    /// Forgets that a person returned from here: their returns no longer
    /// count, and the voxel is what its other returns say.
    pub fn forget_person(&mut self) {
        self.person_hits = 0;
        self.flags &= !PERSON_SEEN;
    }

    /// Whether a detected person, and nothing else, ever returned from here.
    pub fn only_person(&self) -> bool {
        self.object_hits == 0 && self.person_hits > 0
    }

    /// When the last frame hit or cleared this voxel.
    pub fn last_update(&self) -> MapStamp {
        self.last_update
    }

    /// Records that a frame at `stamp` hit or cleared this voxel.
    pub fn set_last_update(&mut self, stamp: MapStamp) {
        self.last_update = stamp;
    }

    /// When the frame whose return created this voxel was taken.
    pub fn created(&self) -> MapStamp {
        self.created
    }

    /// When a detected person's return last fell here, if ever.
    pub fn person_seen(&self) -> Option<MapStamp> {
        (self.flags & PERSON_SEEN != 0).then_some(self.person_seen)
    }

    /// Whether a touch marked this voxel.
    pub fn interacted(&self) -> bool {
        self.flags & INTERACTED != 0
    }

    /// Marks the voxel as touched.
    pub fn mark_interacted(&mut self) {
        self.flags |= INTERACTED;
    }

    /// Whether the robot's body met something rigid here: lethal whatever
    /// the head calls it or a ray says, for as long as the map lives.
    pub fn contact(&self) -> bool {
        self.flags & CONTACT != 0
    }

    /// Records a contact: the voxel is occupied for good (occupancy at
    /// the sensor model's upper clamp; rays no longer lower it).
    pub fn mark_contact(&mut self, model: &SensorModel) {
        self.flags |= CONTACT;
        self.occupancy_log_odds = encode(logit(model.clamp_max) as f32);
    }

    /// Whether at least [`FLAT_FACE_FRAMES`] frames saw a flat face here:
    /// the face of something made, which no touch makes a plant.
    pub fn on_flat_face(&self) -> bool {
        self.flat_face_frames() >= FLAT_FACE_FRAMES
    }

    /// Frames that saw a flat face here, up to [`FLAT_FACE_MAX`].
    pub fn flat_face_frames(&self) -> u8 {
        (self.flags & FLAT_MASK) >> FLAT_SHIFT
    }

    /// Counts one more frame that saw a flat face here.
    pub fn add_flat_face(&mut self) {
        let n = (self.flat_face_frames() + 1).min(FLAT_FACE_MAX);
        self.flags = (self.flags & !FLAT_MASK) | (n << FLAT_SHIFT);
    }

    /// Moves every stamp `by` milliseconds earlier, saturating (the map's epoch moved).
    pub(super) fn shift_stamps(&mut self, by: i64) {
        for s in [&mut self.last_update, &mut self.created, &mut self.person_seen] {
            s.0 = i64::from(s.0).saturating_sub(by).clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32;
        }
    }

    /// The voxel as [`RECORD_BYTES`] little-endian bytes (a saved map).
    pub(super) fn to_record(&self) -> [u8; RECORD_BYTES] {
        let mut out = [0u8; RECORD_BYTES];
        let mut at = 0;
        let mut put = |b: &[u8]| {
            out[at..at + b.len()].copy_from_slice(b);
            at += b.len();
        };
        for q in [self.class_rest[0], self.class_rest[1], self.traversability_log_odds, self.occupancy_log_odds] {
            put(&q.to_le_bytes());
        }
        put(&self.object_hits.to_le_bytes());
        put(&[self.person_hits, self.flags]);
        for s in [self.last_update, self.created, self.person_seen] {
            put(&s.0.to_le_bytes());
        }
        out
    }

    /// Inverse of [`to_record`](Self::to_record); names the first value
    /// outside what fusion under `model` can produce.
    pub(super) fn from_record(b: &[u8; RECORD_BYTES], model: &SensorModel) -> Result<Self, String> {
        let i16_at = |i: usize| i16::from_le_bytes(b[i..i + 2].try_into().expect("2 bytes"));
        let i32_at = |i: usize| MapStamp(i32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes")));
        let (person_hits, flags) = (b[10], b[11]);
        if flags & LEADING_MASK >= NUM_CLASSES as u8
            || flags & !(LEADING_MASK | INTERACTED | PERSON_SEEN | FLAT_MASK | CONTACT) != 0
        {
            return Err(format!("flags {flags:#010b} name no class or unknown bits"));
        }
        let v = Self {
            class_rest: [i16_at(0), i16_at(2)],
            traversability_log_odds: i16_at(4),
            occupancy_log_odds: i16_at(6),
            object_hits: u16::from_le_bytes([b[8], b[9]]),
            person_hits,
            flags,
            last_update: i32_at(12),
            created: i32_at(16),
            person_seen: i32_at(20),
        };
        v.check(model)?;
        Ok(v)
    }

    /// Sets the fused state from full-precision values (a version 1 map).
    pub(super) fn set_state(
        &mut self,
        class_log: [f32; NUM_CLASSES],
        traversability: f32,
        occupancy: f32,
    ) -> Result<(), String> {
        if !class_log.iter().chain([&traversability, &occupancy]).all(|v| v.is_finite()) {
            return Err(format!("values {class_log:?}, {traversability}, {occupancy} must be finite"));
        }
        self.set_class_log(class_log);
        self.traversability_log_odds = encode(traversability);
        self.occupancy_log_odds = encode(occupancy);
        Ok(())
    }

    /// Whether every value lies where fusion under `model` can put it.
    pub(super) fn check(&self, model: &SensorModel) -> Result<(), String> {
        let class_log = self.class_log();
        let floor = (model.class_ratio_floor as f32).ln() - 1e-3;
        if !class_log.iter().all(|l| (floor..=0.0).contains(l)) {
            return Err(format!("class log-probabilities {class_log:?} must lie in [ln(class_ratio_floor), 0]"));
        }
        let t = decode(self.traversability_log_odds);
        let t_bound = logit(1.0 - model.traversability_clamp) as f32 + 1e-3;
        if t.abs() > t_bound {
            return Err(format!("traversability log-odds {t} must lie within ±{t_bound}"));
        }
        let o = decode(self.occupancy_log_odds);
        let (lo, hi) = (logit(model.clamp_min) as f32 - 1e-3, logit(model.clamp_max) as f32 + 1e-3);
        if !(lo.min(0.0)..=hi.max(0.0)).contains(&o) {
            return Err(format!("occupancy log-odds {o} must lie in [{lo}, {hi}]"));
        }
        Ok(())
    }

    /// Unnormalised class log-probabilities, the largest 0.
    fn class_log(&self) -> [f32; NUM_CLASSES] {
        let leading = usize::from(self.flags & LEADING_MASK);
        let mut rest = self.class_rest.iter();
        std::array::from_fn(|c| if c == leading { 0.0 } else { decode(*rest.next().expect("two others")) })
    }

    fn set_class_log(&mut self, l: [f32; NUM_CLASSES]) {
        let leading = SemanticClass::most_probable(&l) as usize;
        let mut rest = (0..NUM_CLASSES).filter(|&c| c != leading).map(|c| encode(l[c]));
        self.class_rest = [rest.next().expect("two others"), rest.next().expect("two others")];
        self.flags = (self.flags & !LEADING_MASK) | leading as u8;
    }

    /// Whether a person was seen here less than `memory` seconds before
    /// the voxel's last update (while the person stands there, and until
    /// the map has seen the place for `memory` seconds without them), or
    /// only ever a person (no class evidence at all).
    pub fn shows_person(&self, memory: f64) -> bool {
        let recent =
            self.person_seen().is_some_and(|t| f64::from(self.last_update.0) - f64::from(t.0) <= memory * 1000.0);
        recent || self.only_person()
    }

    /// Fused class distribution (sums to 1).
    pub fn class_probs(&self) -> [f32; NUM_CLASSES] {
        let e = self.class_log().map(f32::exp);
        let s: f32 = e.iter().sum();
        e.map(|v| v / s)
    }

    /// The most probable class (ties go to the lower channel).
    pub fn class(&self) -> SemanticClass {
        SemanticClass::most_probable(&self.class_log())
    }

    /// Fused traversability probability.
    pub fn traversability(&self) -> f64 {
        sigmoid(f64::from(decode(self.traversability_log_odds)))
    }

    /// Fused occupancy probability.
    pub fn occupancy(&self) -> f64 {
        sigmoid(f64::from(self.occupancy_log_odds()))
    }

    /// Occupancy log-odds.
    pub fn occupancy_log_odds(&self) -> f32 {
        decode(self.occupancy_log_odds)
    }

    /// Bayesian update of the class distribution with one observation:
    /// `log p(c) ← log p(c) + log max(q(c), q_min)`, then shifted so the
    /// maximum is 0 and clamped from below at `log(class_ratio_floor)`.
    pub fn fuse_class(&mut self, observed: &[f32; NUM_CLASSES], model: &SensorModel) {
        let q_min = model.min_observation_prob as f32;
        let mut class_log = self.class_log();
        for (l, q) in class_log.iter_mut().zip(observed) {
            *l += q.max(q_min).ln();
        }
        let max = class_log.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let floor = (model.class_ratio_floor as f32).ln();
        for l in &mut class_log {
            *l = (*l - max).max(floor);
        }
        self.set_class_log(class_log);
    }

    /// Forgets the class and traversability evidence (back to the prior),
    /// keeping occupancy: used when the frames behind it are replayed.
    pub fn reset_semantics(&mut self) {
        self.set_class_log([0.0; NUM_CLASSES]);
        self.traversability_log_odds = 0;
    }

    /// Log-odds update of traversability with an observed probability `p`:
    /// `L ← clamp(L + logit(p), ±logit(1 − c))`.
    pub fn fuse_traversability(&mut self, p: f64, model: &SensorModel) {
        let c = model.traversability_clamp;
        let bound = logit(1.0 - c);
        let l = f64::from(decode(self.traversability_log_odds)) + logit(p.clamp(c, 1.0 - c));
        self.traversability_log_odds = encode(l.clamp(-bound, bound) as f32);
    }

    /// Occupancy update: `L ← clamp(L + logit(p_hit | p_miss), logit(clamp_min), logit(clamp_max))`.
    pub fn fuse_occupancy(&mut self, hit: bool, model: &SensorModel) {
        let delta = logit(if hit { model.prob_hit } else { model.prob_miss });
        let l = f64::from(self.occupancy_log_odds()) + delta;
        self.occupancy_log_odds = encode(l.clamp(logit(model.clamp_min), logit(model.clamp_max)) as f32);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn distribution() -> impl Strategy<Value = [f32; NUM_CLASSES]> {
        prop::array::uniform3(0.0f32..1.0).prop_filter_map("non-zero", |v| {
            let s: f32 = v.iter().sum();
            (s > 1e-3).then(|| v.map(|x| x / s))
        })
    }

    /// The same fusion in f64 without quantisation: what the 16-bit voxel approximates.
    #[derive(Default)]
    struct Exact {
        class_log: [f64; NUM_CLASSES],
        traversability: f64,
        occupancy: f64,
    }

    impl Exact {
        fn fuse(&mut self, observed: &[f32; NUM_CLASSES], t: f64, hit: bool, m: &SensorModel) {
            for (l, q) in self.class_log.iter_mut().zip(observed) {
                *l += f64::from(*q).max(m.min_observation_prob).ln();
            }
            let max = self.class_log.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            for l in &mut self.class_log {
                *l = (*l - max).max(m.class_ratio_floor.ln());
            }
            let c = m.traversability_clamp;
            self.traversability =
                (self.traversability + logit(t.clamp(c, 1.0 - c))).clamp(-logit(1.0 - c), logit(1.0 - c));
            let delta = logit(if hit { m.prob_hit } else { m.prob_miss });
            self.occupancy = (self.occupancy + delta).clamp(logit(m.clamp_min), logit(m.clamp_max));
        }
    }

    proptest! {
        #[test]
        fn fused_classes_stay_normalised_and_clamped(obs in prop::collection::vec(distribution(), 1..60)) {
            let m = SensorModel::default();
            let mut v = Voxel::unobserved(MapStamp(0));
            for o in &obs {
                v.fuse_class(o, &m);
                let p = v.class_probs();
                prop_assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-5);
                let max = p.iter().copied().fold(0.0, f32::max);
                for &q in &p {
                    prop_assert!(q.is_finite());
                    prop_assert!(q >= max * m.class_ratio_floor as f32 * (1.0 - 1e-3), "{:?}", p);
                }
            }
        }

        #[test]
        fn occupancy_and_traversability_stay_clamped(hits in prop::collection::vec(any::<bool>(), 1..100), t in prop::collection::vec(0.0f64..=1.0, 1..100)) {
            let m = SensorModel::default();
            let mut v = Voxel::unobserved(MapStamp(0));
            for &h in &hits { v.fuse_occupancy(h, &m); }
            for &p in &t { v.fuse_traversability(p, &m); }
            prop_assert!(v.occupancy() >= m.clamp_min - 1e-4 && v.occupancy() <= m.clamp_max + 1e-4);
            prop_assert!(v.traversability() >= m.traversability_clamp - 1e-4);
            prop_assert!(v.traversability() <= 1.0 - m.traversability_clamp + 1e-4);
        }

        /// How close the 16-bit voxel stays to exact fusion: over up to 300
        /// updates each probability within 0.01 (the rounding, ±1/4096 in
        /// log space an update, mostly cancels; the clamps stop its drift).
        #[test]
        fn quantised_fusion_stays_within_a_hundredth_of_exact_fusion(
            updates in prop::collection::vec((distribution(), 0.0f64..=1.0, any::<bool>()), 1..300),
        ) {
            let m = SensorModel::default();
            let (mut v, mut exact) = (Voxel::unobserved(MapStamp(0)), Exact::default());
            for (o, t, hit) in &updates {
                v.fuse_class(o, &m);
                v.fuse_traversability(*t, &m);
                v.fuse_occupancy(*hit, &m);
                exact.fuse(o, *t, *hit, &m);
                let e = exact.class_log.map(f64::exp);
                let sum: f64 = e.iter().sum();
                for (q, p) in v.class_probs().iter().zip(e.map(|x| x / sum)) {
                    prop_assert!((f64::from(*q) - p).abs() <= 0.01, "class {:?} against {:?}", v.class_probs(), e);
                }
                prop_assert!((v.traversability() - sigmoid(exact.traversability)).abs() <= 0.01);
                prop_assert!((v.occupancy() - sigmoid(exact.occupancy)).abs() <= 0.01);
            }
        }

        #[test]
        fn records_round_trip(updates in prop::collection::vec((distribution(), 0.0f64..=1.0, any::<bool>(), 0u32..400, 0u32..3), 0..40), stamp in any::<i32>()) {
            let m = SensorModel::default();
            let mut v = Voxel::unobserved(MapStamp(stamp));
            for (i, (o, t, hit, objects, people)) in updates.iter().enumerate() {
                v.fuse_class(o, &m);
                v.fuse_traversability(*t, &m);
                v.fuse_occupancy(*hit, &m);
                v.add_hits(*objects, *people, MapStamp(stamp.wrapping_add(i as i32)));
                if i % 7 == 3 {
                    v.mark_interacted();
                }
                if i % 5 == 2 {
                    v.add_flat_face();
                }
            }
            prop_assert_eq!(Voxel::from_record(&v.to_record(), &m).unwrap(), v);
        }
    }

    #[test]
    fn a_flat_face_counts_from_its_second_frame_and_keeps_the_class() {
        let mut v = Voxel::unobserved(MapStamp(0));
        v.fuse_class(&[0.8, 0.1, 0.1], &SensorModel::default());
        v.add_flat_face();
        assert!(!v.on_flat_face(), "one frame");
        v.add_flat_face();
        assert!(v.on_flat_face());
        for _ in 0..10 {
            v.add_flat_face();
        }
        assert_eq!(v.flat_face_frames(), 3, "saturates in its two bits");
        assert_eq!(FLAT_FACE_MAX, 3);
        assert_eq!(v.class(), SemanticClass::Plant);
        assert!(!v.interacted() && v.person_seen().is_none());
    }

    #[test]
    fn a_voxel_with_its_stamps_is_24_bytes() {
        assert_eq!(std::mem::size_of::<Voxel>(), RECORD_BYTES);
    }

    #[test]
    fn a_confident_voxel_can_change_its_mind() {
        let m = SensorModel::default();
        let mut v = Voxel::unobserved(MapStamp(0));
        for _ in 0..100 {
            v.fuse_class(&[0.1, 0.8, 0.1], &m);
        }
        assert_eq!(v.class(), SemanticClass::ArtificialObject);
        let mut flips = 0;
        while v.class() != SemanticClass::Plant {
            v.fuse_class(&[0.8, 0.1, 0.1], &m);
            flips += 1;
        }
        assert!(flips <= 3, "took {flips} observations");
    }

    #[test]
    fn default_model_is_valid_and_bad_ones_are_named() {
        assert!(SensorModel::default().validate().is_ok());
        let bad = SensorModel { prob_hit: 1.0, ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("prob_hit"));
        let bad = SensorModel { free_threshold: 0.6, ..Default::default() };
        assert!(bad.validate().is_err());
        let bad = SensorModel { class_ratio_floor: 1e-9, ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("class_ratio_floor"));
    }

    #[test]
    fn a_damaged_record_is_named() {
        let m = SensorModel::default();
        let mut r = Voxel::unobserved(MapStamp(0)).to_record();
        r[11] = 3;
        assert!(Voxel::from_record(&r, &m).unwrap_err().contains("flags"));
        let mut r = Voxel::unobserved(MapStamp(0)).to_record();
        r[6..8].copy_from_slice(&i16::MAX.to_le_bytes());
        assert!(Voxel::from_record(&r, &m).unwrap_err().contains("occupancy"));
    }
}
