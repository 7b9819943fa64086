//! Online refinement: touch frames → masks → imprinting → safety guard →
//! replay. docs/DESIGN.md, "The method as implemented", steps 5–9.
//!
//! The [`Refiner`] owns the cosine head and the keyframe cache. The caller
//! feeds it every frame ([`Refiner::observe`]); while a person touches the
//! blocking plants it marks the touched voxels and collects touch frames
//! ([`Refiner::touch`]); once `frames` of them have a non-empty interaction
//! mask, [`Refiner::refine`] builds the training masks, imprints a row,
//! checks it against the guard and replays the cached keyframes through the
//! new head, so the costmap clears at once.
//!
//! **Masks.** A touch frame's interaction mask marks the depth pixels whose
//! voxel is interacted. The masks of the `frames` touch frames are OR-ed
//! (the robot is stopped, so they share a viewpoint, and OR-ing fills
//! depth holes). [`MaskMode::FalseNegatives`] (default, the paper's stated
//! intent) then removes the pixels the current head already calls plant;
//! [`MaskMode::PredictedPlant`] keeps only those (the other reading).
//!
//! **Guard.** A new row must not turn real obstacles passable. On the
//! cached keyframes it counts the feature pixels *outside* the interaction
//! region (coverage 0) that the row would turn from non-plant into plant.
//! When that share exceeds `guard.max_outside_change`, the row is narrowed
//! with a `min_cos` threshold (the smallest quantile of the masked pixels'
//! cosines that brings the share under the bound), or rejected when no
//! threshold does. Every decision is reported.

use std::collections::HashSet;
use std::path::Path;
use std::time::Instant;

use nalgebra::Point3;

use serde::{Deserialize, Serialize};

use crate::anchors::RowAnchors;
use crate::frame::{Frame, SemanticClass, SemanticImage};
use crate::head::{CosineHead, HeadError, HeadRow, RowOrigin, cosine};
use crate::imprint::{ImprintError, ImprintMethod, ImprintPair, imprint};
use crate::keyframes::{Keyframe, KeyframeCache};
use crate::scene_model::FeatureMap;
use crate::surface::{FlatSurfaceConfig, flat_cells, flat_faces, flat_points, veto_flat};
use crate::touch::{EarlierView, TouchConfig, coverage, mask_of_voxels, without_foreground};
use crate::voxel_map::{VoxelKey, VoxelMap, VoxelMapError};

/// With the hand hiding the touched surface, the refiner waits this many
/// times `frames` frames of touching before it goes on with fewer touch
/// frames ([`Refiner::ready`]).
const HIDDEN_TOUCH_FRAMES: usize = 2;

/// Which pixels of the interaction mask train the new row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskMode {
    /// Interacted pixels the model does *not* call plant: the false negatives.
    #[default]
    FalseNegatives,
    /// Interacted pixels the model already calls plant.
    PredictedPlant,
}

/// The safety guard's bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuardConfig {
    /// Largest share of feature pixels outside the interaction region that a
    /// new row may turn into plant, over the cached keyframes.
    pub max_outside_change: f64,
    /// Largest share of the outside pixels known not to be plant whatever
    /// they look like (flat faces, detected people) that a new row may
    /// turn into plant. The veto already keeps those pixels artificial; a
    /// row that claims them claims what looks like them where no veto
    /// reaches (beyond its range, the rims of faces seen edge-on).
    pub max_known_change: f64,
    /// Try narrowing the row (a `min_cos` threshold) before rejecting it.
    pub narrow: bool,
}

impl Default for GuardConfig {
    fn default() -> Self {
        Self { max_outside_change: 0.15, max_known_change: 0.02, narrow: true }
    }
}

/// How refinement runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefineConfig {
    /// WI-RAP (default) or WI-MAP.
    pub method: ImprintMethod,
    /// Touch frames per imprint (their masks are OR-ed).
    pub frames: usize,
    /// Which reading of the training mask.
    pub mask_mode: MaskMode,
    /// Keyframes cached for replay and for the guard: the latest ones.
    pub keyframes: usize,
    /// Older keyframes kept for replay and the guard, each from another
    /// pose (see [`crate::keyframes`]): what the robot saw on its way to a
    /// blockage, behind the leaves it now faces. 0 (default) keeps none:
    /// measured, the views relabel far more of a blockage after a touch,
    /// and as much more of whatever a row wrongly claims (a bystander in
    /// the campaign; README, "Views from the way in").
    pub replay_views: usize,
    /// Lifting and marking touches.
    pub touch: TouchConfig,
    /// The safety guard.
    pub guard: GuardConfig,
    /// Traversability of an imprinted row (see `head`): the touch showed
    /// the robot may push through these plants.
    pub touched_traversability: f32,
    /// An imprinted row claims a pixel only where its cosine beats every
    /// base row of another class by this much (`HeadRow::min_margin`): the
    /// shipped features put artificial objects within 0.02 of a flowering
    /// imprint while the flowering plants sit 0.04–0.1 above the artificial
    /// prototypes, so the margin keeps boxes and people out. 0 disables it.
    pub min_margin: f32,
    /// Training pixels whose cosine to the closest base row of another
    /// class than plant reaches this are left out of the mask: they look
    /// like the objects the base head was trained on (a box behind the
    /// leaves, a wall), not like a plant it misreads. 1 disables it.
    pub max_rival_cos: f32,
    /// A touch whose training weight is at least this share left out by
    /// `max_rival_cos` is not imprinted at all: what the hand touched looks
    /// mostly like a known object.
    pub max_object_share: f64,
    /// Train only on the latest `frames` cached frames from before the hand
    /// came (pinned when it comes), with each frame's own mask, instead of
    /// the touch frames and the stuck view under their OR-ed mask. The
    /// touch frames show the hand and arm inside the touched voxels, and
    /// colour is registered to depth only to a few pixels, so their masks
    /// carry the person's colours; views from before carry none. Off by
    /// default: measured, it keeps people out of the rows but clears fewer
    /// blockages (README, "The scenario suite").
    pub train_before_touch: bool,
    /// An imprinted row speaks only where a pixel's surface lies within
    /// this many metres of the voxels whose touch taught it (see
    /// [`crate::anchors`]); rows a loaded head brought speak nowhere.
    /// `inf` turns this off: every row speaks everywhere.
    pub anchor_radius: f64,
    /// Flat faces (see [`crate::surface`]): fused as artificial whatever
    /// the head says, and never trained on.
    pub flat_surfaces: FlatSurfaceConfig,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            method: ImprintMethod::Rap,
            frames: 5,
            mask_mode: MaskMode::FalseNegatives,
            keyframes: 10,
            replay_views: 0,
            touch: TouchConfig::default(),
            guard: GuardConfig::default(),
            touched_traversability: 0.9,
            min_margin: 0.0,
            max_rival_cos: 0.94,
            max_object_share: 0.4,
            train_before_touch: false,
            anchor_radius: 2.0,
            flat_surfaces: FlatSurfaceConfig::default(),
        }
    }
}

/// The most touch frames per imprint.
pub const MAX_FRAMES: usize = 100;

/// The most cached keyframes (each about 1 MB at 320x240, one more pinned).
pub const MAX_KEYFRAMES: usize = 1000;

/// The most views from other poses kept for replay (each about 1 MB at 320x240).
pub const MAX_REPLAY_VIEWS: usize = 100;

impl RefineConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), RefineError> {
        self.touch.validate().map_err(RefineError::Config)?;
        // Each keyframe holds about 1 MB at 320x240: the cache must stay bounded.
        if !(1..=MAX_FRAMES).contains(&self.frames) || !(1..=MAX_KEYFRAMES).contains(&self.keyframes) {
            return Err(RefineError::Config(format!(
                "frames = {} must be in 1..={MAX_FRAMES} and keyframes = {} in 1..={MAX_KEYFRAMES}",
                self.frames, self.keyframes
            )));
        }
        if self.replay_views > MAX_REPLAY_VIEWS {
            return Err(RefineError::Config(format!(
                "replay_views = {} must be at most {MAX_REPLAY_VIEWS}",
                self.replay_views
            )));
        }
        if !(0.0..=1.0).contains(&self.touched_traversability) {
            return Err(RefineError::Config(format!(
                "touched_traversability {} must lie in [0, 1]",
                self.touched_traversability
            )));
        }
        if !(self.max_object_share.is_finite() && (0.0..=1.0).contains(&self.max_object_share)) {
            return Err(RefineError::Config(format!("max_object_share {} must lie in [0, 1]", self.max_object_share)));
        }
        if !(self.max_rival_cos.is_finite() && (-1.0..=1.0).contains(&self.max_rival_cos)) {
            return Err(RefineError::Config(format!("max_rival_cos {} must lie in [-1, 1]", self.max_rival_cos)));
        }
        if !(self.min_margin.is_finite() && (0.0..=1.0).contains(&self.min_margin)) {
            return Err(RefineError::Config(format!("min_margin {} must lie in [0, 1]", self.min_margin)));
        }
        if self.anchor_radius.is_nan() || self.anchor_radius <= 0.0 {
            return Err(RefineError::Config(format!(
                "anchor_radius {} must be > 0 metres (inf turns anchoring off)",
                self.anchor_radius
            )));
        }
        self.flat_surfaces.validate().map_err(RefineError::Config)?;
        for (name, g) in
            [("max_outside_change", self.guard.max_outside_change), ("max_known_change", self.guard.max_known_change)]
        {
            if !(g.is_finite() && (0.0..=1.0).contains(&g)) {
                return Err(RefineError::Config(format!("guard.{name} {g} must lie in [0, 1]")));
            }
        }
        Ok(())
    }
}

/// Why refinement failed.
#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    /// A configuration value is out of range.
    #[error("refinement config: {0}")]
    Config(String),
    /// Imprinting failed (empty mask, zero weight, D mismatch).
    #[error(transparent)]
    Imprint(#[from] ImprintError),
    /// The head rejected the row or its file.
    #[error(transparent)]
    Head(#[from] HeadError),
    /// The voxel map rejected a frame.
    #[error(transparent)]
    Map(#[from] VoxelMapError),
    /// Most of the training weight looks like an object the base head knows
    /// (see `RefineConfig::max_rival_cos`, `max_object_share`) or lies on a
    /// flat face (see [`crate::surface`]): the touch was not on a misread plant.
    #[error(
        "the touched pixels look like a known non-plant object or lie on a flat face (median cosine {median_cos:.3}, {:.0} % of the weight on flat faces)",
        flat_share * 100.0
    )]
    LooksLikeObject {
        /// Median cosine of the left-out pixels to the closest non-plant base row.
        median_cos: f32,
        /// Share of the training weight that lay on flat faces.
        flat_share: f64,
    },
    /// No frame shows the touched voxels without the hand: with
    /// `train_before_touch`, no cached frame from before the hand came;
    /// otherwise the hand and arm hid them in every touch frame and the
    /// view when the robot got stuck does not show them either.
    #[error("no frame shows the touched voxels without the hand")]
    NoCleanView,
    /// Not enough touch frames yet.
    #[error("{have} touch frames with an interaction mask, {need} needed")]
    NotReady {
        /// Collected.
        have: usize,
        /// Needed.
        need: usize,
    },
}

/// What the guard decided about a new row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GuardDecision {
    /// Within the bound as imprinted.
    Accepted {
        /// Share of outside pixels turned into plant.
        outside_change: f64,
    },
    /// Narrowed by a `min_cos` threshold.
    Narrowed {
        /// The threshold.
        min_cos: f32,
        /// Share before narrowing.
        before: f64,
        /// Share after.
        after: f64,
    },
    /// Not added.
    Rejected {
        /// Share of outside pixels it would have turned into plant.
        outside_change: f64,
    },
}

impl std::fmt::Display for GuardDecision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GuardDecision::Accepted { outside_change } => {
                write!(f, "accepted ({:.1} % of outside pixels become plant)", outside_change * 100.0)
            }
            GuardDecision::Narrowed { min_cos, before, after } => write!(
                f,
                "narrowed to cos >= {min_cos:.3} ({:.1} % -> {:.1} % of outside pixels become plant)",
                before * 100.0,
                after * 100.0
            ),
            GuardDecision::Rejected { outside_change } => {
                write!(f, "rejected ({:.1} % of outside pixels would become plant)", outside_change * 100.0)
            }
        }
    }
}

/// What one refinement did.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineReport {
    /// WI-RAP or WI-MAP.
    pub method: ImprintMethod,
    /// Touch frames used.
    pub frames: usize,
    /// Depth pixels in the OR-ed interaction mask.
    pub interaction_pixels: usize,
    /// Sum of the training masks' weights at feature resolution, all frames.
    pub training_weight: f64,
    /// Median over the training pixels of their cosine to the closest base
    /// row of another class than plant: how much the touched surface looks
    /// like what the base head knows not to be plant.
    pub base_rival_cos: f32,
    /// The guard's decision.
    pub guard: GuardDecision,
    /// Index of the new row (`None` when rejected).
    pub row: Option<usize>,
    /// Keyframes replayed.
    pub replayed_frames: usize,
    /// Voxels whose semantics were rebuilt.
    pub replayed_voxels: usize,
    /// Building masks and imprinting, milliseconds.
    pub imprint_ms: f64,
    /// The guard, milliseconds.
    pub guard_ms: f64,
    /// Replay, milliseconds.
    pub replay_ms: f64,
    /// The OR-ed interaction mask (depth resolution), `(width, height, values)`.
    pub interaction_mask: (u32, u32, Vec<f32>),
    /// The last touch frame's training mask (feature resolution), `(width, height, weights)`.
    pub training_mask: (u32, u32, Vec<f32>),
}

struct TouchFrame {
    keyframe: Keyframe,
    mask: Vec<bool>,
}

/// What [`Refiner::touch`] saw in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TouchFrameReport {
    /// Voxels this frame's touch marked.
    pub marked: usize,
    /// Depth pixels in the voxels touched since the last refinement, in this frame.
    pub mask_pixels: usize,
}

/// The online refinement state: the head, the cache, the touch frames.
pub struct Refiner {
    config: RefineConfig,
    head: CosineHead,
    cache: KeyframeCache,
    touches: Vec<TouchFrame>,
    /// Frames whose hand marked voxels since the last refinement, with an
    /// interaction mask or not (the hand and arm may hide all of it).
    hand_frames: usize,
    /// The voxels touched since the last refinement: one touch's masks
    /// never mix in what an earlier touch (a box, say) marked.
    touched: HashSet<VoxelKey>,
    /// With `train_before_touch`: the cached frames from before the first
    /// hand since the last refinement came, oldest first.
    before: Vec<Keyframe>,
    /// When the touching hand was first seen: frames from before it show
    /// the touched surface without the hand ([`without_foreground`]).
    hand_since: Option<f64>,
    /// Where each imprinted row may speak.
    anchors: RowAnchors,
}

impl std::fmt::Debug for Refiner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Refiner")
            .field("config", &self.config)
            .field("rows", &self.head.rows().len())
            .field("keyframes", &self.cache.len())
            .field("touch_frames", &self.touches.len())
            .field("touched_voxels", &self.touched.len())
            .finish()
    }
}

/// `mask` without the pixels within
/// [`PERSON_MARGIN_PX`](crate::keyframes::PERSON_MARGIN_PX) of a person in `k`.
fn without_people(mask: &[bool], k: &Keyframe) -> Vec<bool> {
    if k.people.is_none() {
        return mask.to_vec();
    }
    let w = k.depth.width();
    mask.iter().enumerate().map(|(i, &x)| x && k.person_near(i as u32 % w, i as u32 / w) != Some(true)).collect()
}

/// A pixel whose fused traversability is below this is not passable
/// (the plant layer's default `traversable_threshold`).
const PASSABLE: f32 = 0.5;

/// The training mask `M` of one frame (docs/DESIGN.md, method step 6): the interaction
/// mask (`width × height`, the depth image's size) brought to feature
/// resolution by area, keeping per `mode` only the feature pixels `head`
/// does not call plant (false negatives) or only those it does. With the
/// network's `traversability` per feature pixel, a plant pixel below
/// [`PASSABLE`] counts as not plant: the touch says it may be pushed
/// through, which is what it still lacks.
pub fn training_mask(
    head: &CosineHead,
    features: &FeatureMap,
    traversability: Option<&[f32]>,
    interaction: &[bool],
    size: (u32, u32),
    mode: MaskMode,
) -> Vec<f32> {
    training_mask_where(head, features, traversability, interaction, size, mode, |_, _| true)
}

/// [`training_mask`] with imprinted rows taking part as `speaks(pixel, row)`
/// says (see [`crate::anchors`]): what the head calls plant is what it
/// calls plant there.
pub fn training_mask_where(
    head: &CosineHead,
    features: &FeatureMap,
    traversability: Option<&[f32]>,
    interaction: &[bool],
    (width, height): (u32, u32),
    mode: MaskMode,
    speaks: impl Fn(usize, usize) -> bool,
) -> Vec<f32> {
    let stride = (width / features.width()).max(1);
    let mut m = coverage(interaction, width, height, stride);
    for (i, (w, x)) in m.iter_mut().zip(features.pixels()).enumerate() {
        let p = head.predict_where(x, |r| speaks(i, r));
        let passable = |t: f32| (1.0 - p.traversability_mass) * t + p.traversability_sum >= PASSABLE;
        let plant = p.is_plant() && traversability.is_none_or(|t| passable(t[i]));
        let keep = match mode {
            MaskMode::FalseNegatives => !plant,
            MaskMode::PredictedPlant => plant,
        };
        if !keep {
            *w = 0.0;
        }
    }
    m
}

fn stride_of(k: &Keyframe) -> u32 {
    (k.depth.width() / k.output.features.width()).max(1)
}

impl Refiner {
    /// A refiner over a base (or previously refined) head.
    pub fn new(head: CosineHead, config: RefineConfig) -> Result<Self, RefineError> {
        config.validate()?;
        Ok(Self {
            config,
            anchors: RowAnchors::new(config.anchor_radius),
            head,
            cache: KeyframeCache::with_views(config.keyframes, config.replay_views),
            touches: Vec::new(),
            hand_frames: 0,
            touched: HashSet::new(),
            before: Vec::new(),
            hand_since: None,
        })
    }

    /// The current head.
    pub fn head(&self) -> &CosineHead {
        &self.head
    }

    /// The configuration.
    pub fn config(&self) -> &RefineConfig {
        &self.config
    }

    /// The keyframe cache.
    pub fn cache(&self) -> &KeyframeCache {
        &self.cache
    }

    /// Where each imprinted row may speak.
    pub fn anchors(&self) -> &RowAnchors {
        &self.anchors
    }

    /// The semantic image of a keyframe under the current head, each
    /// imprinted row speaking only near its anchors, flat faces artificial.
    pub fn semantics(&self, k: &Keyframe) -> Result<SemanticImage, HeadError> {
        self.semantics_with(k, &self.flat_cells(k))
    }

    fn semantics_with(&self, k: &Keyframe, flat: &[bool]) -> Result<SemanticImage, HeadError> {
        let mut s = self.anchors.semantic_image(&self.head, k)?;
        veto_flat(&mut s, flat, self.config.flat_surfaces.confidence);
        Ok(s)
    }

    /// Per feature pixel of a keyframe, whether it is known not to be plant
    /// whatever it looks like: on a flat face, or near a detected person.
    fn known_not_plant(&self, k: &Keyframe) -> Vec<bool> {
        let mut known = self.flat_cells(k);
        if let Some(people) = &k.people {
            let stride = stride_of(k);
            let cov = coverage(people, k.depth.width(), k.depth.height(), stride);
            for (n, c) in known.iter_mut().zip(cov) {
                *n |= c > 0.0;
            }
        }
        known
    }

    /// Per feature pixel of a keyframe, whether it lies on a flat face.
    pub fn flat_cells(&self, k: &Keyframe) -> Vec<bool> {
        flat_cells(k, &self.config.flat_surfaces)
    }

    /// The winning row per feature pixel of a keyframe, as in
    /// [`semantics`](Self::semantics).
    pub fn winning_rows(&self, k: &Keyframe) -> Result<Vec<u16>, HeadError> {
        self.anchors.winning_rows(&self.head, k)
    }

    /// The frame the voxel map fuses for a keyframe.
    pub fn frame_for(&self, k: &Keyframe) -> Result<Frame, HeadError> {
        self.frame_with(k, &self.flat_cells(k))
    }

    fn frame_with(&self, k: &Keyframe, flat: &[bool]) -> Result<Frame, HeadError> {
        Ok(Frame {
            depth: k.depth.clone(),
            intrinsics: k.intrinsics,
            t_map_camera: k.t_map_camera,
            semantics: self.semantics_with(k, flat)?,
            stamp: k.stamp,
            people: k.people.clone(),
        })
    }

    /// Caches a frame for replay and returns the frame to fuse, with the
    /// map points of its feature pixels on flat faces (for
    /// [`VoxelMap::add_flat_faces`] once it is fused); a frame whose parts
    /// disagree (sizes, pose, stamp) is an error and not cached.
    pub fn observe(&mut self, k: Keyframe) -> Result<(Frame, Vec<Point3<f64>>), HeadError> {
        let (flat, cores) = flat_faces(&k, &self.config.flat_surfaces);
        let frame = self.frame_with(&k, &flat)?;
        frame.validate()?;
        // Voxels count only their faces' cores: a leaf resting against a box
        // lies within the rims' tolerance of the face.
        let points = flat_points(&k, &cores);
        self.cache.push(k);
        Ok((frame, points))
    }

    /// A frame with the touching hand and the voxels it touches (chosen
    /// by the caller, e.g. [`crate::touch::HandReach::voxels`] of what the
    /// map held before the hand came): marks them interacted, then keeps
    /// the frame as a touch frame when the voxels touched since the last
    /// refinement show in it.
    pub fn touch(&mut self, map: &mut VoxelMap, keys: &[VoxelKey], k: &Keyframe) -> TouchFrameReport {
        for &key in keys {
            if let Some(v) = map.get_mut(key) {
                v.mark_interacted();
            }
            self.touched.insert(key);
        }
        self.hand_frames += usize::from(!keys.is_empty());
        let mask = mask_of_voxels(map, &self.touched, &k.depth, &k.intrinsics, &k.t_map_camera);
        // The touched voxels hold the hand on the plant too: keep only what
        // the views from before the hand came (the latest few, and the
        // pinned stuck view once) saw there already.
        let mut before: Vec<&Keyframe> =
            self.hand_since.map_or(Vec::new(), |since| self.latest_before(since).collect());
        if let Some(p) = self.cache.pinned().filter(|p| self.hand_since.is_some_and(|s| p.stamp < s))
            && !before.iter().any(|f| std::ptr::eq(*f, p))
        {
            before.push(p);
        }
        let views: Vec<EarlierView<'_>> = before
            .iter()
            .map(|f| EarlierView { depth: &f.depth, intrinsics: &f.intrinsics, t_map_camera: &f.t_map_camera })
            .collect();
        let mask = without_foreground(&mask, &k.depth, &k.intrinsics, &k.t_map_camera, &views, &self.config.touch);
        let mask_pixels = mask.iter().filter(|m| **m).count();
        if mask_pixels > 0 {
            self.touches.push(TouchFrame { keyframe: k.clone(), mask });
            if self.touches.len() > self.config.frames {
                self.touches.remove(0);
            }
        }
        TouchFrameReport { marked: keys.len(), mask_pixels }
    }

    /// Keeps the latest cached frame for every later replay (see
    /// [`KeyframeCache::pin_latest`]): the navigator pins the view in which
    /// the robot got stuck.
    pub fn pin_latest(&mut self) {
        self.cache.pin_latest();
    }

    /// The touching hand was first seen at `since`: with
    /// `train_before_touch`, keeps the latest `frames` cached frames from
    /// before then for training (once per refinement).
    pub fn hand_arrived(&mut self, since: f64) {
        self.hand_since = Some(since);
        if self.config.train_before_touch && self.before.is_empty() {
            let mut before: Vec<Keyframe> = self.latest_before(since).cloned().collect();
            before.reverse();
            self.before = before;
        }
    }

    /// The latest `frames` cached frames from before `since`, newest first:
    /// views without the hand that came then.
    fn latest_before(&self, since: f64) -> impl Iterator<Item = &Keyframe> {
        self.cache.frames().rev().filter(move |k| k.stamp < since).take(self.config.frames)
    }

    /// Forgets the touch frames and touched voxels collected so far.
    pub fn forget_touches(&mut self) {
        self.hand_since = None;
        self.touches.clear();
        self.hand_frames = 0;
        self.touched.clear();
        self.before.clear();
    }

    /// Replaces the head (same D), forgets collected touch frames and
    /// replays the cache through the new head.
    pub fn replace_head(&mut self, head: CosineHead, map: &mut VoxelMap) -> Result<(), RefineError> {
        self.head.check_dim(head.dim())?;
        self.anchors = RowAnchors::new(self.config.anchor_radius);
        self.head = head;
        self.forget_touches();
        self.replay(map)?;
        Ok(())
    }

    /// Whether enough touch frames are collected to refine.
    ///
    /// When the hand hides the touched surface in most frames (the person
    /// stands between the camera and the plant), the refiner goes on with
    /// what it has after twice as many frames of touching: the touch
    /// frames that show some of it, and the view from when the robot got
    /// stuck.
    pub fn ready(&self) -> bool {
        self.touches.len() >= self.config.frames || self.hand_frames >= HIDDEN_TOUCH_FRAMES * self.config.frames
    }

    /// Imprints a row from the touch frames, guards it, replays the cache
    /// into `map`. The touch frames are used up either way.
    pub fn refine(&mut self, map: &mut VoxelMap) -> Result<RefineReport, RefineError> {
        if !self.ready() {
            return Err(RefineError::NotReady { have: self.touches.len(), need: self.config.frames });
        }
        let clock = Instant::now();
        let mut touches = std::mem::take(&mut self.touches);
        self.hand_frames = 0;
        let touched = std::mem::take(&mut self.touched);
        let before = std::mem::take(&mut self.before);
        let mask_in = |k: &Keyframe| mask_of_voxels(map, &touched, &k.depth, &k.intrinsics, &k.t_map_camera);
        let own_masks = self.config.train_before_touch;
        if own_masks {
            touches = before.into_iter().map(|k| TouchFrame { mask: mask_in(&k), keyframe: k }).collect();
            touches.retain(|t| t.mask.iter().any(|m| *m));
            if touches.is_empty() {
                return Err(RefineError::NoCleanView);
            }
        } else if let Some(k) = self.cache.pinned() {
            // The view before the person came shows what the hand now hides.
            let mask = mask_in(k);
            if mask.iter().any(|m| *m) {
                touches.insert(0, TouchFrame { keyframe: k.clone(), mask });
            }
        }
        if touches.is_empty() {
            return Err(RefineError::NoCleanView);
        }
        let mut union = touches[0].mask.clone();
        for t in &touches[1..] {
            if t.mask.len() == union.len() {
                for (u, m) in union.iter_mut().zip(&t.mask) {
                    *u |= *m;
                }
            }
        }
        let interaction_pixels = union.iter().filter(|m| **m).count();
        // Per training pixel, its cosine to the closest non-plant base row:
        // the ones left out and the ones kept.
        let (mut left_out, mut kept, mut left_weight): (Vec<f32>, Vec<f32>, f64) = (Vec::new(), Vec::new(), 0.0);
        let mut flat_weight = 0.0;
        let masks: Vec<Vec<f32>> = touches
            .iter()
            .map(|t| {
                let k = &t.keyframe;
                let (w, h) = (k.depth.width(), k.depth.height());
                let o = &k.output;
                let mut m = training_mask_where(
                    &self.head,
                    &o.features,
                    Some(&o.traversability),
                    &without_people(if own_masks { &t.mask } else { &union }, k),
                    (w, h),
                    self.config.mask_mode,
                    self.anchors.speaker(k),
                );
                // Pixels on a flat face, or that look like the objects the
                // base head knows, are left out: a touch on them is a touch
                // on an object, not on a plant the head misreads.
                let flat = self.flat_cells(k);
                for ((w, x), flat) in m.iter_mut().zip(o.features.pixels()).zip(flat).filter(|((w, _), _)| **w > 0.0) {
                    let c = self.head.rival_cos(x, SemanticClass::Plant);
                    if flat || c >= self.config.max_rival_cos {
                        left_weight += f64::from(*w);
                        flat_weight += if flat { f64::from(*w) } else { 0.0 };
                        *w = 0.0;
                        left_out.push(c);
                    } else {
                        kept.push(c);
                    }
                }
                m
            })
            .collect();
        let training_weight: f64 = masks.iter().flatten().map(|w| f64::from(*w)).sum();
        // Mostly a known kind of object (a crate's face): the rest is its
        // fringe, not a plant the base head misreads.
        if !left_out.is_empty() && left_weight >= self.config.max_object_share * (left_weight + training_weight) {
            left_out.sort_by(|a, b| a.total_cmp(b));
            let median_cos = left_out[left_out.len() / 2];
            return Err(RefineError::LooksLikeObject {
                median_cos,
                flat_share: flat_weight / (left_weight + training_weight),
            });
        }
        kept.sort_by(|a, b| a.total_cmp(b));
        let base_rival_cos = kept.get(kept.len() / 2).copied().unwrap_or(-1.0);
        let last = &touches[touches.len() - 1].keyframe;
        let interaction_mask =
            (last.depth.width(), last.depth.height(), union.iter().map(|m| f32::from(u8::from(*m))).collect());
        let training_mask =
            (last.output.features.width(), last.output.features.height(), masks.last().cloned().unwrap_or_default());
        let pairs: Vec<ImprintPair> = touches
            .iter()
            .zip(&masks)
            .map(|(t, m)| ImprintPair { features: &t.keyframe.output.features, mask: m })
            .collect();
        let weight = imprint(self.config.method, &pairs)?;
        self.head.check_dim(weight.len())?;
        let imprint_ms = clock.elapsed().as_secs_f64() * 1e3;

        let clock = Instant::now();
        let masked_cos: Vec<f32> = pairs
            .iter()
            .flat_map(|p| p.features.pixels().zip(p.mask).filter(|(_, m)| **m > 0.0).map(|(x, _)| cosine(&weight, x)))
            .collect();
        let mut new_row = HeadRow {
            min_margin: (self.config.min_margin > 0.0).then_some(self.config.min_margin),
            traversability: Some(self.config.touched_traversability),
            note: format!("{} from {} touch frames", self.config.method.name(), touches.len()),
            ..HeadRow::new(SemanticClass::Plant, RowOrigin::Imprinted, weight)
        };
        let guard = self.guard(map, &touched, &new_row, masked_cos);
        let guard_ms = clock.elapsed().as_secs_f64() * 1e3;

        let row = match guard {
            GuardDecision::Rejected { .. } => None,
            GuardDecision::Accepted { .. } | GuardDecision::Narrowed { .. } => {
                new_row.min_cos =
                    if let GuardDecision::Narrowed { min_cos, .. } = guard { Some(min_cos) } else { None };
                let row = self.head.push_row(new_row)?;
                // In key order: anchoring keeps the first point per cell,
                // and a hash set's order differs from process to process.
                let mut keys: Vec<VoxelKey> = touched.iter().copied().collect();
                keys.sort_unstable();
                self.anchors.anchor(row, keys.into_iter().map(|key| map.centre_of(key)));
                Some(row)
            }
        };
        let clock = Instant::now();
        let replayed_voxels = if row.is_some() { self.replay(map)? } else { 0 };
        Ok(RefineReport {
            method: self.config.method,
            frames: touches.len(),
            interaction_pixels,
            training_weight,
            base_rival_cos,
            guard,
            row,
            replayed_frames: if row.is_some() { self.cache.len() } else { 0 },
            replayed_voxels,
            imprint_ms,
            guard_ms,
            replay_ms: clock.elapsed().as_secs_f64() * 1e3,
            interaction_mask,
            training_mask,
        })
    }

    /// Share of outside pixels the row turns into plant, for each threshold.
    fn guard(
        &self,
        map: &VoxelMap,
        touched: &HashSet<VoxelKey>,
        row: &HeadRow,
        mut masked_cos: Vec<f32>,
    ) -> GuardDecision {
        let bound = self.config.guard.max_outside_change;
        let weight = &row.weight;
        // The head with the row as it would be added (margin included).
        let mut candidate = self.head.clone();
        let Ok(new_row) = candidate.push_row(row.clone()) else {
            return GuardDecision::Rejected { outside_change: 1.0 };
        };
        // Per outside pixel that is not plant now and that the row would
        // turn plant: its cosine, and whether the pixel is known not to be
        // plant whatever it looks like (a flat face, a detected person).
        let mut flips: Vec<(f32, bool)> = Vec::new();
        let (mut outside, mut known) = (0usize, 0usize);
        for k in self.cache.frames() {
            let mask = mask_of_voxels(map, touched, &k.depth, &k.intrinsics, &k.t_map_camera);
            let stride = stride_of(k);
            let cov = coverage(&mask, k.depth.width(), k.depth.height(), stride);
            let known_not_plant = self.known_not_plant(k);
            let speaks = self.anchors.speaker(k);
            for (i, (x, c)) in k.output.features.pixels().zip(&cov).enumerate() {
                if *c > 0.0 {
                    continue;
                }
                outside += 1;
                known += usize::from(known_not_plant[i]);
                // What the map is told now; the new row is judged as if it
                // spoke everywhere, not only within its anchor radius:
                // measured, judging it where it will speak accepts rows
                // the stricter test narrows and lets more of a box near
                // the touch turn plant (two_overgrown_ends: box 0.6 % ->
                // 4.1 %) for no goal gained on the first 60 campaign bays.
                let now = self.head.predict_where(x, |r| speaks(i, r));
                if now.is_plant() {
                    continue;
                }
                if candidate.predict_where(x, |r| r == new_row || speaks(i, r)).is_plant() {
                    flips.push((cosine(weight, x), known_not_plant[i]));
                }
            }
        }
        let known_bound = self.config.guard.max_known_change;
        let share = |t: f32| flips.iter().filter(|(c, _)| *c >= t).count() as f64 / outside.max(1) as f64;
        let known_share = |t: f32| flips.iter().filter(|(c, k)| *k && *c >= t).count() as f64 / known.max(1) as f64;
        let within = |t: f32| share(t) <= bound && known_share(t) <= known_bound;
        let before = share(-1.0);
        if within(-1.0) {
            return GuardDecision::Accepted { outside_change: before };
        }
        if self.config.guard.narrow && !masked_cos.is_empty() {
            masked_cos.sort_by(|a, b| a.total_cmp(b));
            for q in 1..10 {
                let t = masked_cos[masked_cos.len() * q / 10];
                if within(t) {
                    return GuardDecision::Narrowed { min_cos: t, before, after: share(t) };
                }
            }
        }
        GuardDecision::Rejected { outside_change: before }
    }

    /// Re-fuses every cached keyframe's semantics under the current head.
    pub fn replay(&self, map: &mut VoxelMap) -> Result<usize, RefineError> {
        let frames: Vec<Frame> = self.cache.frames().map(|k| self.frame_for(k)).collect::<Result<_, _>>()?;
        Ok(map.replay_semantics(&frames)?)
    }

    /// Removes the last imprinted row and replays; `false` when there was none.
    pub fn undo(&mut self, map: &mut VoxelMap) -> Result<bool, RefineError> {
        if self.head.pop_imprinted().is_none() {
            return Ok(false);
        }
        self.anchors.truncate(self.head.rows().len());
        self.replay(map)?;
        Ok(true)
    }

    /// Saves the head atomically (reload it with [`CosineHead::load`]).
    pub fn save_head(&self, path: &Path) -> Result<(), RefineError> {
        Ok(self.head.save(path)?)
    }
}
