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
    /// P(occupied | a ray passed through the voxel).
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
        if !(self.clamp_min < self.free_threshold
            && self.free_threshold < self.occupied_threshold
            && self.occupied_threshold < self.clamp_max)
        {
            return Err("need clamp_min < free_threshold < occupied_threshold < clamp_max".into());
        }
        Ok(())
    }
}

/// Bytes of one voxel in a saved map (its key not included).
pub(super) const RECORD_BYTES: usize = 60;

/// The fused state of one voxel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Voxel {
    /// Unnormalised class log-probabilities, shifted so the largest is 0.
    class_log: [f32; NUM_CLASSES],
    traversability_log_odds: f32,
    occupancy_log_odds: f32,
    /// Depth returns that fell in this voxel, over all frames.
    pub hits: u32,
    /// Stamp of the last frame that hit or cleared this voxel, seconds.
    pub last_update: f64,
    /// Stamp of the frame whose return created this voxel, seconds.
    pub created: f64,
    /// Stamp of the touch that marked this voxel, if any.
    pub interacted: Option<f64>,
    /// Stamp of the last frame in which a detected person's return fell here.
    pub person_seen: Option<f64>,
    /// Of `hits`, the returns of a detected person (which carry no class evidence).
    pub person_hits: u32,
}

impl Voxel {
    /// A voxel with no evidence yet: uniform classes, traversability 0.5, occupancy 0.5.
    pub fn unobserved(stamp: f64) -> Self {
        Self {
            class_log: [0.0; NUM_CLASSES],
            traversability_log_odds: 0.0,
            occupancy_log_odds: 0.0,
            hits: 0,
            last_update: stamp,
            created: stamp,
            interacted: None,
            person_seen: None,
            person_hits: 0,
        }
    }

    /// The voxel as [`RECORD_BYTES`] little-endian bytes (a saved map).
    pub(super) fn to_record(&self) -> [u8; RECORD_BYTES] {
        let mut out = [0u8; RECORD_BYTES];
        let none = |t: Option<f64>| t.unwrap_or(f64::NAN);
        let mut at = 0;
        let mut put = |b: &[u8]| {
            out[at..at + b.len()].copy_from_slice(b);
            at += b.len();
        };
        for l in self.class_log {
            put(&l.to_le_bytes());
        }
        put(&self.traversability_log_odds.to_le_bytes());
        put(&self.occupancy_log_odds.to_le_bytes());
        put(&self.hits.to_le_bytes());
        put(&self.person_hits.to_le_bytes());
        for t in [self.last_update, self.created, none(self.interacted), none(self.person_seen)] {
            put(&t.to_le_bytes());
        }
        out
    }

    /// Inverse of [`to_record`](Self::to_record); names the first value
    /// outside what fusion under `model` can produce.
    pub(super) fn from_record(b: &[u8; RECORD_BYTES], model: &SensorModel) -> Result<Self, String> {
        let f32_at = |i: usize| f32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
        let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
        let f64_at = |i: usize| f64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
        let class_log = [f32_at(0), f32_at(4), f32_at(8)];
        let floor = (model.class_ratio_floor as f32).ln() - 1e-3;
        if !class_log.iter().all(|l| l.is_finite() && (floor..=0.0).contains(l)) {
            return Err(format!("class log-probabilities {class_log:?} must lie in [ln(class_ratio_floor), 0]"));
        }
        let (traversability_log_odds, occupancy_log_odds) = (f32_at(12), f32_at(16));
        let t_bound = logit(1.0 - model.traversability_clamp) as f32 + 1e-3;
        if !(traversability_log_odds.is_finite() && traversability_log_odds.abs() <= t_bound) {
            return Err(format!("traversability log-odds {traversability_log_odds} must lie within ±{t_bound}"));
        }
        let (lo, hi) = (logit(model.clamp_min) as f32 - 1e-3, logit(model.clamp_max) as f32 + 1e-3);
        if !(occupancy_log_odds.is_finite() && (lo.min(0.0)..=hi.max(0.0)).contains(&occupancy_log_odds)) {
            return Err(format!("occupancy log-odds {occupancy_log_odds} must lie in [{lo}, {hi}]"));
        }
        let stamp = |name: &str, t: f64, optional: bool| -> Result<Option<f64>, String> {
            match t {
                t if t.is_nan() && optional => Ok(None),
                t if t.is_finite() => Ok(Some(t)),
                t => Err(format!("{name} = {t} must be finite")),
            }
        };
        Ok(Self {
            class_log,
            traversability_log_odds,
            occupancy_log_odds,
            hits: u32_at(20),
            person_hits: u32_at(24),
            last_update: stamp("last_update", f64_at(28), false)?.expect("not optional"),
            created: stamp("created", f64_at(36), false)?.expect("not optional"),
            interacted: stamp("interacted", f64_at(44), true)?,
            person_seen: stamp("person_seen", f64_at(52), true)?,
        })
    }

    /// Whether a person was seen here less than `memory` seconds before
    /// the voxel's last update (while the person stands there, and until
    /// the map has seen the place for `memory` seconds without them), or
    /// only ever a person (no class evidence at all).
    pub fn shows_person(&self, memory: f64) -> bool {
        self.person_seen.is_some_and(|t| self.last_update - t <= memory) || self.hits <= self.person_hits
    }

    /// Fused class distribution (sums to 1).
    pub fn class_probs(&self) -> [f32; NUM_CLASSES] {
        let e = self.class_log.map(f32::exp);
        let s: f32 = e.iter().sum();
        e.map(|v| v / s)
    }

    /// The most probable class (ties go to the lower channel).
    pub fn class(&self) -> SemanticClass {
        SemanticClass::most_probable(&self.class_log)
    }

    /// Fused traversability probability.
    pub fn traversability(&self) -> f64 {
        sigmoid(f64::from(self.traversability_log_odds))
    }

    /// Fused occupancy probability.
    pub fn occupancy(&self) -> f64 {
        sigmoid(f64::from(self.occupancy_log_odds))
    }

    /// Occupancy log-odds.
    pub fn occupancy_log_odds(&self) -> f32 {
        self.occupancy_log_odds
    }

    /// Bayesian update of the class distribution with one observation:
    /// `log p(c) ← log p(c) + log max(q(c), q_min)`, then shifted so the
    /// maximum is 0 and clamped from below at `log(class_ratio_floor)`.
    pub fn fuse_class(&mut self, observed: &[f32; NUM_CLASSES], model: &SensorModel) {
        let q_min = model.min_observation_prob as f32;
        for (l, q) in self.class_log.iter_mut().zip(observed) {
            *l += q.max(q_min).ln();
        }
        let max = self.class_log.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let floor = (model.class_ratio_floor as f32).ln();
        for l in &mut self.class_log {
            *l = (*l - max).max(floor);
        }
    }

    /// Forgets the class and traversability evidence (back to the prior),
    /// keeping occupancy: used when the frames behind it are replayed.
    pub fn reset_semantics(&mut self) {
        self.class_log = [0.0; NUM_CLASSES];
        self.traversability_log_odds = 0.0;
    }

    /// Log-odds update of traversability with an observed probability `p`:
    /// `L ← clamp(L + logit(p), ±logit(1 − c))`.
    pub fn fuse_traversability(&mut self, p: f64, model: &SensorModel) {
        let c = model.traversability_clamp;
        let bound = logit(1.0 - c);
        let l = f64::from(self.traversability_log_odds) + logit(p.clamp(c, 1.0 - c));
        self.traversability_log_odds = l.clamp(-bound, bound) as f32;
    }

    /// Occupancy update: `L ← clamp(L + logit(p_hit | p_miss), logit(clamp_min), logit(clamp_max))`.
    pub fn fuse_occupancy(&mut self, hit: bool, model: &SensorModel) {
        let delta = logit(if hit { model.prob_hit } else { model.prob_miss });
        let l = f64::from(self.occupancy_log_odds) + delta;
        self.occupancy_log_odds = l.clamp(logit(model.clamp_min), logit(model.clamp_max)) as f32;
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

    proptest! {
        #[test]
        fn fused_classes_stay_normalised_and_clamped(obs in prop::collection::vec(distribution(), 1..60)) {
            let m = SensorModel::default();
            let mut v = Voxel::unobserved(0.0);
            for o in &obs {
                v.fuse_class(o, &m);
                let p = v.class_probs();
                prop_assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-5);
                let max = p.iter().copied().fold(0.0, f32::max);
                for &q in &p {
                    prop_assert!(q.is_finite());
                    prop_assert!(q >= max * m.class_ratio_floor as f32 * (1.0 - 1e-4), "{:?}", p);
                }
            }
        }

        #[test]
        fn occupancy_and_traversability_stay_clamped(hits in prop::collection::vec(any::<bool>(), 1..100), t in prop::collection::vec(0.0f64..=1.0, 1..100)) {
            let m = SensorModel::default();
            let mut v = Voxel::unobserved(0.0);
            for &h in &hits { v.fuse_occupancy(h, &m); }
            for &p in &t { v.fuse_traversability(p, &m); }
            prop_assert!(v.occupancy() >= m.clamp_min - 1e-6 && v.occupancy() <= m.clamp_max + 1e-6);
            prop_assert!(v.traversability() >= m.traversability_clamp - 1e-6);
            prop_assert!(v.traversability() <= 1.0 - m.traversability_clamp + 1e-6);
        }
    }

    #[test]
    fn a_confident_voxel_can_change_its_mind() {
        let m = SensorModel::default();
        let mut v = Voxel::unobserved(0.0);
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
    }
}
