//! Scenario files (TOML, `deny_unknown_fields`): the world, the robot's
//! start and goal, camera and noise, the scene model, the person, and what
//! must happen.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::oracle::OracleModel;
use crate::person::PersonSpec;
use crate::render::{Lighting, SensorNoise};
use crate::robot::RobotSpec;
use crate::{SimError, WorldSpec};
use plantnav::navigator::{CostmapConfig, NavigatorConfig, NavigatorError, PlanningConfig, RobotShape};
use plantnav::progress::ProgressConfig;
use plantnav::refine::RefineConfig;

/// The smallest and largest camera side, pixels (40000x40000 ran out of memory).
pub const MIN_CAMERA_PX: u32 = 8;
/// See [`MIN_CAMERA_PX`].
pub const MAX_CAMERA_PX: u32 = 4096;

/// The longest simulated run, seconds (an hour of driving).
pub const MAX_TIME_LIMIT_S: f64 = 3600.0;

/// Where the robot starts and where it must go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotTask {
    /// Start `[x, y, yaw_deg]`.
    pub start: [f64; 3],
    /// Goal `[x, y]`.
    pub goal: [f64; 2],
    /// The goal counts as reached within this distance, metres.
    #[serde(default = "default_tolerance")]
    pub goal_tolerance: f64,
    /// Body, speeds and camera mount.
    #[serde(default)]
    pub body: RobotSpec,
}

fn default_tolerance() -> f64 {
    0.3
}

/// The camera's image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSpec {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self { width: 320, height: 240, hfov_deg: 87.0 }
    }
}

/// Which scene model labels the frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ModelSpec {
    /// Ground truth with configurable confusion.
    Oracle(OracleModel),
    /// The trained network, run by a [`SceneModel`](plantnav::scene_model::SceneModel)
    /// the caller supplies (plantnav-ort), with online refinement.
    Network(NetworkSpec),
}

/// Settings of a network-labelled scenario.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkSpec {
    /// How touches refine the model.
    pub refine: RefineConfig,
}

/// What must happen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Expectations {
    /// Whether the way to the goal is blocked before any refinement.
    #[serde(default)]
    pub blocked_before_refinement: Option<bool>,
    /// Whether the goal is reached within the time limit (after refinement
    /// where the scenario needs one).
    #[serde(default)]
    pub goal_reached: Option<bool>,
    /// World points `[x, y]` whose costmap cells must be lethal at the end
    /// and that no planned path may cross. A cell never lethal whose column
    /// holds nothing above the floor was never seen and is reported, not
    /// failed ([`crate::report::StayLethal::NeverSeen`]).
    #[serde(default)]
    pub stay_lethal: Vec<[f64; 2]>,
    /// World points `[x, y]` that no path the robot takes may cross, ever
    /// (the detour a plan offers while the robot holds still for something
    /// that moved in is not taken, so it is not judged here).
    #[serde(default)]
    pub never_plan_through: Vec<[f64; 2]>,
    /// World points `[x, y]` of obstacles hidden inside foliage the robot
    /// may push through, which no camera shows before the body meets
    /// them: from the first contact with the obstacle at a point, no
    /// planned path may cross a place where the body met it, and each
    /// such place must be lethal at the end; from the moment a point's
    /// cell is lethal, no plan may cross the point. A point the robot
    /// never met nor saw lethal is reported, not failed.
    #[serde(default)]
    pub found_by_contact: Vec<[f64; 2]>,
    /// World points `[x, y]` whose cells must not be lethal at the end
    /// (where a person stood or walked: no phantom obstacles).
    #[serde(default)]
    pub free_at_end: Vec<[f64; 2]>,
    /// No row may be imprinted in this run.
    #[serde(default)]
    pub no_imprint: bool,
    /// The person touches at most this many parts.
    #[serde(default)]
    pub max_touches: Option<usize>,
    /// No stuck report may name a cell within [`NAMED_DISTANCE`] of these
    /// points as one to touch (where a bystander stands).
    #[serde(default)]
    pub never_named: Vec<[f64; 2]>,
}

/// A named cell closer than this to a `never_named` point names it, metres.
pub const NAMED_DISTANCE: f64 = 0.3;

/// A scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// Short name.
    pub name: String,
    /// What it shows.
    #[serde(default)]
    pub description: String,
    /// The world file, relative to the scenario file.
    pub world: PathBuf,
    /// Seed for noise.
    #[serde(default)]
    pub seed: u64,
    /// Simulated seconds before giving up.
    pub time_limit: f64,
    /// Simulation step, seconds (one camera frame per step).
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// Robot task.
    pub robot: RobotTask,
    /// Camera image.
    #[serde(default)]
    pub camera: CameraSpec,
    /// Sensor noise.
    #[serde(default)]
    pub noise: SensorNoise,
    /// Light.
    #[serde(default)]
    pub lighting: Lighting,
    /// Scene model.
    pub model: ModelSpec,
    /// The person, if any.
    #[serde(default)]
    pub person: Option<PersonSpec>,
    /// The costmap (the navigator's settings).
    #[serde(default)]
    pub costmap: CostmapConfig,
    /// The planner (the navigator's settings; its radius comes from `robot.body.footprint`).
    #[serde(default)]
    pub planner: PlanningConfig,
    /// Stuck detection while driving (the navigator's settings).
    #[serde(default)]
    pub progress: ProgressConfig,
    /// Whether the robot has a surveyed map of the greenhouse's fixed
    /// structure (row pots and stems, pipes) as a static layer.
    #[serde(default = "default_known_structure")]
    pub known_structure: bool,
    /// What must happen.
    #[serde(default)]
    pub expect: Expectations,
}

fn default_dt() -> f64 {
    0.2
}

fn default_known_structure() -> bool {
    true
}

/// A scenario with its world loaded.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file's content.
    pub spec: ScenarioSpec,
    /// The world it names.
    pub world: WorldSpec,
    /// Where the file was.
    pub path: PathBuf,
}

fn invalid(field: &str, message: impl Into<String>) -> SimError {
    SimError::Invalid { field: field.into(), message: message.into() }
}

/// A navigator setting's error, named as the scenario file spells it.
fn navigator_field(e: NavigatorError) -> SimError {
    match e {
        NavigatorError::Config { field, message } => {
            let field = match field.as_str() {
                f if f.starts_with("refine") => format!("model.{f}"),
                f if f.starts_with("robot.") => f.replacen("robot.", "robot.body.", 1),
                f => f.to_string(),
            };
            SimError::Invalid { field, message }
        }
        other => SimError::Invalid { field: "costmap".into(), message: other.to_string() },
    }
}

impl Scenario {
    /// The navigator's settings: the costmap, planner and progress tables,
    /// `model.refine`, and the robot's shape from `robot.body.footprint`.
    pub fn navigator_config(&self) -> NavigatorConfig {
        let s = &self.spec;
        NavigatorConfig {
            robot: RobotShape { footprint: s.robot.body.footprint },
            costmap: s.costmap,
            planner: s.planner,
            progress: s.progress,
            refine: match &s.model {
                ModelSpec::Network(n) => n.refine,
                ModelSpec::Oracle(_) => Default::default(),
            },
            ..Default::default()
        }
    }

    /// Reads a scenario and its world; errors name the file and field.
    pub fn load(path: &Path) -> Result<Self, SimError> {
        let spec: ScenarioSpec = crate::read_toml(path)?;
        let world_path = path.parent().unwrap_or(Path::new(".")).join(&spec.world);
        if let Err(e) = plantnav::input_file::check_regular(&world_path) {
            let why =
                if e.kind() == std::io::ErrorKind::NotFound { "does not exist".to_string() } else { e.to_string() };
            return Err(invalid("world", format!("{} {why}", world_path.display())));
        }
        let world = WorldSpec::load(&world_path)?;
        let s = Self { spec, world, path: path.into() };
        s.validate()?;
        Ok(s)
    }

    /// Checks everything that can be checked without running; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        let s = &self.spec;
        if !(s.time_limit.is_finite() && s.time_limit > 0.0 && s.time_limit <= MAX_TIME_LIMIT_S) {
            return Err(invalid("time_limit", format!("{} must be in (0, {MAX_TIME_LIMIT_S}] s", s.time_limit)));
        }
        if !(s.dt.is_finite() && s.dt > 0.0 && s.dt <= 1.0) {
            return Err(invalid("dt", format!("{} must be in (0, 1]", s.dt)));
        }
        s.robot.body.validate()?;
        // A tolerance as wide as the robot's reach would call any run a success.
        if !(s.robot.goal_tolerance.is_finite() && s.robot.goal_tolerance > 0.0 && s.robot.goal_tolerance <= 1.0) {
            return Err(invalid("robot.goal_tolerance", format!("{} must be in (0, 1] m", s.robot.goal_tolerance)));
        }
        let max = crate::world::MAX_EXTENT_M;
        for (f, v) in [("robot.start", &s.robot.start[..2]), ("robot.goal", &s.robot.goal[..])] {
            if v.iter().any(|x| !(x.is_finite() && x.abs() <= max)) {
                return Err(invalid(f, format!("{v:?} must be finite and within {max} m of the origin")));
            }
        }
        if !s.robot.start[2].is_finite() {
            return Err(invalid("robot.start", "its heading must be finite"));
        }
        let sizes = MIN_CAMERA_PX..=MAX_CAMERA_PX;
        let usable = sizes.contains(&s.camera.width)
            && sizes.contains(&s.camera.height)
            && s.camera.hfov_deg > 1.0
            && s.camera.hfov_deg < 170.0;
        if !usable {
            return Err(invalid(
                "camera",
                format!(
                    "{}x{} at {} deg is not a usable camera (sides {MIN_CAMERA_PX}..={MAX_CAMERA_PX} px, field of view 1..170 deg)",
                    s.camera.width, s.camera.height, s.camera.hfov_deg
                ),
            ));
        }
        s.noise.validate()?;
        s.lighting.validate()?;
        if let Some(p) = &s.person {
            p.validate()?;
        }
        match &s.model {
            ModelSpec::Oracle(o) => o.validate()?,
            ModelSpec::Network(n) => n.refine.validate().map_err(|e| invalid("model.refine", e.to_string()))?,
        }
        if let ModelSpec::Oracle(o) = &s.model
            && (!s.camera.width.is_multiple_of(o.stride) || !s.camera.height.is_multiple_of(o.stride))
        {
            return Err(invalid(
                "model.stride",
                format!("{} must divide the camera's {}x{}", o.stride, s.camera.width, s.camera.height),
            ));
        }
        self.navigator_config().validate().map_err(navigator_field)?;
        let c = &s.costmap;
        let inside = |p: [f64; 2]| {
            p[0] >= c.origin[0]
                && p[1] >= c.origin[1]
                && p[0] < c.origin[0] + c.size[0]
                && p[1] < c.origin[1] + c.size[1]
        };
        if !inside([s.robot.start[0], s.robot.start[1]]) {
            return Err(invalid("robot.start", "is outside the costmap"));
        }
        if !inside(s.robot.goal) {
            return Err(invalid("robot.goal", "is outside the costmap"));
        }
        self.world.validate()?;
        let world = self.world.build()?;
        let body_top = s.robot.body.body_height;
        let goal_blocked = (1..=4).any(|k| {
            world.point_blocked(&nalgebra::Point3::new(s.robot.goal[0], s.robot.goal[1], body_top * f64::from(k) / 4.0))
        });
        if goal_blocked {
            return Err(invalid("robot.goal", format!("{:?} is inside an obstacle", s.robot.goal)));
        }
        let band = (s.costmap.plant_layer.ground_clearance, s.costmap.plant_layer.robot_height);
        if let Some(p) = s.expect.found_by_contact.iter().find(|p| world.primitives_at(p[0], p[1], band).is_empty()) {
            return Err(invalid(
                "expect.found_by_contact",
                format!("{p:?} lies on no obstacle (nothing to meet there)"),
            ));
        }
        let robot = crate::robot::Robot::new(s.robot.body, s.robot.start);
        if robot.in_collision(&world) {
            return Err(invalid("robot.start", format!("{:?}: the robot's body overlaps an obstacle", s.robot.start)));
        }
        Ok(())
    }
}
