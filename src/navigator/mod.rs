//! The navigation loop as one component: frames in, a costmap, a plan and
//! typed events out. See `docs/DESIGN.md` ("The navigator").
//!
//! A [`Navigator`] owns the voxel map, the layered costmap (known
//! structure, plant layer, inflation), the planner, stuck detection (no
//! path, or no progress while driving) and, when it has a head, the
//! [`Refiner`] with its keyframe cache. A driver (the simulator, the ROS 2
//! node, a robot's own stack) feeds it what the robot has:
//!
//! 1. the base pose and time ([`Navigator::set_base_pose`]) and a goal
//!    ([`Navigator::set_goal`]);
//! 2. each camera frame: RGB-D through a [`SceneModel`]
//!    ([`Navigator::observe_rgbd`]), the model's output already computed
//!    ([`Navigator::observe_output`]), or class probabilities from
//!    elsewhere ([`Navigator::observe_semantics`]);
//! 3. [`Navigator::plan`] after each frame: the plan, and [`NavEvent::Stuck`]
//!    / [`NavEvent::Unstuck`] when the way closes or opens;
//! 4. [`Navigator::check_progress`] with the commanded speed and turn rate;
//! 5. hand keypoints while a person touches what blocks the way
//!    ([`Navigator::hand`]): after enough touch frames the head is refined,
//!    the cached keyframes replayed and the costmap updated at once
//!    ([`NavEvent::Refined`]), or the touch is ignored with the reason
//!    ([`NavEvent::TouchIgnored`]).
//!
//! Explicit requests: [`Navigator::undo_refinement`], [`Navigator::reset`],
//! [`Navigator::save_head`], [`Navigator::load_head`].

mod config;
mod movers;

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Point2, Point3};
use parry3d_f64::bounding_volume::Aabb;

pub use config::{CostmapConfig, NavigatorConfig, PlanningConfig, RobotShape};

use crate::camera::{DepthImage, PinholeIntrinsics};
use crate::costmap::{
    CellBounds, CellEvidence, Costmap2D, CostmapGeometry, FREE_SPACE, InflationLayer, LETHAL_OBSTACLE, LayeredCostmap,
    NO_INFORMATION, OccupancyGridData, PlantLayer, StaticLayer,
};
use crate::frame::Frame;
use crate::head::{CosineHead, HeadError, RowOrigin};
use crate::imprint::ImprintError;
use crate::keyframes::Keyframe;
use crate::log_sink::{EventLevel, LogSink, NullSink};
use crate::planner::{PlanError, PlanOutcome, Planner};
use crate::progress::{ProgressChecker, ProgressError};
use crate::refine::{RefineError, RefineReport, Refiner};
use crate::scene_model::{RgbImage, SceneModel, SceneModelError};
use crate::touch::{HandKeypoint, HandReach};
use crate::voxel_map::{VoxelMap, VoxelMapError};
use movers::{Hold, MoverWatch};
use rustc_hash::{FxHashMap, FxHashSet};

/// Commanded speeds at or below this, m/s, are "not driving": the progress
/// checker waits instead of counting (waiting at a blockage is not stuck).
pub const DRIVING_SPEED: f64 = 0.05;

/// Commanded turn rates above this, rad/s, are driving too: a turn on the
/// spot that a corner against an obstacle blocks is no progress.
pub const TURNING_RATE: f64 = 0.1;

/// Blocking voxels are counted in this height band above the ground, metres.
const BLOCKER_BAND: (f64, f64) = (-0.25, 2.0);

/// Hand keypoints further apart than this start a new touch, seconds.
const HAND_GAP_S: f64 = 1.0;

/// A hand this far from where its touch began starts a new touch, metres:
/// a helper who walks from one plant to the next within [`HAND_GAP_S`]
/// touches another plant, and what the robot saw of it meanwhile (it
/// turned to face the new blockage) was there before this hand came.
/// Wider than the jumps of a lifted keypoint that lands on the arm or on
/// what lies behind (0.4 m seen in `campaign_1_00027`).
const HAND_MOVE_M: f64 = 0.6;

/// A contact's stamp lies at most this far from the last frame's, seconds.
const CONTACT_STAMP_WINDOW_S: f64 = 5.0;

/// A robot this far from where it got stuck faces a new blockage, metres.
const NEW_BLOCKAGE_DISTANCE: f64 = 0.5;

/// A plan longer than the rest of the path the robot was on by more than
/// this is a detour, metres.
const DETOUR_M: f64 = 1.0;

/// Cells that moved in covering less than this are not waited for,
/// square metres: a person's foot alone covers more (4 cells at 5 cm),
/// and a leaf's edge seen over floor from closer often covers one or two.
const MIN_MOVER_AREA_M2: f64 = 0.01 - 1e-9;

/// Artificial voxels in a cell this close to a cell where a person is
/// (in x and in y, cell centre to cell centre: a square of cells) are
/// their fringe, metres: a detector's mask misses a few pixels of a body's
/// outline (and the depth camera's registration shifts them), and the head
/// calls what it misses artificial.
pub const PERSON_FRINGE_M: f64 = 0.1;

/// Artificial voxels in a cell this close (as [`PERSON_FRINGE_M`]) to a
/// cell holding an object's foot, a flat face or a contact (not the
/// surveyed structure: plants grow from its pots) are taken for the same
/// object, metres: a pot's or a box's side above its foot, a
/// face's rim the flat test cannot reach. A touch there would be on the
/// object, so they are never named (leaves draped over the object stay
/// lethal too: the evidence is unclear).
pub const OBJECT_FRINGE_M: f64 = 0.1;

/// How far ahead of the robot's front a no-progress report looks, metres.
const LOOKAHEAD: f64 = 0.2;

/// What went wrong; every variant keeps its source.
#[derive(Debug, thiserror::Error)]
pub enum NavigatorError {
    /// A setting is out of range.
    #[error("{field}: {message}")]
    Config {
        /// The setting, as a path (`costmap.resolution`).
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The known-structure grid does not fit the costmap.
    #[error("known structure: {0}")]
    KnownStructure(String),
    /// A head was needed (refinement, features) but none was given.
    #[error("this navigator has no head: give one with Navigator::with_head")]
    NoHead,
    /// The scene model rejected an image.
    #[error(transparent)]
    Model(#[from] SceneModelError),
    /// The head rejected features or a file.
    #[error(transparent)]
    Head(#[from] HeadError),
    /// The voxel map rejected a frame.
    #[error(transparent)]
    Map(#[from] VoxelMapError),
    /// Refinement failed.
    #[error(transparent)]
    Refine(#[from] RefineError),
    /// The planner failed (the robot or the goal off the map).
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// A pose or time was not finite.
    #[error(transparent)]
    Progress(#[from] ProgressError),
    /// A saved voxel map could not be read or written.
    #[error(transparent)]
    MapFile(#[from] crate::voxel_map::MapFileError),
    /// A saved voxel map was made with other mapping settings.
    #[error("saved map: {0}")]
    MapSettings(String),
    /// `plan` was called before a goal or a base pose was set.
    #[error("no {0} yet: call set_{0} first")]
    NotReady(&'static str),
    /// A pose, goal or stamp is out of range.
    #[error("{0}")]
    Input(String),
}

/// The robot's base in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasePose {
    /// Position, metres.
    pub position: Point2<f64>,
    /// Heading, radians (x forward).
    pub yaw: f64,
}

/// One RGB-D frame as a robot has it.
#[derive(Debug, Clone)]
pub struct SensorFrame {
    /// Colour.
    pub rgb: RgbImage,
    /// Depth registered to the colour image, metres.
    pub depth: DepthImage,
    /// Intrinsics of both.
    pub intrinsics: PinholeIntrinsics,
    /// The camera's optical frame in the map frame.
    pub t_map_camera: Isometry3<f64>,
    /// Capture time, seconds.
    pub stamp: f64,
    /// Per pixel, whether a person detector sees a person there (`None`
    /// without one); see [`Keyframe::people`].
    pub people: Option<Vec<bool>>,
}

/// Why the robot is stuck.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StuckReason {
    /// The planner finds no path to the goal.
    NoPath,
    /// Motion is commanded but the robot makes no progress.
    NoProgress,
}

/// Why one blocking cell is lethal, from the voxels in its column.
/// Serialised with its variant as `kind` in snake case, e.g.
/// `{"kind": "artificial", "voxels": 12}`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BlockingCause {
    /// The surveyed structure (row pots, stems, pipes): no touch changes it.
    KnownStructure,
    /// Never observed; the planner may not enter unknown cells.
    Unobserved,
    /// Occupied voxels the head calls an artificial object.
    Artificial {
        /// How many.
        voxels: usize,
    },
    /// Plant voxels whose fused traversability is below the threshold.
    UntraversablePlant {
        /// How many.
        voxels: usize,
        /// The lowest fused traversability among them.
        traversability: f64,
    },
    /// A touch here taught nothing safe already: the voxels the person
    /// touched stayed what they were (the refinement was rejected, or the
    /// touch showed no plant), so asking again cannot help.
    TouchRefused {
        /// Lethal voxels in the column.
        voxels: usize,
    },
    /// The foot of an object in the floor layer (a pot or a box under the
    /// leaves, `CellEvidence::floor_object`): a hand never marks the floor
    /// layer, so no touch changes it.
    ObjectAtFloor {
        /// How many voxels.
        voxels: usize,
    },
    /// Where the robot's body met something rigid ([`Navigator::contact`]):
    /// lethal for good, so no touch changes it.
    Contact {
        /// Voxels marked by contact.
        voxels: usize,
    },
    /// Not lethal itself: the inflation around lethal cells nearby.
    Inflation,
    /// A person the detector sees (or saw less than
    /// `plant_layer.person_memory_s` ago): never to be touched.
    Person {
        /// Voxels where the person was seen.
        voxels: usize,
    },
    /// The face of something made (a box, a wall; see [`crate::surface`]):
    /// lethal whatever the head calls it, so no touch changes it.
    FlatFace {
        /// Voxels on the face.
        voxels: usize,
    },
    /// Voxels the head calls artificial in a cell within [`PERSON_FRINGE_M`]
    /// (in x and y) of a cell where a person is: the fringe of their body, where the
    /// detector's mask falls short of it. Never named for touching.
    BesidePerson {
        /// Voxels called artificial.
        voxels: usize,
    },
    /// Voxels the head calls artificial in a cell within [`OBJECT_FRINGE_M`]
    /// of a cell holding an object's foot, a flat face or a contact: most
    /// likely the same object. Never named for touching.
    BesideObject {
        /// Voxels called artificial.
        voxels: usize,
    },
}

impl BlockingCause {
    /// Whether a person's touch can make the cell passable: only cells
    /// lethal because of how the head labels what the map holds.
    pub fn touchable(&self) -> bool {
        matches!(self, BlockingCause::Artificial { .. } | BlockingCause::UntraversablePlant { .. })
    }

    /// Whether a person makes the cell lethal (in it, or their fringe
    /// beside it): a fresh view changes it once they leave.
    pub fn by_person(&self) -> bool {
        matches!(self, BlockingCause::Person { .. } | BlockingCause::BesidePerson { .. })
    }
}

impl std::fmt::Display for BlockingCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BlockingCause::KnownStructure => write!(f, "known structure"),
            BlockingCause::Unobserved => write!(f, "unobserved"),
            BlockingCause::Artificial { voxels } => write!(f, "{voxels} voxels called artificial"),
            BlockingCause::UntraversablePlant { voxels, traversability } => {
                write!(f, "{voxels} plant voxels with traversability down to {traversability:.2}")
            }
            BlockingCause::TouchRefused { voxels } => write!(f, "{voxels} voxels a touch did not free"),
            BlockingCause::ObjectAtFloor { voxels } => write!(f, "{voxels} floor-level voxels called artificial"),
            BlockingCause::Contact { voxels } => write!(f, "{voxels} voxels where the robot met something rigid"),
            BlockingCause::Inflation => write!(f, "inflation of lethal cells nearby"),
            BlockingCause::Person { voxels } => write!(f, "{voxels} voxels where a person is"),
            BlockingCause::FlatFace { voxels } => write!(f, "{voxels} voxels on a flat face"),
            BlockingCause::BesidePerson { voxels } => write!(f, "{voxels} voxels called artificial beside a person"),
            BlockingCause::BesideObject { voxels } => write!(f, "{voxels} voxels called artificial beside an object"),
        }
    }
}

/// The cells of `g` within `k` cells of `(i, j)` in x and in y (a square,
/// clipped to the grid), each with its offset from `(i, j)`.
fn cells_around(
    g: &CostmapGeometry,
    (i, j): (u32, u32),
    k: i64,
) -> impl Iterator<Item = ((u32, u32), (i64, i64))> + '_ {
    (-k..=k).flat_map(move |di| (-k..=k).map(move |dj| (di, dj))).filter_map(move |(di, dj)| {
        let (ii, jj) = (i64::from(i) + di, i64::from(j) + dj);
        let inside = ii >= 0 && jj >= 0 && ii < i64::from(g.width) && jj < i64::from(g.height);
        inside.then_some(((ii as u32, jj as u32), (di, dj)))
    })
}

/// The cells of the grid within `k` cells of `(i, j)`: the disc, not the square.
fn cells_within(g: &CostmapGeometry, c: (u32, u32), k: i64) -> impl Iterator<Item = (u32, u32)> + '_ {
    cells_around(g, c, k).filter(move |(_, (di, dj))| di * di + dj * dj <= k * k).map(|(n, _)| n)
}

/// What blocks the way.
#[derive(Debug, Clone, PartialEq)]
pub struct StuckReport {
    /// The navigator's time, seconds.
    pub time: f64,
    /// The trigger.
    pub reason: StuckReason,
    /// Costmap cells that block the way.
    pub blocking_cells: Vec<(u32, u32)>,
    /// Their centres `[x, y]`, metres.
    pub blocking_points: Vec<[f64; 2]>,
    /// Occupied voxels in the blocking cells' columns.
    pub blocking_voxels: usize,
    /// Why each blocking cell is lethal (aligned with `blocking_cells`).
    pub causes: Vec<BlockingCause>,
}

impl StuckReport {
    /// The blocking cells' centres a person's touch can free: what the
    /// robot asks to have touched.
    pub fn touch_points(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        self.blocking_points.iter().zip(&self.causes).filter(|(_, c)| c.touchable()).map(|(p, _)| *p)
    }

    /// The blocking cells' centres a fresh view can change: those a touch
    /// can free (the hand must be seen) and those lethal by a person (who
    /// may have left; only a look at the place forgets them, see
    /// [`crate::voxel_map::VoxelMap::integrate`]). What a blocked robot
    /// turns to face.
    pub fn look_points(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        let looks = |c: &BlockingCause| c.touchable() || c.by_person();
        self.blocking_points.iter().zip(&self.causes).filter(move |(_, c)| looks(c)).map(|(p, _)| *p)
    }
}

/// Why a hand keypoint taught nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TouchIgnoredReason {
    /// The navigator has no head to refine.
    NoHead,
    /// No cached keyframe within `hand_tolerance_s` of the keypoint's stamp.
    NoFrame,
    /// The keypoint is not confident, outside the image, or has no valid
    /// depth around it.
    NoHandDepth,
    /// Every touched pixel is plant already: nothing to learn.
    AlreadyPlant,
    /// The robot has not been stuck since the way was last open: a touch
    /// teaches only about what blocks the way.
    NotBlocked,
    /// Nothing the map held before the hand was first seen lies within the
    /// touch radius of the hand: a touch in the air (the hand and arm
    /// themselves never count).
    NothingTouched,
    /// Everything the hand touched is the surveyed structure (pots,
    /// stems, pipes), which no touch can make passable.
    KnownStructure,
    /// Most of the touched pixels look like an object the base head knows
    /// not to be plant: nothing is imprinted.
    LooksLikeObject,
    /// With `refine.train_before_touch`: no cached frame from before the
    /// hand came shows the touched voxels, so nothing is imprinted.
    NoCleanView,
}

impl TouchIgnoredReason {
    /// Whether the touch ended a refinement attempt that added no row (its
    /// touch frames are used up and the stuck state is open again, so a
    /// driver plans at once, as after [`NavEvent::Refined`]).
    pub fn ended_an_attempt(self) -> bool {
        matches!(
            self,
            TouchIgnoredReason::AlreadyPlant | TouchIgnoredReason::LooksLikeObject | TouchIgnoredReason::NoCleanView
        )
    }
}

/// One refinement attempt and what it did to the costmap.
#[derive(Debug, Clone, PartialEq)]
pub struct Refinement {
    /// The refiner's report (a `row` of `None`: the guard rejected it).
    pub report: RefineReport,
    /// Lethal cells the replay made passable at once.
    pub cells_cleared: usize,
    /// Whether a path to the goal exists at once.
    pub path_open: bool,
}

/// What the navigator has to say.
#[derive(Debug, Clone, PartialEq)]
pub enum NavEvent {
    /// The way is blocked; ask for help with these cells.
    Stuck(StuckReport),
    /// A path exists again.
    Unstuck {
        /// The navigator's time, seconds.
        time: f64,
        /// The path's length, metres.
        path_length: f64,
    },
    /// A refinement attempt.
    Refined(Box<Refinement>),
    /// A hand keypoint that taught nothing.
    TouchIgnored {
        /// The keypoint's stamp.
        stamp: f64,
        /// Why.
        reason: TouchIgnoredReason,
    },
    /// The robot's body met something rigid ([`Navigator::contact`]).
    Contact {
        /// The contact's stamp, seconds.
        stamp: f64,
        /// Where, map frame.
        at: Point3<f64>,
        /// The cost its cell had before (`None` off the costmap): a
        /// passable cost means the map had it wrong.
        cell_was: Option<u8>,
    },
    /// Something moved into the path (bare floor seen there turned
    /// lethal): the robot holds still and watches it for up to
    /// `planner.wait_for_movers_s` before it detours or reports stuck.
    Waiting {
        /// The navigator's time, seconds.
        time: f64,
        /// Centres of the cells it waits for, metres.
        cells: Vec<[f64; 2]>,
        /// The longest it waits, seconds: the plan says `hold` until they
        /// clear or this has passed.
        wait_s: f64,
    },
    /// A frame the navigator could not use; the map is unchanged.
    FrameDropped {
        /// The frame's stamp.
        stamp: f64,
        /// Why, from the error.
        reason: String,
    },
}

/// What one frame did.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameUpdate {
    /// Costmap cells recomputed.
    pub changed: CellBounds,
    /// Fusing into the voxel map, milliseconds.
    pub fuse_ms: f64,
    /// Updating the costmap, milliseconds.
    pub costmap_ms: f64,
    /// [`NavEvent::FrameDropped`] when the frame was refused.
    pub events: Vec<NavEvent>,
}

/// The planner's answer and the events it caused.
#[derive(Debug, Clone, PartialEq)]
pub struct Planned {
    /// Path or blockage.
    pub outcome: PlanOutcome,
    /// [`NavEvent::Stuck`], [`NavEvent::Unstuck`] or [`NavEvent::Waiting`]
    /// when the state changed.
    pub events: Vec<NavEvent>,
    /// Planning, milliseconds.
    pub plan_ms: f64,
    /// The robot should hold still: something moved into the path it was
    /// on (`outcome` is the detour or blockage it would take otherwise).
    pub hold: bool,
}

/// The whole loop for one robot.
pub struct Navigator<'s> {
    config: NavigatorConfig,
    map: VoxelMap,
    costmap: LayeredCostmap,
    structure: Option<OccupancyGridData>,
    fixed: Option<Costmap2D>,
    planner: Planner,
    progress: ProgressChecker,
    refiner: Option<Refiner>,
    head_out: Option<PathBuf>,
    sink: Box<dyn LogSink + 's>,
    goal: Option<Point2<f64>>,
    base: Option<(BasePose, f64)>,
    stuck: Option<StuckReason>,
    /// When and where the robot got stuck after the way was last open.
    blocked_since: Option<(f64, Point2<f64>)>,
    /// The first and the latest stamp of the hand keypoints seen without a
    /// gap at one place, and where the first was: what the map held before
    /// the first is what the hand touches.
    hand_seen: Option<(f64, f64, Point3<f64>)>,
    /// The cells of the last stuck report that a touch can free (none: no
    /// touch could help).
    named: Vec<(u32, u32)>,
    /// The last stuck report's cells lethal by a person or beside one: once
    /// one is a cell a touch can free (they left), the robot says so.
    by_people: Vec<(u32, u32)>,
    /// When the last stuck report was raised.
    reported_at: Option<f64>,
    /// What the plant layer finds in each cell asked since the last
    /// costmap update: a cause looks at the cells around it, and a plan
    /// asks for many causes.
    evidence: RefCell<FxHashMap<(u32, u32), CellEvidence>>,
    path: Option<crate::planner::Path>,
    last_stamp: Option<f64>,
    /// Cells that moved into the way (see `movers`).
    movers: MoverWatch,
    /// Holding still for cells that moved into the path.
    hold: Option<Hold>,
    /// Cells already waited for: a mover that stays is an obstacle.
    waited: FxHashSet<(u32, u32)>,
}

impl std::fmt::Debug for Navigator<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Navigator")
            .field("config", &self.config)
            .field("voxels", &self.map.len())
            .field("refiner", &self.refiner)
            .field("goal", &self.goal)
            .field("stuck", &self.stuck)
            .finish_non_exhaustive()
    }
}

fn build_costmap(
    config: &NavigatorConfig,
    structure: Option<&OccupancyGridData>,
) -> Result<(LayeredCostmap, Option<Costmap2D>), NavigatorError> {
    // `config` is validated (Navigator::new): the layers take it as it is.
    let geometry = config.geometry()?;
    let mut costmap = LayeredCostmap::new(geometry);
    if let Some(grid) = structure {
        check_structure(grid, &geometry)?;
        costmap.add_layer(StaticLayer::new(grid.clone()));
    }
    let inflation = config.inflation();
    costmap.add_layer(PlantLayer::new(config.costmap.plant_layer)).add_layer(InflationLayer::new(inflation));
    // The known structure alone, inflated: what the blocker search may not blame.
    let fixed = structure.map(|grid| {
        let mut f = LayeredCostmap::new(geometry);
        f.add_layer(StaticLayer::new(grid.clone())).add_layer(InflationLayer::new(inflation));
        f.update_without_map();
        f.master().clone()
    });
    Ok((costmap, fixed))
}

fn check_structure(grid: &OccupancyGridData, g: &CostmapGeometry) -> Result<(), NavigatorError> {
    if grid.geometry != *g {
        return Err(NavigatorError::KnownStructure(format!(
            "its geometry {:?} differs from the costmap's {g:?}",
            grid.geometry
        )));
    }
    if grid.data.len() != g.len() {
        return Err(NavigatorError::KnownStructure(format!("{} cells for a {} cell grid", grid.data.len(), g.len())));
    }
    Ok(())
}

impl<'s> Navigator<'s> {
    /// A navigator without a head (frames come with class probabilities,
    /// [`observe_semantics`](Self::observe_semantics)) or known structure.
    pub fn new(config: NavigatorConfig) -> Result<Self, NavigatorError> {
        config.validate()?;
        let (costmap, fixed) = build_costmap(&config, None)?;
        Ok(Self {
            map: VoxelMap::new(config.voxel_map())?,
            costmap,
            structure: None,
            fixed,
            planner: Planner::try_new(config.planner_config())?,
            progress: ProgressChecker::new(config.progress)?,
            refiner: None,
            head_out: None,
            sink: Box::new(NullSink),
            goal: None,
            base: None,
            stuck: None,
            blocked_since: None,
            hand_seen: None,
            named: Vec::new(),
            by_people: Vec::new(),
            reported_at: None,
            evidence: RefCell::default(),
            path: None,
            last_stamp: None,
            movers: MoverWatch::default(),
            hold: None,
            waited: FxHashSet::default(),
            config,
        })
    }

    /// With a cosine head: frames may come as features, and touches refine it.
    pub fn with_head(mut self, head: CosineHead) -> Result<Self, NavigatorError> {
        self.refiner = Some(Refiner::new(head, self.config.refine)?);
        Ok(self)
    }

    /// With the greenhouse's surveyed structure (row pots, stems, pipes) as
    /// a static layer; same geometry as the costmap. A stuck report then
    /// names only what perception added, never a row of pots.
    pub fn with_known_structure(mut self, grid: OccupancyGridData) -> Result<Self, NavigatorError> {
        let (costmap, fixed) = build_costmap(&self.config, Some(&grid))?;
        (self.costmap, self.fixed, self.structure) = (costmap, fixed, Some(grid));
        Ok(self)
    }

    /// Reports every stage to `sink` (e.g. plantnav-rerun's).
    pub fn with_sink(mut self, sink: impl LogSink + 's) -> Self {
        self.sink = Box::new(sink);
        self
    }

    /// Replaces the sink.
    pub fn set_sink(&mut self, sink: impl LogSink + 's) {
        self.sink = Box::new(sink);
    }

    /// Saves the head here (atomically) after every refinement or undo.
    pub fn with_head_output(mut self, path: impl Into<PathBuf>) -> Self {
        self.head_out = Some(path.into());
        self
    }

    /// The settings.
    pub fn config(&self) -> &NavigatorConfig {
        &self.config
    }

    /// The voxel map.
    pub fn voxel_map(&self) -> &VoxelMap {
        &self.map
    }

    /// The combined costmap.
    pub fn costmap(&self) -> &Costmap2D {
        self.costmap.master()
    }

    /// The known structure, inflated, when one was given.
    pub fn fixed_structure(&self) -> Option<&Costmap2D> {
        self.fixed.as_ref()
    }

    /// The current head (with imprinted rows), when there is one.
    pub fn head(&self) -> Option<&CosineHead> {
        self.refiner.as_ref().map(Refiner::head)
    }

    /// The refiner (head, keyframe cache), when there is a head.
    pub fn refiner(&self) -> Option<&Refiner> {
        self.refiner.as_ref()
    }

    /// The last planned path the robot takes (`None` while blocked, and
    /// while it holds for something that moved in: [`Planned::hold`]).
    pub fn path(&self) -> Option<&crate::planner::Path> {
        self.path.as_ref()
    }

    /// Why the robot is stuck now, if it is.
    pub fn stuck(&self) -> Option<StuckReason> {
        self.stuck
    }

    /// The goal.
    pub fn goal(&self) -> Option<Point2<f64>> {
        self.goal
    }

    /// The sink, for a driver's own stages (camera, images, timings).
    pub fn sink(&mut self) -> &mut dyn LogSink {
        self.sink.as_mut()
    }

    /// A new goal (map frame, metres): inside the costmap. Clears the stuck
    /// state and the progress baseline.
    pub fn set_goal(&mut self, goal: Point2<f64>) -> Result<(), NavigatorError> {
        if self.costmap().geometry().world_to_cell(goal.x, goal.y).is_none() {
            return Err(NavigatorError::Input(format!("goal ({}, {}) is not inside the costmap", goal.x, goal.y)));
        }
        self.goal = Some(goal);
        (self.stuck, self.blocked_since) = (None, None);
        // The path to the old goal is no route the robot takes now.
        (self.path, self.hold) = (None, None);
        self.progress.reset();
        Ok(())
    }

    /// Where the robot's base is at `time` (seconds, the frames' clock).
    pub fn set_base_pose(&mut self, pose: BasePose, time: f64) -> Result<(), NavigatorError> {
        if !(pose.position.x.is_finite() && pose.position.y.is_finite() && pose.yaw.is_finite() && time.is_finite()) {
            return Err(NavigatorError::Input(format!("base pose {pose:?} at {time} s is not finite")));
        }
        self.base = Some((pose, time));
        self.sink.robot(&base_isometry(&pose), self.config.robot.footprint);
        Ok(())
    }

    /// One RGB-D frame through `model` and the head.
    pub fn observe_rgbd(
        &mut self,
        model: &mut dyn SceneModel,
        frame: SensorFrame,
    ) -> Result<FrameUpdate, NavigatorError> {
        let head = self.head().ok_or(NavigatorError::NoHead)?;
        head.check_dim(model.feature_dim())?;
        let output = match model.infer(&frame.rgb) {
            Ok(o) => o,
            Err(e) => return Ok(dropped(frame.stamp, &e)),
        };
        let SensorFrame { depth, intrinsics, t_map_camera, stamp, people, .. } = frame;
        self.observe_output(Keyframe { output, depth, intrinsics, t_map_camera, stamp, people })
    }

    /// One frame whose scene-model output is already computed: labelled by
    /// the head, cached for replay, fused.
    pub fn observe_output(&mut self, keyframe: Keyframe) -> Result<FrameUpdate, NavigatorError> {
        let stamp = keyframe.stamp;
        if let Some(reason) = self.stale(stamp) {
            return Ok(dropped(stamp, &reason));
        }
        if let Some(p) = keyframe.people.as_ref().filter(|p| p.len() != keyframe.depth.data().len()) {
            let (w, h) = (keyframe.depth.width(), keyframe.depth.height());
            return Ok(dropped(stamp, &format!("people mask of {} pixels for a {w}x{h} depth image", p.len())));
        }
        let refiner = self.refiner.as_mut().ok_or(NavigatorError::NoHead)?;
        let head = refiner.head();
        if head.imprinted_rows() > 0 {
            let rows = head.rows();
            let won: Vec<bool> = refiner
                .winning_rows(&keyframe)?
                .iter()
                .map(|&r| rows[r as usize].origin == RowOrigin::Imprinted)
                .collect();
            let (w, h) = (keyframe.output.features.width(), keyframe.output.features.height());
            self.sink.imprinted_pixels(w, h, &won);
        }
        // Labels, validates and caches it; a frame whose parts disagree is not cached.
        let (frame, flat) = match refiner.observe(keyframe) {
            Ok(f) => f,
            Err(e) => return Ok(dropped(stamp, &e)),
        };
        self.integrate(frame, &flat)
    }

    /// One frame with class probabilities from elsewhere (another model, an
    /// oracle); nothing is cached for refinement.
    pub fn observe_semantics(&mut self, frame: Frame) -> Result<FrameUpdate, NavigatorError> {
        if let Some(reason) = self.stale(frame.stamp) {
            return Ok(dropped(frame.stamp, &reason));
        }
        // The map validates the frame; a refused one comes back dropped.
        self.integrate(frame, &[])
    }

    fn stale(&self, stamp: f64) -> Option<String> {
        match self.last_stamp {
            _ if !stamp.is_finite() => Some(format!("stamp {stamp} is not finite")),
            Some(last) if stamp < last => Some(format!("stamp {stamp} is older than the last frame's {last}")),
            _ => None,
        }
    }

    /// Fuses `frame`, then counts the flat faces it saw at `flat` (map points).
    fn integrate(&mut self, frame: Frame, flat: &[Point3<f64>]) -> Result<FrameUpdate, NavigatorError> {
        self.sink.semantics(&frame.semantics);
        let clock = Instant::now();
        if let Err(e) = self.map.integrate(&frame) {
            return Ok(dropped(frame.stamp, &e));
        }
        self.map.add_flat_faces(flat);
        self.last_stamp = Some(frame.stamp);
        let fuse_ms = ms(clock);
        let clock = Instant::now();
        let changed = self.update_costmap();
        Ok(FrameUpdate { changed, fuse_ms, costmap_ms: ms(clock), events: Vec::new() })
    }

    /// Drains the map's changed columns into the costmap and the sink.
    fn update_costmap(&mut self) -> CellBounds {
        let columns = self.map.take_dirty_columns();
        let changed = self.costmap.update_columns(&self.map, &columns);
        self.movers.update(self.costmap.master(), &changed, self.last_stamp.unwrap_or(0.0));
        self.sink.voxels(&self.map, &columns);
        self.sink.costmap(self.costmap.master());
        self.evidence.borrow_mut().clear();
        changed
    }

    /// What the plant layer finds in cell `(i, j)` (see `evidence`).
    fn evidence(&self, i: u32, j: u32) -> CellEvidence {
        if let Some(e) = self.evidence.borrow().get(&(i, j)) {
            return e.clone();
        }
        let layer = PlantLayer::new(self.config.costmap.plant_layer);
        let e = layer.explain_cell(&self.map, self.costmap().geometry(), i, j);
        self.evidence.borrow_mut().insert((i, j), e.clone());
        e
    }

    fn base(&self) -> Result<(BasePose, f64), NavigatorError> {
        self.base.ok_or(NavigatorError::NotReady("base_pose"))
    }

    /// Plans from the base pose to the goal without touching the stuck
    /// state or the sink (a query; [`plan`](Self::plan) is the loop's step).
    pub fn plan_outcome(&self) -> Result<PlanOutcome, NavigatorError> {
        self.goal.ok_or(NavigatorError::NotReady("goal"))?;
        self.plan_from(self.base()?.0.position)
    }

    /// Plans from `position` to the goal: a query, like [`plan_outcome`](Self::plan_outcome).
    pub fn plan_from(&self, position: Point2<f64>) -> Result<PlanOutcome, NavigatorError> {
        let goal = self.goal.ok_or(NavigatorError::NotReady("goal"))?;
        let from = (position.x, position.y);
        Ok(self.planner.plan_with_fixed(self.costmap.master(), self.fixed.as_ref(), from, (goal.x, goal.y))?)
    }

    /// Plans from the base pose to the goal. The first blockage raises
    /// [`NavEvent::Stuck`] (no path); the first path after it
    /// [`NavEvent::Unstuck`].
    pub fn plan(&mut self) -> Result<Planned, NavigatorError> {
        let clock = Instant::now();
        let outcome = self.plan_outcome()?;
        let plan_ms = ms(clock);
        let (base, time) = self.base()?;
        let mut events = Vec::new();
        if let Some(waiting) = self.hold_for_movers(&outcome, &base, time) {
            events.extend(waiting);
            return Ok(Planned { outcome, events, plan_ms, hold: true });
        }
        match &outcome {
            PlanOutcome::Path(p) => {
                self.sink.path(&p.waypoints);
                // A blockage ends once the robot drives away from it.
                if self.blocked_since.is_some_and(|(_, at)| (base.position - at).norm() > NEW_BLOCKAGE_DISTANCE) {
                    self.blocked_since = None;
                }
                if self.stuck == Some(StuckReason::NoPath) {
                    self.stuck = None;
                    events.push(NavEvent::Unstuck { time, path_length: p.length });
                }
                self.path = Some(p.clone());
            }
            PlanOutcome::Blocked(b) => {
                self.path = None;
                // Every cell the last report named for touching is free of
                // lethal voxels now (a refinement's row reads them as plant
                // as the robot keeps looking), yet the way is still closed:
                // what blocks it now was never named.
                let master = self.costmap.master();
                let stale = self.stuck.is_some()
                    && !self.named.is_empty()
                    && self.named.iter().all(|&(i, j)| master.cost(i, j) != LETHAL_OBSTACLE);
                let helpless = self.named.is_empty();
                // A person who stood in the way left: what they hid or
                // stood beside may be for a touch now. Someone walking off
                // uncovers cells frame by frame; one report per
                // `person_memory_s` gathers them.
                let memory = self.config.costmap.plant_layer.person_memory_s;
                let left = self.stuck.is_some()
                    && self.reported_at.is_none_or(|at| time - at >= memory)
                    && self
                        .by_people
                        .iter()
                        .any(|&(i, j)| b.blocking_cells.contains(&(i, j)) && self.blocking_cause(i, j).touchable());
                let cells = if self.stuck.is_none() || helpless || stale || left {
                    self.touchable_blockage(&b.blocking_cells)?
                } else {
                    b.blocking_cells.clone()
                };
                // Reported stuck with nothing a touch could free (a person
                // in the way, say): say so again once a touch can help.
                let again = self.stuck.is_some()
                    && (stale || left || helpless && cells.iter().any(|&(i, j)| self.blocking_cause(i, j).touchable()));
                if self.stuck.is_none() || again {
                    events.push(self.raise_stuck(StuckReason::NoPath, &cells, time));
                }
            }
        }
        Ok(Planned { outcome, events, plan_ms, hold: false })
    }

    /// Whether to hold still rather than take `outcome`: `Some` (with
    /// [`NavEvent::Waiting`] when the hold begins) while cells that moved
    /// in recently lie within the inscribed radius of the rest of the path
    /// the robot was on and `outcome` is a blockage or a detour, for at
    /// most `planner.wait_for_movers_s`.
    fn hold_for_movers(&mut self, outcome: &PlanOutcome, base: &BasePose, time: f64) -> Option<Vec<NavEvent>> {
        let wait = self.config.planner.wait_for_movers_s;
        let was_on = self.hold.as_ref().map(|h| &h.path).or(self.path.as_ref()).filter(|_| wait > 0.0)?;
        let master = self.costmap.master();
        // A cell waited for that is no longer lethal may be waited for again.
        self.waited.retain(|&(i, j)| master.cost(i, j) == LETHAL_OBSTACLE);
        let (from, left) = movers::ahead_of(was_on, (base.position.x, base.position.y));
        let detour = match outcome {
            PlanOutcome::Path(p) => p.length > left + DETOUR_M,
            PlanOutcome::Blocked(_) => true,
        };
        let g = *master.geometry();
        let k = (self.config.inflation().inscribed_radius / g.resolution).ceil() as i64;
        let mut cells = FxHashSet::default();
        if detour {
            for &c in &was_on.cells[from.min(was_on.cells.len())..] {
                for n in cells_within(&g, c, k) {
                    if master.cost(n.0, n.1) == LETHAL_OBSTACLE
                        && !self.waited.contains(&n)
                        && self.movers.moved_in_recently(n, time, wait)
                    {
                        cells.insert(n);
                    }
                }
            }
        }
        let too_small = (cells.len() as f64) * g.resolution * g.resolution < MIN_MOVER_AREA_M2;
        match &mut self.hold {
            Some(h) if too_small || time - h.since >= wait => {
                // The hold ends, whatever ended it (the cells cleared, the
                // way round got short, or the wait ran out): what is still
                // lethal of what it waited for is in the way, and is not
                // waited for again.
                self.waited.extend(h.cells.drain().chain(cells));
                self.hold = None;
                None
            }
            None if too_small => None,
            Some(h) => {
                h.cells.extend(cells);
                Some(Vec::new())
            }
            None => {
                // Not holding, so the path the robot was on is `self.path`.
                let path = self.path.take()?;
                let centres = cells.iter().map(|&(i, j)| g.cell_centre(i, j).into()).collect();
                let text =
                    format!("t {time:.1} s: {} cells moved into the path; waiting up to {wait:.0} s", cells.len());
                self.sink.event(EventLevel::Info, &text);
                self.hold = Some(Hold { since: time, path, cells });
                Some(vec![NavEvent::Waiting { time, cells: centres, wait_s: wait }])
            }
        }
    }

    fn forget_movers(&mut self) {
        self.movers.clear();
        self.hold = None;
        self.waited.clear();
    }

    /// The blocking cells to report for a blockage of `cells`. The planner
    /// blames the cheapest set of lethal cells, and that set may hold cells
    /// no touch changes (the foot of a hidden object, cells a touch already
    /// failed on) while another way is closed only by what a touch can
    /// free. Those cells (with the robot's radius around them) are closed
    /// to the blocker search, which runs again, up to [`BLOCKAGE_ROUNDS`]
    /// times; the first blockage a touch can help with is reported, else
    /// the planner's own. Cells beside an object or a person stay open to
    /// the search: they are what the head says of a fringe, which a fresh
    /// view may read otherwise (closing them cost the suite's
    /// `deep_overgrowth` its goal, its floor-level leaves being "objects").
    fn touchable_blockage(&self, cells: &[(u32, u32)]) -> Result<Vec<(u32, u32)>, NavigatorError> {
        let untouchable = |c: &[(u32, u32)]| -> Vec<(u32, u32)> {
            c.iter()
                .copied()
                .filter(|&(i, j)| {
                    matches!(
                        self.blocking_cause(i, j),
                        BlockingCause::ObjectAtFloor { .. }
                            | BlockingCause::TouchRefused { .. }
                            | BlockingCause::FlatFace { .. }
                            | BlockingCause::Contact { .. }
                    )
                })
                .collect()
        };
        let mut closing = untouchable(cells);
        if closing.is_empty() {
            return Ok(cells.to_vec());
        }
        let g = *self.costmap.master().geometry();
        let mut hard = self.fixed.clone().unwrap_or_else(|| Costmap2D::new(g, FREE_SPACE));
        let k = (self.config.robot.circumscribed_radius() / g.resolution).ceil() as i64;
        let ((base, _), goal) = (self.base()?, self.goal.ok_or(NavigatorError::NotReady("goal"))?);
        for _ in 0..BLOCKAGE_ROUNDS {
            for &(i, j) in &closing {
                for (ii, jj) in cells_within(&g, (i, j), k) {
                    hard.set_cost(ii, jj, LETHAL_OBSTACLE);
                }
            }
            let from = (base.position.x, base.position.y);
            let Ok(PlanOutcome::Blocked(b)) =
                self.planner.plan_with_fixed(self.costmap.master(), Some(&hard), from, (goal.x, goal.y))
            else {
                break;
            };
            if b.blocking_cells.iter().any(|&(i, j)| self.blocking_cause(i, j).touchable()) {
                return Ok(b.blocking_cells);
            }
            closing = untouchable(&b.blocking_cells);
            if closing.is_empty() {
                break;
            }
        }
        Ok(cells.to_vec())
    }

    /// Called with the speed (m/s) and turn rate (rad/s) the controller
    /// commands: while driving faster than [`DRIVING_SPEED`] or turning
    /// faster than [`TURNING_RATE`] without leaving the progress radius or
    /// turning past its angle for the allowed time, raises
    /// [`NavEvent::Stuck`] (no progress) naming the costly cells under and
    /// just ahead of the robot's front.
    pub fn check_progress(
        &mut self,
        commanded_speed: f64,
        commanded_turn: f64,
    ) -> Result<Option<NavEvent>, NavigatorError> {
        let (base, time) = self.base()?;
        let driving = commanded_speed.abs() > DRIVING_SPEED || commanded_turn.abs() > TURNING_RATE;
        if !driving || self.stuck.is_some() {
            self.progress.reset();
            return Ok(None);
        }
        if self.progress.check(base.position, base.yaw, time)? {
            return Ok(None);
        }
        self.progress.reset();
        let cells = self.cells_in_front(&base);
        Ok(Some(self.raise_stuck(StuckReason::NoProgress, &cells, time)))
    }

    fn raise_stuck(&mut self, reason: StuckReason, cells: &[(u32, u32)], time: f64) -> NavEvent {
        self.stuck = Some(reason);
        self.reported_at = Some(time);
        let at = self.base.map_or(Point2::origin(), |(b, _)| b.position);
        if self.blocked_since.is_none() {
            self.blocked_since = Some((time, at));
            if let Some(r) = &mut self.refiner {
                r.pin_latest();
            }
        }
        let report = self.stuck_report(reason, cells, time);
        let with = |f: fn(&BlockingCause) -> bool| -> Vec<(u32, u32)> {
            report.blocking_cells.iter().zip(&report.causes).filter(|(_, c)| f(c)).map(|(c, _)| *c).collect()
        };
        self.named = with(BlockingCause::touchable);
        self.by_people = with(BlockingCause::by_person);
        self.sink.event(EventLevel::Warning, &describe_stuck(&report));
        NavEvent::Stuck(report)
    }

    fn stuck_report(&self, reason: StuckReason, cells: &[(u32, u32)], time: f64) -> StuckReport {
        let g = self.costmap().geometry();
        let points: Vec<[f64; 2]> = cells.iter().map(|&(i, j)| g.cell_centre(i, j).into()).collect();
        let occupied = self.map.config().sensor.occupied_threshold;
        let r = g.resolution / 2.0;
        let blocking_voxels = points
            .iter()
            .map(|p| {
                let column = Aabb::new(
                    Point3::new(p[0] - r, p[1] - r, BLOCKER_BAND.0),
                    Point3::new(p[0] + r, p[1] + r, BLOCKER_BAND.1),
                );
                self.map
                    .voxels_in_aabb(&column)
                    .map_or(0, |v| v.iter().filter(|(_, v)| v.occupancy() > occupied).count())
            })
            .sum();
        let causes = cells.iter().map(|&(i, j)| self.blocking_cause(i, j)).collect();
        StuckReport { time, reason, blocking_cells: cells.to_vec(), blocking_points: points, blocking_voxels, causes }
    }

    /// Why the cell at map point `(x, y)` costs what it does, as a stuck
    /// report would say it (`None` outside the costmap): what an operator's
    /// tool asks about a cell it shows.
    pub fn cause_at(&self, x: f64, y: f64) -> Option<BlockingCause> {
        let (i, j) = self.costmap().geometry().world_to_cell(x, y)?;
        Some(self.blocking_cause(i, j))
    }

    /// Why cell `(i, j)` costs what it does.
    fn blocking_cause(&self, i: u32, j: u32) -> BlockingCause {
        if known_structure_at(self.fixed.as_ref(), i, j) {
            return BlockingCause::KnownStructure;
        }
        let costmap = self.costmap();
        if costmap.cost(i, j) == NO_INFORMATION {
            return BlockingCause::Unobserved;
        }
        let e = self.evidence(i, j);
        if e.contact > 0 {
            return BlockingCause::Contact { voxels: e.contact };
        }
        if e.person > 0 {
            return BlockingCause::Person { voxels: e.person };
        }
        if e.flat_face > 0 {
            return BlockingCause::FlatFace { voxels: e.flat_face };
        }
        if e.floor_object > 0 {
            return BlockingCause::ObjectAtFloor { voxels: e.floor_object };
        }
        if e.lethal_keys.iter().any(|k| self.map.get(*k).is_some_and(|v| v.interacted())) {
            return BlockingCause::TouchRefused { voxels: e.lethal_keys.len() };
        }
        match (e.artificial, e.untraversable_plant) {
            (0, 0) => BlockingCause::Inflation,
            (0, n) => BlockingCause::UntraversablePlant { voxels: n, traversability: e.min_traversability },
            (n, _) if self.near(i, j, PERSON_FRINGE_M, |_, e| e.person > 0) => {
                BlockingCause::BesidePerson { voxels: n }
            }
            // Not beside the surveyed structure: the plants grow from its pots.
            (n, _)
                if self.near(i, j, OBJECT_FRINGE_M, |(ii, jj), e| {
                    e.contact > 0
                        || e.floor_object + e.flat_face > 0 && !known_structure_at(self.fixed.as_ref(), ii, jj)
                }) =>
            {
                BlockingCause::BesideObject { voxels: n }
            }
            (n, _) => BlockingCause::Artificial { voxels: n },
        }
    }

    /// Whether another cell within `fringe` metres of cell `(i, j)` in x
    /// and in y holds what `holds` looks for.
    fn near(&self, i: u32, j: u32, fringe: f64, holds: impl Fn((u32, u32), &CellEvidence) -> bool) -> bool {
        let g = *self.costmap().geometry();
        let k = (fringe / g.resolution).round() as i64;
        cells_around(&g, (i, j), k)
            .any(|((ii, jj), offset)| offset != (0, 0) && holds((ii, jj), &self.evidence(ii, jj)))
    }

    /// Costly cells under the robot's front half and [`LOOKAHEAD`] ahead of it.
    fn cells_in_front(&self, base: &BasePose) -> Vec<(u32, u32)> {
        let costmap = self.costmap();
        let g = costmap.geometry();
        let [l, w] = self.config.robot.footprint.map(|v| v / 2.0);
        let (sin, cos) = base.yaw.sin_cos();
        let mut out = Vec::new();
        for a in 0..=((l + LOOKAHEAD) / g.resolution).ceil() as i32 {
            let side = (w / g.resolution).ceil() as i32;
            for b in -side..=side {
                let (fx, fy) = (f64::from(a) * g.resolution, f64::from(b) * g.resolution);
                let x = base.position.x + fx * cos - fy * sin;
                let y = base.position.y + fx * sin + fy * cos;
                if let Some(c) = g.world_to_cell(x, y)
                    && !matches!(costmap.cost(c.0, c.1), FREE_SPACE | NO_INFORMATION)
                    && !out.contains(&c)
                {
                    out.push(c);
                }
            }
        }
        out
    }

    /// A hand keypoint seen at `stamp`: marks the touch on the cached frame
    /// of that stamp; once enough touch frames are in, refines, replays and
    /// updates the costmap. A refinement that adds a row clears the stuck
    /// state (the way may be open now) and saves the head when an output
    /// was given.
    pub fn hand(&mut self, hand: &HandKeypoint, stamp: f64) -> Result<Option<NavEvent>, NavigatorError> {
        self.sink.hand_keypoint(hand.u, hand.v, f64::from(hand.confidence));
        let ignored = |reason| Ok(Some(NavEvent::TouchIgnored { stamp, reason }));
        let tol = self.config.hand_tolerance_s;
        let Some(refiner) = self.refiner.as_mut() else { return ignored(TouchIgnoredReason::NoHead) };
        let Some(k) = refiner
            .cache()
            .frames()
            .filter(|k| (k.stamp - stamp).abs() <= tol)
            .min_by(|a, b| (a.stamp - stamp).abs().total_cmp(&(b.stamp - stamp).abs()))
            .cloned()
        else {
            return ignored(TouchIgnoredReason::NoFrame);
        };
        let Some(reach) = HandReach::lift(hand, &k.depth, &k.intrinsics, &k.t_map_camera, &refiner.config().touch)
        else {
            return ignored(TouchIgnoredReason::NoHandDepth);
        };
        if self.blocked_since.is_none() {
            return ignored(TouchIgnoredReason::NotBlocked);
        }
        let (since, began_at) = match self.hand_seen {
            Some((first, last, at))
                if stamp >= last && stamp - last <= HAND_GAP_S && (reach.point - at).norm() <= HAND_MOVE_M =>
            {
                (first, at)
            }
            _ => (stamp, reach.point),
        };
        self.hand_seen = Some((since, stamp, began_at));
        // What the map held before the person came: never their hand or arm.
        let occupied = self.map.config().sensor.occupied_threshold;
        let floor = self.config.costmap.plant_layer.ground_clearance;
        let mut keys = reach.voxels(&self.map, refiner.config().touch.radius)?;
        let held_before = self.map.map_stamp(since);
        // The view pinned when the robot got stuck here, before anyone came
        // to help, with a detector's mask.
        let view = refiner.cache().pinned().filter(|f| f.stamp < since && f.people.is_some());
        keys.retain(|&key| {
            let memory = self.config.costmap.plant_layer.person_memory_s;
            let centre = self.map.centre_of(key);
            let held = self.map.get(key).is_some_and(|v| {
                // A leaf the hand rests on gets the hand's returns too: it
                // is still what was touched unless a person stood there
                // before the hand came (the masks leave the hand's pixels out).
                let person = match view.and_then(|f| person_in_view(f, &centre)) {
                    Some(before) => before,
                    None => v.shows_person(memory),
                };
                // What the body met is no plant, whatever a hand says.
                v.created() < held_before && v.occupancy() > occupied && !person && !v.contact()
            });
            held && centre.z >= floor
        });
        if keys.is_empty() {
            return ignored(TouchIgnoredReason::NothingTouched);
        }
        let g = *self.costmap.master().geometry();
        let structure = self.fixed.as_ref();
        let fixed =
            |p: Point3<f64>| g.world_to_cell(p.x, p.y).is_some_and(|(i, j)| known_structure_at(structure, i, j));
        keys.retain(|&key| !fixed(self.map.centre_of(key)));
        if keys.is_empty() {
            return ignored(TouchIgnoredReason::KnownStructure);
        }
        refiner.hand_arrived(since);
        refiner.touch(&mut self.map, &keys, &k);
        self.evidence.borrow_mut().clear();
        if !refiner.ready() {
            return Ok(None);
        }
        let report = match refiner.refine(&mut self.map) {
            Ok(r) => r,
            Err(RefineError::Imprint(ImprintError::EmptyMask(_))) => {
                // The head calls the touched pixels plant, yet they block:
                // their voxels hold evidence fused before the head learnt
                // them. Relabel what the cache saw; ask again if still stuck.
                refiner.replay(&mut self.map)?;
                self.update_costmap();
                self.stuck = None;
                self.sink.event(EventLevel::Info, &format!("t {stamp:.1} s: the touched pixels are already plant"));
                return ignored(TouchIgnoredReason::AlreadyPlant);
            }
            Err(e @ RefineError::NoCleanView) => {
                self.stuck = None;
                self.sink.event(EventLevel::Warning, &format!("t {stamp:.1} s: touch not imprinted: {e}"));
                return ignored(TouchIgnoredReason::NoCleanView);
            }
            Err(e @ RefineError::LooksLikeObject { .. }) => {
                self.stuck = None;
                self.sink.event(EventLevel::Warning, &format!("t {stamp:.1} s: touch not imprinted: {e}"));
                return ignored(TouchIgnoredReason::LooksLikeObject);
            }
            Err(e) => return Err(e.into()),
        };
        let (w, h, m) = &report.interaction_mask;
        self.sink.mask("interaction", *w, *h, m);
        let (w, h, m) = &report.training_mask;
        self.sink.mask("training", *w, *h, m);
        let refinement = self.after_refinement(report)?;
        self.sink.event(
            EventLevel::Info,
            &format!(
                "t {stamp:.1} s: {}; {} lethal cells cleared at once; path at once: {}",
                describe_refinement(&refinement.report),
                refinement.cells_cleared,
                refinement.path_open
            ),
        );
        Ok(Some(NavEvent::Refined(Box::new(refinement))))
    }

    /// Updates the costmap after the head changed and reports what cleared.
    fn after_refinement(&mut self, report: RefineReport) -> Result<Refinement, NavigatorError> {
        let before = self.costmap.master().clone();
        self.update_costmap();
        let after = self.costmap.master();
        let cells_cleared = before
            .costs()
            .iter()
            .zip(after.costs())
            .filter(|(b, a)| **b == LETHAL_OBSTACLE && **a != LETHAL_OBSTACLE)
            .count();
        let path_open = self.plan_outcome().is_ok_and(|o| o.is_path());
        // Still blocked after a refinement, with or without a row: the
        // robot says so again, with what blocks it now.
        self.stuck = None;
        if report.row.is_some() {
            self.progress.reset();
            if let Some(path) = self.head_out.clone() {
                self.save_head(&path)?;
            }
        }
        Ok(Refinement { report, cells_cleared, path_open })
    }

    /// The robot's body met something rigid at `at` (map frame, metres) at
    /// `stamp` seconds: a bumper, a stalled drive, a contact sensor. What
    /// the camera could not show (a post inside foliage the robot pushes
    /// through, a person hidden by leaves) is lethal from now on: the
    /// voxel at `at` is marked ([`crate::voxel_map::Voxel::contact`]),
    /// whatever the head calls it or a ray later says, and a stuck report
    /// names its cell [`BlockingCause::Contact`], which no touch changes.
    pub fn contact(&mut self, at: Point3<f64>, stamp: f64) -> Result<NavEvent, NavigatorError> {
        if !(at.coords.iter().all(|v| v.is_finite()) && stamp.is_finite()) {
            return Err(NavigatorError::Input(format!(
                "contact at ({}, {}, {}) and {stamp} s: every value must be finite",
                at.x, at.y, at.z
            )));
        }
        let band = &self.config.costmap.plant_layer;
        if !(band.min_observed_z..=band.robot_height).contains(&at.z) {
            return Err(NavigatorError::Input(format!(
                "contact at z = {} m: outside the costmap's band [{}, {}] (plant_layer.min_observed_z, \
                 robot_height), where nothing it marks would count",
                at.z, band.min_observed_z, band.robot_height
            )));
        }
        // A bumper's stamp belongs with the frames' (a zero or stale stamp
        // would move the map's epoch and age every person it remembers).
        if let Some(last) = self.last_stamp
            && (stamp - last).abs() > CONTACT_STAMP_WINDOW_S
        {
            return Err(NavigatorError::Input(format!(
                "contact stamp {stamp} s is more than {CONTACT_STAMP_WINDOW_S} s from the last frame's ({last} s)"
            )));
        }
        let cell_was = self.costmap().cost_at(at.x, at.y);
        self.map.add_contact(&at, stamp)?;
        self.update_costmap();
        let g = *self.costmap.master().geometry();
        if let Some(cell) = g.world_to_cell(at.x, at.y) {
            self.movers.rigid(&g, cell);
        }
        let text = format!(
            "contact at ({:.2}, {:.2}, {:.2}): lethal from now on (the cell cost {})",
            at.x,
            at.y,
            at.z,
            cell_was.map_or("nothing: off the costmap".into(), |c| c.to_string())
        );
        self.sink.event(EventLevel::Warning, &text);
        Ok(NavEvent::Contact { stamp, at, cell_was })
    }

    /// Drops the last imprinted row and replays the cache; `false` when
    /// there was none.
    pub fn undo_refinement(&mut self) -> Result<bool, NavigatorError> {
        let refiner = self.refiner.as_mut().ok_or(NavigatorError::NoHead)?;
        if !refiner.undo(&mut self.map)? {
            return Ok(false);
        }
        self.update_costmap();
        if let Some(path) = self.head_out.clone() {
            self.save_head(&path)?;
        }
        Ok(true)
    }

    /// Forgets the map, the costmap, the plan, the goal and the stuck
    /// state; keeps the head, the known structure and the settings.
    pub fn reset(&mut self) -> Result<(), NavigatorError> {
        self.map = VoxelMap::new(self.config.voxel_map())?;
        (self.costmap, self.fixed) = build_costmap(&self.config, self.structure.as_ref())?;
        if let Some(r) = &self.refiner {
            self.refiner = Some(Refiner::new(r.head().clone(), self.config.refine)?);
        }
        (self.goal, self.stuck, self.blocked_since, self.path, self.last_stamp) = (None, None, None, None, None);
        self.forget_movers();
        // What was found in the old map's cells, and when it last reported.
        self.evidence.borrow_mut().clear();
        self.reported_at = None;
        self.progress.reset();
        Ok(())
    }

    /// Saves the voxel map atomically (see [`VoxelMap::save`]), for a
    /// robot that comes back to the same greenhouse: [`load_map`](Self::load_map).
    pub fn save_map(&self, path: &Path) -> Result<(), NavigatorError> {
        Ok(self.map.save(path)?)
    }

    /// Replaces the voxel map by one saved before with the same mapping
    /// settings and rebuilds the costmap from it. The plan, the goal and
    /// the stuck state are forgotten (as by [`reset`](Self::reset)); the
    /// head, its rows and the known structure are kept.
    pub fn load_map(&mut self, path: &Path) -> Result<(), NavigatorError> {
        let map = VoxelMap::load(path)?;
        let ours = self.config.voxel_map();
        if *map.config() != ours {
            return Err(NavigatorError::MapSettings(format!(
                "{} was mapped with {:?}, this navigator maps with {:?}",
                path.display(),
                map.config(),
                ours
            )));
        }
        self.map = map;
        (self.costmap, self.fixed) = build_costmap(&self.config, self.structure.as_ref())?;
        self.map.mark_all_dirty();
        self.forget_movers();
        self.update_costmap();
        (self.goal, self.stuck, self.blocked_since, self.path, self.last_stamp) = (None, None, None, None, None);
        self.progress.reset();
        Ok(())
    }

    /// Saves the current head atomically (creating the folder).
    pub fn save_head(&self, path: &Path) -> Result<(), NavigatorError> {
        let refiner = self.refiner.as_ref().ok_or(NavigatorError::NoHead)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| HeadError::Io { path: dir.display().to_string(), source })?;
        }
        Ok(refiner.save_head(path)?)
    }

    /// Replaces the head by one saved before (same D) and replays the
    /// cached keyframes through it.
    pub fn load_head(&mut self, path: &Path) -> Result<(), NavigatorError> {
        let head = CosineHead::load(path)?;
        let refiner = self.refiner.as_mut().ok_or(NavigatorError::NoHead)?;
        refiner.replace_head(head, &mut self.map)?;
        self.update_costmap();
        Ok(())
    }
}

/// Rounds of closing untouchable cells in [`Navigator::touchable_blockage`].
const BLOCKAGE_ROUNDS: usize = 3;

/// Whether cell `(i, j)` is lethal in the known structure alone.
fn known_structure_at(fixed: Option<&Costmap2D>, i: u32, j: u32) -> bool {
    fixed.is_some_and(|f| f.cost(i, j) == LETHAL_OBSTACLE)
}

fn dropped(stamp: f64, reason: &dyn std::fmt::Display) -> FrameUpdate {
    FrameUpdate {
        changed: CellBounds::EMPTY,
        fuse_ms: 0.0,
        costmap_ms: 0.0,
        events: vec![NavEvent::FrameDropped { stamp, reason: reason.to_string() }],
    }
}

fn ms(clock: Instant) -> f64 {
    clock.elapsed().as_secs_f64() * 1e3
}

fn base_isometry(pose: &BasePose) -> Isometry3<f64> {
    Isometry3::new(nalgebra::Vector3::new(pose.position.x, pose.position.y, 0.0), nalgebra::Vector3::z() * pose.yaw)
}

/// Whether a person detector saw someone at `p` in frame `f` (the mask
/// near where `p` projects, [`Keyframe::person_near`]); `None` where `p`
/// lies outside the frame's view or the frame has no mask.
fn person_in_view(f: &Keyframe, p: &Point3<f64>) -> Option<bool> {
    let (u, v) = f.intrinsics.project(&(f.t_map_camera.inverse() * p))?;
    f.person_near(u as u32, v as u32)
}

/// One line about a refinement.
pub fn describe_refinement(r: &RefineReport) -> String {
    format!(
        "{} from {} touch frames ({} interacted pixels, training weight {:.0}, median cosine to a non-plant base row {:.3}): {}; imprint {:.1} ms, guard {:.1} ms, replay of {} keyframes ({} voxels) {:.1} ms",
        r.method.name(),
        r.frames,
        r.interaction_pixels,
        r.training_weight,
        r.base_rival_cos,
        r.guard,
        r.imprint_ms,
        r.guard_ms,
        r.replayed_frames,
        r.replayed_voxels,
        r.replay_ms
    )
}

/// One line about a stuck moment.
pub fn describe_stuck(e: &StuckReport) -> String {
    let first = e.blocking_points.first().map_or(String::new(), |p| format!(", first at ({:.2}, {:.2})", p[0], p[1]));
    let mut counts: Vec<(String, usize)> = Vec::new();
    for c in &e.causes {
        let name = match c {
            BlockingCause::Artificial { .. } => "called artificial",
            BlockingCause::UntraversablePlant { .. } => "untraversable plant",
            BlockingCause::KnownStructure => "known structure",
            BlockingCause::Unobserved => "unobserved",
            BlockingCause::TouchRefused { .. } => "a touch did not free them",
            BlockingCause::ObjectAtFloor { .. } => "an object at the floor",
            BlockingCause::Inflation => "inflation",
            BlockingCause::Person { .. } => "a person",
            BlockingCause::FlatFace { .. } => "a flat face",
            BlockingCause::Contact { .. } => "met by the robot",
            BlockingCause::BesidePerson { .. } => "beside a person",
            BlockingCause::BesideObject { .. } => "beside an object",
        };
        match counts.iter_mut().find(|(n, _)| n == name) {
            Some((_, k)) => *k += 1,
            None => counts.push((name.to_string(), 1)),
        }
    }
    let why: Vec<String> = counts.iter().map(|(n, k)| format!("{k} {n}")).collect();
    let touch = e.touch_points().count();
    format!(
        "stuck ({:?}) at {:.1} s: {} blocking cells ({}), {} voxels{first}; {touch} cells a touch can free",
        e.reason,
        e.time,
        e.blocking_cells.len(),
        why.join(", "),
        e.blocking_voxels
    )
}
