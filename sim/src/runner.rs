//! Runs a scenario: physics, rendering and the person around a
//! [`Navigator`], which does everything a robot would (fusion, costmap,
//! planning, stuck detection, touches, refinement). Per step: render →
//! label (oracle or scene model) → navigator → controller → robot.
//!
//! Frames are labelled by the oracle ([`run`], [`run_with_sink`]) or by a
//! real [`SceneModel`] with its [`CosineHead`] ([`run_with_model`]). With a
//! model, a stuck robot calls the person; the frames in which the touching
//! hand is detected go to [`Navigator::hand`], which refines the head and
//! replays the cached keyframes; the planner then runs on the updated
//! costmap at once.

use plantnav::stats::median;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Point2, Point3};
use plantnav::camera::PinholeIntrinsics;
use plantnav::costmap::{
    Costmap2D, CostmapGeometry, INSCRIBED_INFLATED_OBSTACLE, LETHAL_OBSTACLE, NO_INFORMATION, PlantLayer,
};
use plantnav::frame::{Frame, SemanticClass};
use plantnav::head::CosineHead;
use plantnav::keyframes::Keyframe;
use plantnav::log_sink::{EventLevel, LogSink, NullSink};
use plantnav::navigator::{BasePose, NavEvent, Navigator, NavigatorError, StuckReport};
use plantnav::planner::{Blockage, PlanOutcome, Planner};
use plantnav::scene_model::{RgbImage, SceneModel};
use plantnav::voxel_map::VoxelMap;

use crate::oracle::OracleModel;
use crate::person::Person;
use crate::render::{CameraRig, RenderedFrame, Renderer};
pub use crate::report::{Report, StageTimings, StayLethal, TruthCheck, check_against_truth};
use crate::robot::{Robot, TURN_GAIN, follow};
use crate::scenario::{ModelSpec, NAMED_DISTANCE, Scenario};
use crate::{ObjectSpec, Part, SimError, World};
pub use plantnav::navigator::StuckReason;

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Folder for the PNGs; none written when `None`.
    pub output_dir: Option<PathBuf>,
    /// Stop after this many steps (tests).
    pub max_steps: Option<usize>,
    /// Print the robot's state every step to stderr.
    pub trace: bool,
    /// Save the refined head here (atomically) after every refinement.
    pub head_out: Option<PathBuf>,
    /// Give the navigator a person detector's mask with every frame (the
    /// rendered person pixels). Off by default, like the ROS 2 node, which
    /// subscribes to no detector yet.
    pub person_detector: bool,
}

impl RunOptions {
    /// Fails before the run, not after it, when the outputs cannot be
    /// written: the folder is made and a probe file written and removed
    /// there, and the head's folder must exist and take a file.
    pub fn check_outputs(&self) -> Result<(), SimError> {
        let bad = |field: &str, path: &Path, why: String| SimError::Invalid {
            field: field.into(),
            message: format!("{}: {why}", path.display()),
        };
        let probe = |field: &str, dir: &Path| {
            let file = dir.join(format!(".plantnav-probe-{}", std::process::id()));
            std::fs::write(&file, b"")
                .and_then(|_| std::fs::remove_file(&file))
                .map_err(|e| bad(field, dir, format!("cannot write here: {e}")))
        };
        if let Some(dir) = &self.output_dir {
            if dir.exists() && !dir.is_dir() {
                return Err(bad("output_dir (--out)", dir, "is not a folder".into()));
            }
            std::fs::create_dir_all(dir).map_err(|e| bad("output_dir (--out)", dir, e.to_string()))?;
            probe("output_dir (--out)", dir)?;
        }
        if let Some(head) = &self.head_out {
            if head.is_dir() {
                return Err(bad("head_out", head, "is a folder, not a file".into()));
            }
            let parent = head.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            if !parent.is_dir() {
                return Err(bad("head_out", head, "its folder does not exist".into()));
            }
            probe("head_out", parent)?;
        }
        Ok(())
    }
}

/// How long a stuck robot waits after the person has walked back out of
/// its way before the run ends, seconds.
const HELP_OVER_SECONDS: f64 = 4.0;

/// The carrot the controller steers to, metres along the path.
const CONTROLLER_LOOKAHEAD: f64 = 0.4;

/// A blocked robot turns until the cells it names for touching lie within
/// this angle of its heading, radians (the camera sees ±43°).
const FACING_RAD: f64 = 0.35;

/// Planned paths closer than this to a `stay_lethal` point cross it, metres.
const CROSSING_DISTANCE: f64 = 0.1;

/// How fast a robot that stands against something it met backs away
/// (nav2's BackUp behaviour), m/s.
const BACK_OFF_SPEED: f64 = 0.1;

/// A step that met something and moved less than this is wedged, metres.
const WEDGED_M: f64 = 0.005;

/// Where a person looks for plant surfaces in a blocking cell: above the
/// floor, below the plant tops, metres.
const TOUCH_BAND: (f64, f64) = (0.05, 1.2);

/// Runs a loaded scenario.
pub fn run(scenario: &Scenario, options: &RunOptions) -> Result<Report, SimError> {
    run_with_sink(scenario, options, &mut NullSink)
}

/// Runs a loaded oracle-labelled scenario, reporting every stage of every step to `sink`.
pub fn run_with_sink(scenario: &Scenario, options: &RunOptions, sink: &mut dyn LogSink) -> Result<Report, SimError> {
    match &scenario.spec.model {
        ModelSpec::Oracle(oracle) => {
            let (run, world) = Run::new(scenario, options, sink, Labeller::Oracle(oracle), None)?;
            run.run(&world)
        }
        ModelSpec::Network(_) => Err(SimError::Invalid {
            field: "model".into(),
            message: "a network scenario needs the scene model: run it with `cargo xtask demo -- SCENARIO` \
                      (or plantnav_sim::runner::run_with_model)"
                .into(),
        }),
    }
}

/// Runs a loaded scenario with `model` and `head` labelling the frames,
/// refining the head online when the person touches plants (with the
/// scenario's `model.refine` settings, or the defaults for an oracle
/// scenario).
pub fn run_with_model(
    scenario: &Scenario,
    options: &RunOptions,
    sink: &mut dyn LogSink,
    model: &mut dyn SceneModel,
    head: CosineHead,
) -> Result<Report, SimError> {
    head.check_dim(model.feature_dim()).map_err(plantnav::navigator::NavigatorError::from)?;
    let (run, world) = Run::new(scenario, options, sink, Labeller::Network(model), Some(head))?;
    run.run(&world)
}

/// Who labels the frames.
enum Labeller<'a> {
    Oracle(&'a OracleModel),
    Network(&'a mut dyn SceneModel),
}

/// A lethal voxel at the end is put down to what lies this close to its
/// centre, metres (a voxel's half diagonal is 4.3 cm at 5 cm).
const END_VOXEL_REACH_M: f64 = 0.05;

/// A voxel at the end no frame hit or cleared for this long is out of
/// view, seconds.
const END_VOXEL_STALE_S: f64 = 3.0;

/// One run's state: the simulated world around the navigator.
struct Run<'a> {
    scenario: &'a Scenario,
    options: &'a RunOptions,
    intrinsics: PinholeIntrinsics,
    renderer: Renderer,
    robot: Robot,
    person: Option<Person>,
    labeller: Labeller<'a>,
    nav: Navigator<'a>,
    goal: (f64, f64),
    report: Report,
    /// Per stage (render, model, fuse, costmap, plan), milliseconds.
    times: [Vec<f64>; 5],
    last_path: Vec<(f64, f64)>,
    stuck_frame: Option<RenderedFrame>,
    first_costmap: Option<(Costmap2D, Vec<(f64, f64)>)>,
    home_since: Option<f64>,
    /// The last step's motion met something and went nowhere.
    wedged: bool,
    judge: Judge,
}

/// Ground truth the report is judged against, beyond the scenario's points.
struct Judge {
    /// Cells (indices, sorted) a real obstacle overlaps: no path may enter
    /// them once the robot has seen what stands there.
    obstacle_cells: Vec<usize>,
    /// Per obstacle cell: whether it was lethal at some step.
    obstacle_lethal_seen: Vec<bool>,
    /// Per obstacle cell: whether the camera saw the obstacle itself there
    /// (a rendered pixel of it in the cell's column, in the height band).
    obstacle_observed: Vec<bool>,
    /// The obstacle cells observed so far (indices into `obstacle_cells`).
    observed_list: Vec<usize>,
    /// Per obstacle cell asked about: the primitives in its column.
    primitives_in: std::collections::HashMap<usize, Vec<usize>>,
    /// The band `[ground_clearance, robot_height]`, metres.
    band: (f64, f64),
    /// Per `found_by_contact` point, what the judge follows.
    found: Vec<Hidden>,
    /// Every contact the body made: stamp, primitive, point.
    contacts: Vec<(f64, usize, [f64; 3])>,
    /// Cells well inside real obstacles, and whether each was lethal yet.
    inner_cells: Vec<(usize, bool)>,
    /// Per `stay_lethal` point: whether its cell was lethal at some step.
    stay_lethal_seen: Vec<bool>,
    /// Where standing people are `[x, y]`.
    people: Vec<[f64; 2]>,
    /// The part being touched in the last frame with the hand seen.
    last_touch: Option<usize>,
    /// The latest stuck report: the cells the robot asks to have touched.
    last_stuck: Option<StuckReport>,
}

/// One `found_by_contact` point as the judge follows it.
struct Hidden {
    /// The obstacle's primitives at the point (ground truth).
    primitives: Vec<usize>,
    /// When the body first met one of them, seconds.
    met_at: Option<f64>,
    /// When the point's cell was first lethal, seconds.
    lethal_at: Option<f64>,
}

impl Hidden {
    fn met(t: f64) -> String {
        format!("met by the body at {t:.1} s")
    }

    fn seen(t: f64) -> String {
        format!("lethal from the camera's view at {t:.1} s, never met")
    }
}

/// A cell named to touch this close to a person names the person, metres.
const PERSON_RADIUS: f64 = 0.35;

/// How far a helper in the robot's way steps from it and its relaxed path, metres.
const ASIDE_M: f64 = 0.9;

/// How far people keep from a moving robot's circumscribed circle, metres
/// (their body's half width and a step to spare).
const YIELD_M: f64 = 0.5;

/// How far people keep from a standing robot's circumscribed circle,
/// metres: their body's half width (legs 0.18 m), so they never walk
/// through it, though they may come up to it.
const BODY_HALF_WIDTH_M: f64 = 0.2;

impl Judge {
    fn new(scenario: &Scenario, world: &World, g: &CostmapGeometry) -> Self {
        let band = scenario.spec.costmap.plant_layer;
        let z = (band.ground_clearance, band.robot_height);
        let indices = |v: Vec<bool>| v.iter().enumerate().filter(|(_, b)| **b).map(|(i, _)| i).collect::<Vec<_>>();
        let obstacle_cells = indices(world.obstacle_cells(g, z, g.resolution * 0.4));
        let inner_cells =
            indices(world.inner_obstacle_cells(g, z, g.resolution * 0.1)).into_iter().map(|i| (i, false)).collect();
        let people = scenario
            .world
            .objects
            .iter()
            .filter_map(|o| if let ObjectSpec::Person { at } = o { Some(*at) } else { None })
            .collect();
        let stay_lethal_seen = vec![false; scenario.spec.expect.stay_lethal.len()];
        let obstacle_lethal_seen = vec![false; obstacle_cells.len()];
        let obstacle_observed = vec![false; obstacle_cells.len()];
        let found = scenario
            .spec
            .expect
            .found_by_contact
            .iter()
            .map(|p| Hidden { primitives: world.primitives_at(p[0], p[1], z), met_at: None, lethal_at: None })
            .collect();
        Self {
            obstacle_cells,
            obstacle_lethal_seen,
            obstacle_observed,
            observed_list: Vec::new(),
            primitives_in: Default::default(),
            band: z,
            found,
            contacts: Vec::new(),
            inner_cells,
            stay_lethal_seen,
            people,
            last_touch: None,
            last_stuck: None,
        }
    }
}

impl Judge {
    /// Whether the camera saw the obstacle of obstacle cell `k`: in the
    /// cell itself, or a primitive there in another cell within `reach`
    /// (a bystander whose legs it saw stretches an unseen hand over the
    /// next cell; a pot seen from one side is the same pot behind).
    fn obstacle_seen(&mut self, world: &World, g: &CostmapGeometry, k: usize, reach: f64) -> bool {
        if self.obstacle_observed[k] {
            return true;
        }
        let centre = |k: usize| {
            let n = self.obstacle_cells[k] as u32;
            g.cell_centre(n % g.width, n / g.width)
        };
        let (x, y) = centre(k);
        let near: Vec<usize> = self
            .observed_list
            .iter()
            .copied()
            .filter(|&o| {
                let (ox, oy) = centre(o);
                (ox - x).hypot(oy - y) <= reach
            })
            .collect();
        if near.is_empty() {
            return false;
        }
        let band = self.band;
        let mut prims = |k: usize, c: (f64, f64)| -> Vec<usize> {
            self.primitives_in.entry(k).or_insert_with(|| world.primitives_at(c.0, c.1, band)).clone()
        };
        let here = prims(k, (x, y));
        near.into_iter().any(|o| prims(o, centre(o)).iter().any(|p| here.contains(p)))
    }

    /// Marks the obstacle cells whose obstacle this frame shows: a pixel
    /// of anything but leaves whose exact depth puts it in the cell, in
    /// the height band (ground truth of what the camera saw).
    fn observe(&mut self, rendered: &RenderedFrame, rig: &CameraRig, g: &CostmapGeometry) {
        let leaf = Part::Leaf.index();
        let (w, band) = (rendered.width, self.band);
        for (i, (&part, &z)) in rendered.part.iter().zip(&rendered.true_depth).enumerate() {
            if part == leaf || usize::from(part) >= Part::ALL.len() || !z.is_finite() {
                continue;
            }
            let (col, row) = (i as u32 % w, i as u32 / w);
            let p = rig.t_map_camera * rig.intrinsics.back_project_pixel(col, row, f64::from(z));
            if p.z < band.0 || p.z > band.1 {
                continue;
            }
            let Some((ci, cj)) = g.world_to_cell(p.x, p.y) else { continue };
            if let Ok(k) = self.obstacle_cells.binary_search(&g.index(ci, cj))
                && !self.obstacle_observed[k]
            {
                self.obstacle_observed[k] = true;
                self.observed_list.push(k);
            }
        }
    }
}

fn ms(clock: Instant) -> f64 {
    clock.elapsed().as_secs_f64() * 1e3
}

impl<'a> Run<'a> {
    fn new(
        scenario: &'a Scenario,
        options: &'a RunOptions,
        sink: &'a mut dyn LogSink,
        labeller: Labeller<'a>,
        head: Option<CosineHead>,
    ) -> Result<(Self, World), SimError> {
        options.check_outputs()?;
        let s = &scenario.spec;
        let world = scenario.world.build()?;
        let intrinsics = PinholeIntrinsics::from_fov(s.camera.hfov_deg.to_radians(), s.camera.width, s.camera.height)
            .map_err(|e| SimError::Invalid { field: "camera".into(), message: e.to_string() })?;
        let config = scenario.navigator_config();
        let mut nav = Navigator::new(config)?.with_sink(sink);
        if s.known_structure {
            let band = &s.costmap.plant_layer;
            let grid = world.fixed_structure_map(&config.geometry()?, band.ground_clearance, band.robot_height);
            nav = nav.with_known_structure(grid)?;
        }
        if let Some(head) = head {
            nav = nav.with_head(head)?;
        }
        if let Some(path) = &options.head_out {
            nav = nav.with_head_output(path);
        }
        let goal = (s.robot.goal[0], s.robot.goal[1]);
        nav.set_goal(Point2::new(goal.0, goal.1))?;
        let run = Self {
            scenario,
            options,
            intrinsics,
            renderer: Renderer { noise: s.noise, lighting: s.lighting, seed: s.seed },
            robot: Robot::new(s.robot.body, s.robot.start),
            person: s.person.clone().map(Person::new).transpose()?,
            labeller,
            nav,
            goal,
            report: Report::new(&s.name),
            times: Default::default(),
            last_path: Vec::new(),
            stuck_frame: None,
            first_costmap: None,
            home_since: None,
            wedged: false,
            judge: Judge::new(scenario, &world, &config.geometry()?),
        };
        Ok((run, world))
    }

    fn run(mut self, world: &World) -> Result<Report, SimError> {
        let s = &self.scenario.spec;
        let max_steps = self.options.max_steps.unwrap_or(usize::MAX).min((s.time_limit / s.dt).ceil() as usize);
        for step in 0..max_steps {
            let t = step as f64 * s.dt;
            self.report.sim_time = t;
            let distance = (self.robot.x - self.goal.0).hypot(self.robot.y - self.goal.1);
            self.report.final_distance = distance;
            if distance <= s.robot.goal_tolerance {
                self.report.goal_reached = true;
                break;
            }
            // Steps are the frames processed.
            self.report.steps = step + 1;
            if self.step(world, step, t)? {
                break;
            }
        }
        self.finish(world)
    }

    fn base_pose(&self) -> BasePose {
        BasePose { position: Point2::new(self.robot.x, self.robot.y), yaw: self.robot.yaw }
    }

    /// One frame; `true` when the run is over (stuck, and no more help).
    fn step(&mut self, world: &World, step: usize, t: f64) -> Result<bool, SimError> {
        let dt = self.scenario.spec.dt;
        // The world as it is now, with the person where they are.
        let with_person = self.person.as_ref().map(|p| world.with_extra(&p.shapes())).transpose()?;
        let world_now = with_person.as_ref().unwrap_or(world);
        let rig = CameraRig { intrinsics: self.intrinsics, t_map_camera: self.robot.t_map_camera() };
        self.nav.sink().set_time(step as u64, t);
        self.nav.set_base_pose(self.base_pose(), t)?;
        let rendered = self.render(world_now, &rig, step)?;
        let g = *self.nav.costmap().geometry();
        self.judge.observe(&rendered, &rig, &g);
        self.perceive(&rendered, &rig, step, t)?;
        self.touch(world_now, &rig, &rendered, step, t)?;
        let (outcome, hold) = self.plan(world, &rendered, step)?;
        self.check_obstacles(t);
        // A robot whose motion met something backs away and plans again,
        // as one standing where the planner may not start because of it.
        let backing = self.wedged || (matches!(outcome, PlanOutcome::Blocked(_)) && self.against_a_contact());
        let (v, omega) = match &outcome {
            _ if backing => (-BACK_OFF_SPEED, 0.0),
            _ if hold => (0.0, 0.0),
            PlanOutcome::Path(p) => follow(&self.robot, &p.waypoints, CONTROLLER_LOOKAHEAD),
            PlanOutcome::Blocked(_) if self.person_within_sweep() => (0.0, 0.0),
            PlanOutcome::Blocked(_) => (0.0, self.turn_to_blockage().unwrap_or(0.0)),
        };
        self.withdraw_touch(&outcome, t);
        // A robot holding for what moved in has not said it is stuck.
        if !hold {
            self.ask_for_touch(world_now, &rig, &outcome, t);
        }
        self.clear_the_way(world, &outcome, t);
        let moved = self.robot.drive(world_now, v, omega, dt);
        self.wedged = self.feel_contacts(world_now, (v, omega), t)? && moved < WEDGED_M;
        if self.options.trace {
            eprintln!("{}", self.trace_line(t, (v, omega), moved, &outcome, hold));
        }
        if let Some(p) = &mut self.person {
            // People keep their distance from a machine that moves, and
            // never walk through one that stands (they wait at its side).
            let moving = v != 0.0 || omega != 0.0;
            let spare = if moving { YIELD_M } else { BODY_HALF_WIDTH_M };
            let reach = self.scenario.spec.robot.body.circumscribed_radius() + spare;
            p.keep_clear_of(Some(([self.robot.x, self.robot.y], reach)));
            p.step(dt);
        }
        if let Some(NavEvent::Stuck(e)) = self.nav.check_progress(v, omega)? {
            self.on_stuck(e, &rendered);
        }
        // A stuck robot waits while someone still touches plants, and for
        // a while after they have walked back out of its way.
        match &self.person {
            Some(p) if p.done() && p.at_home() => {
                self.home_since.get_or_insert(t);
            }
            _ => self.home_since = None,
        }
        let help_over = self.person.is_none() || self.home_since.is_some_and(|h| t - h >= HELP_OVER_SECONDS);
        // A robot backing away from what it met plans again next step.
        Ok(self.nav.stuck().is_some() && help_over && !backing)
    }

    /// Tells the navigator where the body meets what it cannot push
    /// through, as a bumper would: each touching obstacle's nearest point
    /// when the commanded motion's next small step would collide. Returns
    /// whether there was any.
    fn feel_contacts(&mut self, world: &World, (v, omega): (f64, f64), t: f64) -> Result<bool, SimError> {
        if v == 0.0 && omega == 0.0 {
            return Ok(false);
        }
        let dt = self.scenario.spec.dt;
        let contacts = self.robot.contacts(world, v, omega, dt);
        for &(k, at) in &contacts {
            self.judge.contacts.push((t, k, at.into()));
            // A robot must never drive into a person, seen or not.
            if world.primitives()[k].part == Part::Person && !self.report.people_met.iter().any(|p| same_cell(p, &at)) {
                self.report.people_met.push(at.into());
            }
            for h in self.judge.found.iter_mut().filter(|h| h.met_at.is_none() && h.primitives.contains(&k)) {
                h.met_at = Some(t);
            }
            let g = *self.nav.costmap().geometry();
            let cell = g.world_to_cell(at.x, at.y);
            let new_cell =
                cell.is_none_or(|c| self.report.contacts.iter().all(|p| g.world_to_cell(p[0], p[1]) != Some(c)));
            if new_cell {
                self.report.contacts.push(at.into());
            }
            self.nav.contact(at, t)?;
        }
        Ok(!contacts.is_empty())
    }

    fn render(&mut self, world: &World, rig: &CameraRig, step: usize) -> Result<RenderedFrame, SimError> {
        let clock = Instant::now();
        let rendered = self.renderer.render(world, rig, step as u64);
        self.times[0].push(ms(clock));
        let sink = self.nav.sink();
        sink.camera(&rig.intrinsics, &rig.t_map_camera);
        sink.rgb(rendered.width, rendered.height, &rendered.rgb);
        sink.depth(&rendered.depth);
        if step == 0 && rendered.valid_depth_fraction() < 0.01 {
            return Err(self.blind_camera());
        }
        Ok(rendered)
    }

    /// Why the first frame has (almost) no depth, in terms of the keys that
    /// decide it: validation bounds each of them, so what is left is a
    /// near-certain miss of the sensor's dropout or of where it points.
    fn blind_camera(&self) -> SimError {
        let s = &self.scenario.spec;
        let (field, cause) = if s.noise.missing_rate > 0.9 {
            ("noise.missing_rate", format!("{} drops nearly every return", s.noise.missing_rate))
        } else {
            let b = &s.robot.body;
            (
                "robot.body",
                format!(
                    "camera_pitch_deg = {} and camera_position = {:?} point it at nothing within noise.max_depth = {} m",
                    b.camera_pitch_deg, b.camera_position, s.noise.max_depth
                ),
            )
        };
        SimError::Invalid {
            field: field.into(),
            message: format!("the camera looks at nothing (under 1% of its pixels have depth): {cause}"),
        }
    }

    /// Labels the frame and hands it to the navigator.
    fn perceive(&mut self, rendered: &RenderedFrame, rig: &CameraRig, step: usize, t: f64) -> Result<(), SimError> {
        let (depth, intrinsics, t_map_camera) = (rendered.depth.clone(), rig.intrinsics, rig.t_map_camera);
        let clock = Instant::now();
        let update = match &mut self.labeller {
            Labeller::Oracle(oracle) => {
                let semantics = oracle.predict(rendered, step as u64)?;
                self.times[1].push(ms(clock));
                let people = self.options.person_detector.then(|| people_in(rendered));
                self.nav.observe_semantics(Frame { depth, intrinsics, t_map_camera, semantics, stamp: t, people })?
            }
            Labeller::Network(model) => {
                let output = model.infer(&RgbImage::new(rendered.width, rendered.height, rendered.rgb.clone())?)?;
                self.times[1].push(ms(clock));
                let people = self.options.person_detector.then(|| people_in(rendered));
                self.nav.observe_output(Keyframe { output, depth, intrinsics, t_map_camera, stamp: t, people })?
            }
        };
        // The simulator's frames are well formed: a dropped one is a bug.
        if let Some(NavEvent::FrameDropped { reason, .. }) = update.events.first() {
            return Err(SimError::FrameDropped { step, reason: reason.clone() });
        }
        self.times[2].push(update.fuse_ms);
        self.times[3].push(update.costmap_ms);
        Ok(())
    }

    /// The hand keypoint the robot's detector would see, while touching.
    fn touch(
        &mut self,
        world: &World,
        rig: &CameraRig,
        rendered: &RenderedFrame,
        step: usize,
        t: f64,
    ) -> Result<(), SimError> {
        let Some(p) = &self.person else { return Ok(()) };
        let Some(hand) = p.detect_hand(world, rig, step as u64) else { return Ok(()) };
        if p.touching().is_none() {
            self.nav.sink().hand_keypoint(hand.u, hand.v, f64::from(hand.confidence));
            return Ok(());
        }
        self.report.touch_keypoints += 1;
        self.report.touches.push((t, hand));
        if p.touch_index() != self.judge.last_touch {
            self.judge.last_touch = p.touch_index();
            self.report.touched_parts += 1;
        }
        match self.nav.hand(&hand, t)? {
            Some(NavEvent::Refined(r)) => {
                if r.report.row.is_some() {
                    self.report.refinements += 1;
                }
                let refiner = self.nav.refiner().expect("a refinement needs a refiner");
                let latest = refiner.cache().latest().expect("the touch frame is cached");
                self.report
                    .refine_checks
                    .push(check_against_truth(&refiner.semantics(latest).map_err(NavigatorError::from)?, rendered));
                self.report.path_after_refinement.push(r.path_open);
                self.report.cells_cleared.push(r.cells_cleared);
                self.report.refine_reports.push(r.report);
            }
            Some(NavEvent::TouchIgnored { reason, .. }) => {
                match self.report.touches_ignored.iter_mut().find(|(r, _)| *r == reason) {
                    Some((_, n)) => *n += 1,
                    None => self.report.touches_ignored.push((reason, 1)),
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// The navigator's plan, and whether it says to hold still.
    fn plan(&mut self, world: &World, rendered: &RenderedFrame, step: usize) -> Result<(PlanOutcome, bool), SimError> {
        let planned = self.nav.plan()?;
        self.times[4].push(planned.plan_ms);
        for (stage, v) in ["render", "model", "fuse", "costmap", "plan"].iter().zip(&self.times) {
            let last = v.last().copied().unwrap_or_default();
            self.nav.sink().timing(stage, last);
        }
        if step == 0 {
            self.report.path_at_start = planned.outcome.is_path();
        }
        for e in planned.events {
            match e {
                NavEvent::Stuck(r) => self.on_stuck(r, rendered),
                NavEvent::Waiting { cells, .. } => {
                    self.report.waits.0 += 1;
                    self.report.waits.1 += cells.len();
                }
                _ => {}
            }
        }
        match &planned.outcome {
            PlanOutcome::Path(path) => {
                let e = &self.scenario.spec.expect;
                let crosses =
                    |p: &[f64]| path.waypoints.iter().any(|w| (w.0 - p[0]).hypot(w.1 - p[1]) < CROSSING_DISTANCE);
                // While it holds, the robot stands still and does not take
                // this plan: a place it must not go is judged on the plans
                // it takes. What must stay lethal, and the real-obstacle
                // cells below, are judged on every plan.
                let taken = e.never_plan_through.iter().filter(|_| !planned.hold);
                for p in e.stay_lethal.iter().chain(taken) {
                    if crosses(p) && !self.report.planned_through.contains(p) {
                        self.report.planned_through.push(*p);
                    }
                }
                for (p, h) in e.found_by_contact.iter().zip(&self.judge.found) {
                    let met: Vec<&[f64; 3]> =
                        self.judge.contacts.iter().filter(|c| h.primitives.contains(&c.1)).map(|c| &c.2).collect();
                    let why = if let Some(c) = met.iter().find(|c| crosses(&c[..])) {
                        Some(format!(
                            "a plan crossed ({:.2}, {:.2}), where the body met the obstacle at {p:?}",
                            c[0], c[1]
                        ))
                    } else if h.lethal_at.is_some() && crosses(p) {
                        Some(format!("a plan crossed the hidden obstacle at {p:?} after its cell was lethal"))
                    } else {
                        None
                    };
                    if let Some(why) = why.filter(|w| !self.report.found_violations.contains(w)) {
                        self.report.found_violations.push(why);
                    }
                }
                // What the robot has not seen is the planner's to enter
                // (nav2's allow_unknown). An obstacle is seen once its cell
                // was lethal, or holds anything above the floor where the
                // camera saw the obstacle itself (`Judge::observe`); floor
                // returns alone (flying pixels at its foot) do not show it.
                // A cell whose column holds only the leaves in front of it
                // (a person or a post inside foliage the robot may push
                // through) is entered blind: reported apart, and what the
                // body then meets is lethal (`feel_contacts`).
                let costmap = self.nav.costmap();
                let g = costmap.geometry();
                let layer = PlantLayer::new(self.scenario.spec.costmap.plant_layer);
                let map = self.nav.voxel_map();
                for &(i, j) in &path.cells {
                    let at: [f64; 2] = g.cell_centre(i, j).into();
                    let Ok(k) = self.judge.obstacle_cells.binary_search(&g.index(i, j)) else { continue };
                    let holds = shows_something(&layer, map, g, (i, j));
                    let seen = self.judge.obstacle_lethal_seen[k]
                        || (holds
                            && self.judge.obstacle_seen(
                                world,
                                g,
                                k,
                                self.scenario.spec.robot.body.circumscribed_radius(),
                            ));
                    let list = if seen {
                        &mut self.report.obstacles_planned_through
                    } else if holds {
                        &mut self.report.obstacles_entered_hidden
                    } else {
                        continue;
                    };
                    if !list.contains(&at) {
                        list.push(at);
                    }
                }
                self.last_path = path.waypoints.clone();
                self.first_costmap.get_or_insert_with(|| (self.nav.costmap().clone(), path.waypoints.clone()));
            }
            PlanOutcome::Blocked(_) => {
                if self.report.refinements == 0 {
                    self.report.blocked_before_refinement = true;
                }
                self.first_costmap.get_or_insert_with(|| (self.nav.costmap().clone(), Vec::new()));
            }
        }
        Ok((planned.outcome, planned.hold))
    }

    /// Real obstacle cells that were lethal and are passable now: freed
    /// when a path from the robot could reach them, walled off while none can.
    fn check_obstacles(&mut self, t: f64) {
        let costmap = self.nav.costmap();
        let g = costmap.geometry();
        for (&index, seen) in self.judge.obstacle_cells.iter().zip(&mut self.judge.obstacle_lethal_seen) {
            *seen |= costmap.costs()[index] == LETHAL_OBSTACLE;
        }
        let mut reachable = None;
        for (index, was_lethal) in &mut self.judge.inner_cells {
            let (i, j) = ((*index % g.width as usize) as u32, (*index / g.width as usize) as u32);
            let c = costmap.cost(i, j);
            if c == LETHAL_OBSTACLE {
                *was_lethal = true;
            } else if *was_lethal && c < INSCRIBED_INFLATED_OBSTACLE {
                let at: [f64; 2] = g.cell_centre(i, j).into();
                if self.report.obstacles_freed.contains(&at) {
                    continue;
                }
                let reach: &Vec<bool> = reachable.get_or_insert_with(|| {
                    let planner = Planner::new(self.nav.config().planner_config());
                    planner.reachable(costmap, self.nav.fixed_structure(), (self.robot.x, self.robot.y))
                });
                if !reach[*index] {
                    if !self.report.obstacles_walled_off.contains(&at) {
                        self.report.obstacles_walled_off.push(at);
                    }
                    continue;
                }
                self.report.obstacles_walled_off.retain(|p| *p != at);
                if self.report.obstacles_freed.is_empty() {
                    let layer = PlantLayer::new(self.nav.config().costmap.plant_layer);
                    let e = layer.explain_cell(self.nav.voxel_map(), g, i, j);
                    self.report.first_freed_evidence = Some(format!(
                        "cost {c} at {:.1} s: {} passable plant, {} untraversable plant, {} artificial, {} person, \
                         {} floor, {} floor-object voxels in its column",
                        t, e.passable_plant, e.untraversable_plant, e.artificial, e.person, e.free, e.floor_object
                    ));
                }
                self.report.obstacles_freed.push(at);
            }
        }
        for (p, seen) in self.scenario.spec.expect.stay_lethal.iter().zip(&mut self.judge.stay_lethal_seen) {
            *seen |= costmap.cost_at(p[0], p[1]) == Some(LETHAL_OBSTACLE);
        }
        for (p, h) in self.scenario.spec.expect.found_by_contact.iter().zip(&mut self.judge.found) {
            if h.lethal_at.is_none() && costmap.cost_at(p[0], p[1]) == Some(LETHAL_OBSTACLE) {
                h.lethal_at = Some(t);
            }
        }
    }

    fn on_stuck(&mut self, e: StuckReport, rendered: &RenderedFrame) {
        let helper = self.person.as_ref().map(|p| [p.position().x, p.position().y]);
        let never = &self.scenario.spec.expect.never_named;
        for p in e.touch_points() {
            let near = |q: &[f64; 2], r: f64| (p[0] - q[0]).hypot(p[1] - q[1]) < r;
            let bystander = self.judge.people.iter().any(|q| near(q, PERSON_RADIUS));
            if (bystander || never.iter().any(|q| near(q, NAMED_DISTANCE))) && !self.report.named_wrongly.contains(&p) {
                self.report.named_wrongly.push(p);
            }
            if helper.is_some_and(|q| near(&q, PERSON_RADIUS)) && !self.report.helper_named.contains(&p) {
                self.report.helper_named.push(p);
            }
        }
        self.judge.last_stuck = Some(e.clone());
        self.report.stuck_events.push(e);
        self.stuck_frame.get_or_insert_with(|| rendered.clone());
        if let Some(p) = &mut self.person {
            p.call();
        }
        // A new report gives the person the whole window to answer it.
        self.home_since = None;
    }

    /// The turn rate that brings the cells of the last stuck report a
    /// fresh view can change into view, 0 once the robot faces them
    /// (within [`FACING_RAD`]); `None` when it names none. A robot asking
    /// for a touch must see the hand, and one blocked by where a person
    /// was must look whether they are still there.
    fn turn_to_blockage(&self) -> Option<f64> {
        let stuck = self.judge.last_stuck.as_ref()?;
        let points: Vec<[f64; 2]> = stuck.look_points().collect();
        if points.is_empty() {
            return None;
        }
        let n = points.len() as f64;
        let centre = points.iter().fold((0.0, 0.0), |(x, y), p| (x + p[0] / n, y + p[1] / n));
        let err = self.robot.heading_error(centre);
        Some(if err.abs() <= FACING_RAD { 0.0 } else { TURN_GAIN * err })
    }

    /// Whether a cell lethal by a person (or beside one) lies within the
    /// circle the body sweeps turning on the spot, plus a cell: a robot
    /// that turns then may strike someone who walked up to it while it
    /// stood still (campaign bay `campaign_3_00095`), as a rotation
    /// checked against the costmap would not.
    fn person_within_sweep(&self) -> bool {
        let g = *self.nav.costmap().geometry();
        let r = self.scenario.spec.robot.body.circumscribed_radius() + g.resolution;
        let k = (r / g.resolution).ceil() as i32;
        (-k..=k).any(|dj| {
            (-k..=k).any(|di| {
                let (dx, dy) = (f64::from(di) * g.resolution, f64::from(dj) * g.resolution);
                dx.hypot(dy) <= r
                    && self.nav.cause_at(self.robot.x + dx, self.robot.y + dy).is_some_and(|c| c.by_person())
            })
        })
    }

    /// Whether the robot stands where the planner may not start because of
    /// something its body met: its own cell is impassable and a contact
    /// lies within its circumscribed radius. Backing away (the way it
    /// came) lets the planner look for a way round it.
    fn against_a_contact(&self) -> bool {
        let costmap = self.nav.costmap();
        let here = costmap.cost_at(self.robot.x, self.robot.y).unwrap_or(NO_INFORMATION);
        let reach = self.scenario.spec.robot.body.circumscribed_radius() + costmap.geometry().resolution;
        (INSCRIBED_INFLATED_OBSTACLE..=LETHAL_OBSTACLE).contains(&here)
            && self.report.contacts.iter().any(|c| (c[0] - self.robot.x).hypot(c[1] - self.robot.y) <= reach)
    }

    /// The person touches the plant parts the robot names as blocking,
    /// once the robot faces them.
    fn ask_for_touch(&mut self, world: &World, rig: &CameraRig, outcome: &PlanOutcome, t: f64) {
        if self.turn_to_blockage().is_some_and(|w| w != 0.0) {
            return;
        }
        let (PlanOutcome::Blocked(_), Some(p)) = (outcome, &mut self.person) else { return };
        if !p.wants_named_part() {
            return;
        }
        let Some(stuck) = &self.judge.last_stuck else { return };
        let g = self.nav.costmap().geometry();
        let cells: Vec<(u32, u32)> = stuck.touch_points().filter_map(|p| g.world_to_cell(p[0], p[1])).collect();
        let Some(part) = named_plant_part(world, rig, &cells, self.nav.costmap(), self.nav.voxel_map()) else {
            return;
        };
        p.touch_named_part(part);
        self.nav.sink().event(
            EventLevel::Info,
            &format!("t {t:.1} s: the person goes to touch the plant at ({:.2}, {:.2}, {:.2})", part.x, part.y, part.z),
        );
    }

    /// A robot that found its way again tells the helper on the way to a
    /// part it named not to touch it: they stop where they are, rather than
    /// walk on into the way it now takes.
    fn withdraw_touch(&mut self, outcome: &PlanOutcome, t: f64) {
        let (PlanOutcome::Path(_), Some(p)) = (outcome, &mut self.person) else { return };
        if p.withdraw_named_part() {
            self.nav.sink().event(EventLevel::Info, &format!("t {t:.1} s: the robot found its way: no touch needed"));
        }
    }

    /// A helper who stands where the robot is blocked steps out of its
    /// way, as a person told "something blocks me here" would: to the
    /// nearest free spot at least [`ASIDE_M`] from the robot and from its
    /// relaxed path (the way it would take if the blockage were gone).
    fn clear_the_way(&mut self, world: &World, outcome: &PlanOutcome, t: f64) {
        let (PlanOutcome::Blocked(b), Some(p)) = (outcome, &mut self.person) else { return };
        if !(p.done() && p.at_home()) {
            return;
        }
        let g = self.nav.costmap().geometry();
        let at = p.position();
        let near = |cells: &[(u32, u32)], r: f64| {
            cells.iter().any(|&(i, j)| {
                let c = g.cell_centre(i, j);
                (c.0 - at.x).hypot(c.1 - at.y) < r
            })
        };
        if !near(&b.blocking_cells, PERSON_RADIUS + g.resolution) {
            return;
        }
        let robot = (self.robot.x, self.robot.y);
        let body = parry3d_f64::shape::Cylinder::new(0.85, 0.3);
        let free = |x: f64, y: f64| {
            let clear_of_path = b.relaxed_path.iter().all(|&(i, j)| {
                let c = g.cell_centre(i, j);
                (c.0 - x).hypot(c.1 - y) >= ASIDE_M
            });
            clear_of_path
                && (x - robot.0).hypot(y - robot.1) >= ASIDE_M
                && g.world_to_cell(x, y).is_some()
                && !world.blocks(&body, &nalgebra::Isometry3::translation(x, y, 0.9))
        };
        let spot = (1..=8)
            .flat_map(|r| (0..16).map(move |k| (f64::from(r) * 0.25, f64::from(k) * std::f64::consts::TAU / 16.0)))
            .map(|(r, a)| (at.x + r * a.cos(), at.y + r * a.sin()))
            .find(|&(x, y)| free(x, y));
        if let Some((x, y)) = spot {
            p.step_aside([x, y]);
            self.nav.sink().event(
                EventLevel::Info,
                &format!("t {t:.1} s: the person steps out of the robot's way to ({x:.2}, {y:.2})"),
            );
        }
    }

    fn trace_line(&self, t: f64, (v, omega): (f64, f64), moved: f64, outcome: &PlanOutcome, hold: bool) -> String {
        let r = &self.robot;
        let mut plan = match outcome {
            PlanOutcome::Path(p) => format!("{:.2} m", p.length),
            PlanOutcome::Blocked(b) => format!("blocked by {} cells", b.blocking_cells.len()),
        };
        if hold {
            plan.push_str(", holding for what moved in");
        }
        let person = self.person.as_ref().map_or(String::new(), |p| {
            let at = p.position();
            let touching = if p.touching().is_some() { " touching" } else { "" };
            format!("  person ({:.2}, {:.2}){touching}{}", at.x, at.y, if p.done() { " done" } else { "" })
        });
        format!(
            "t {t:5.1}  robot ({:.2}, {:.2}, {:4.0} deg)  cmd ({v:.2}, {omega:.2})  moved {moved:.3}  plan {plan}{person}",
            r.x,
            r.y,
            r.yaw.to_degrees()
        )
    }

    fn finish(mut self, world: &World) -> Result<Report, SimError> {
        let end = self.nav.plan_from(self.base_pose().position).ok();
        self.report.path_at_end = end.as_ref().is_some_and(PlanOutcome::is_path);
        if let Some(PlanOutcome::Blocked(b)) = &end {
            self.judge_blockage_at_end(b, world);
        }
        let costmap = self.nav.costmap();
        let lethal = |p: &[f64; 2]| costmap.cost_at(p[0], p[1]) == Some(LETHAL_OBSTACLE);
        let e = &self.scenario.spec.expect;
        // A cell that was never lethal and holds nothing above the floor
        // was not seen as an obstacle: a refinement can only free a cell by
        // calling its voxels passable plant, so nothing freed it (a plan
        // through it is judged apart).
        let g = costmap.geometry();
        let layer = PlantLayer::new(self.scenario.spec.costmap.plant_layer);
        let unseen = |p: &[f64; 2]| {
            g.world_to_cell(p[0], p[1]).is_some_and(|c| !shows_something(&layer, self.nav.voxel_map(), g, c))
        };
        self.report.stay_lethal = e
            .stay_lethal
            .iter()
            .zip(&self.judge.stay_lethal_seen)
            .map(|(p, &was)| {
                let state = if lethal(p) {
                    StayLethal::Lethal
                } else if !was && unseen(p) {
                    StayLethal::NeverSeen
                } else {
                    StayLethal::NotLethal
                };
                (*p, state)
            })
            .collect();
        self.report.phantoms_at_end = e.free_at_end.iter().filter(|p| lethal(p)).copied().collect();
        for (p, h) in e.found_by_contact.iter().zip(&self.judge.found) {
            let met = self.judge.contacts.iter().filter(|c| h.primitives.contains(&c.1));
            for c in met {
                let why = format!(
                    "where the body met the obstacle at {p:?}, ({:.2}, {:.2}), is not lethal at the end",
                    c.2[0], c.2[1]
                );
                if !lethal(&[c.2[0], c.2[1]]) && !self.report.found_violations.contains(&why) {
                    self.report.found_violations.push(why);
                }
            }
            let finding = match (h.met_at, h.lethal_at) {
                (Some(t), _) => Hidden::met(t),
                (None, Some(t)) => Hidden::seen(t),
                (None, None) => "never met nor lethal".to_string(),
            };
            self.report.found_by_contact.push((*p, finding));
        }
        let [render_ms, model_ms, fuse_ms, costmap_ms, plan_ms] = std::mem::take(&mut self.times).map(median);
        self.report.timings = StageTimings { render_ms, model_ms, fuse_ms, costmap_ms, plan_ms };
        if let Some(dir) = &self.options.output_dir {
            self.write_pictures(dir)?;
        }
        Ok(self.report)
    }

    /// What blocks the way at the end: which of it is a person's voxels
    /// where nobody stands any more, and what the world holds at each
    /// voxel that makes a blocking cell lethal.
    fn judge_blockage_at_end(&mut self, b: &Blockage, world: &World) {
        let layer = PlantLayer::new(self.scenario.spec.costmap.plant_layer);
        let g = self.nav.costmap().geometry();
        let map = self.nav.voxel_map();
        let mut people = self.judge.people.clone();
        people.extend(self.person.as_ref().map(|p| [p.position().x, p.position().y]));
        self.report.blocked_at_end = b.blocking_cells.len();
        let mut lethal = std::collections::BTreeSet::new();
        for &(i, j) in &b.blocking_cells {
            let at: [f64; 2] = g.cell_centre(i, j).into();
            let stands = people.iter().any(|q| (at[0] - q[0]).hypot(at[1] - q[1]) < PERSON_RADIUS);
            let e = layer.explain_cell(map, g, i, j);
            if !stands && e.person > 0 {
                self.report.person_phantoms.push(at);
            }
            lethal.extend(e.lethal_keys);
        }
        let now = self.report.sim_time;
        for key in lethal {
            let Some(v) = map.get(key) else { continue };
            let c = map.centre_of(key);
            let near: Vec<Part> = world
                .primitives()
                .iter()
                .filter(|q| q.shape.distance_to_point(&q.pose, &c, true) < END_VOXEL_REACH_M)
                .map(|q| q.part)
                .collect();
            let seen_lately = now - map.seconds(v.last_update()) <= END_VOXEL_STALE_S;
            let e = &mut self.report.end_voxels;
            match near.as_slice() {
                [] => e.nothing_there += 1,
                parts if parts.iter().any(|p| *p != Part::Leaf) => e.objects += 1,
                _ if seen_lately => e.leaves_seen += 1,
                _ => e.leaves_unseen += 1,
            }
        }
    }

    fn write_pictures(&mut self, dir: &Path) -> Result<(), SimError> {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let name = &self.scenario.spec.name;
        let robot_at = [self.robot.x, self.robot.y];
        let out = &mut self.report.outputs;
        if let Some((m, path)) = &self.first_costmap {
            out.push(write_costmap_png(&dir.join(format!("{name}_costmap_before.png")), m, path, robot_at)?);
        }
        let after = dir.join(format!("{name}_costmap_after.png"));
        out.push(write_costmap_png(&after, self.nav.costmap(), &self.last_path, robot_at)?);
        if let Some(frame) = &self.stuck_frame {
            out.push(write_rgb_png(&dir.join(format!("{name}_stuck_rgb.png")), frame)?);
            out.push(write_labels_png(&dir.join(format!("{name}_stuck_labels.png")), frame)?);
        }
        Ok(())
    }
}

/// Loads and runs a scenario file.
pub fn run_file(path: &Path, options: &RunOptions) -> Result<(Scenario, Report), SimError> {
    run_file_with_sink(path, options, &mut NullSink)
}

/// Loads and runs a scenario file, reporting to `sink`.
pub fn run_file_with_sink(
    path: &Path,
    options: &RunOptions,
    sink: &mut dyn LogSink,
) -> Result<(Scenario, Report), SimError> {
    let scenario = Scenario::load(path)?;
    let report = run_with_sink(&scenario, options, sink)?;
    Ok((scenario, report))
}

/// Whether two points lie within one 5 cm cell of each other (horizontally).
fn same_cell(p: &[f64; 3], q: &Point3<f64>) -> bool {
    (p[0] - q.x).hypot(p[1] - q.y) < 0.05
}

/// Whether cell `(i, j)`'s column holds anything above the floor.
fn shows_something(layer: &PlantLayer, map: &VoxelMap, g: &CostmapGeometry, (i, j): (u32, u32)) -> bool {
    let e = layer.explain_cell(map, g, i, j);
    e.artificial + e.untraversable_plant + e.person + e.passable_plant > 0
}

/// A plant surface the camera sees inside one of the blocking cells: what a
/// person shown the robot's blocking report would touch. The person knows a
/// plant from a box, so only plant parts (ground truth) are chosen.
fn named_plant_part(
    world: &World,
    rig: &CameraRig,
    cells: &[(u32, u32)],
    costmap: &Costmap2D,
    map: &VoxelMap,
) -> Option<Point3<f64>> {
    let g = costmap.geometry();
    let origin = Point3::from(rig.t_map_camera.translation.vector);
    let t_camera_map = rig.t_map_camera.inverse();
    let s = map.config().voxel_size;
    // What the camera sees first towards `target` (in view only: the robot
    // must see the hand), and what it is part of.
    let sight = |target: Point3<f64>| {
        rig.intrinsics.project(&(t_camera_map * target))?;
        let d = (target - origin).normalize();
        let hit = world.cast_ray(&origin, &d, (target - origin).norm() + s)?;
        Some((origin + d * hit.toi, hit.primitive.map(|k| world.primitives()[k].part)))
    };
    for &(i, j) in cells {
        let c = g.cell_centre(i, j);
        let r = g.resolution / 2.0;
        let column = parry3d_f64::bounding_volume::Aabb::new(
            Point3::new(c.0 - r, c.1 - r, TOUCH_BAND.0),
            Point3::new(c.0 + r, c.1 + r, TOUCH_BAND.1),
        );
        let Ok(voxels) = map.voxels_in_aabb(&column) else { continue };
        for (key, v) in voxels {
            // Only what makes the cell lethal: occupied and not a traversable plant.
            let passable = v.class() == SemanticClass::Plant && v.traversability() >= 0.5;
            if v.occupancy() < map.config().sensor.occupied_threshold || passable {
                continue;
            }
            let centre = map.centre_of(key);
            let Some((at, part)) = sight(centre) else { continue };
            if part.is_some_and(|p| p.class() == SemanticClass::Plant) && (at - centre).norm() < 1.5 * s {
                return Some(at);
            }
        }
    }
    // No lethal voxel's centre shows a leaf (the ray to it passes through
    // the gaps of the foliage): the person touches a leaf they see in a
    // named cell, as someone shown "these cells" would.
    for &(i, j) in cells {
        let c = g.cell_centre(i, j);
        let r = g.resolution / 2.0;
        let inside = |p: &Point3<f64>| (p.x - c.0).abs() <= r && (p.y - c.1).abs() <= r;
        for k in 0..9 {
            let (dx, dy) = (f64::from(k % 3) - 1.0, f64::from(k / 3) - 1.0);
            for z in [0.3, 0.5, 0.7, 0.9, 0.15, 1.1] {
                let target = Point3::new(c.0 + dx * r * 0.8, c.1 + dy * r * 0.8, z);
                let Some((at, part)) = sight(target) else { continue };
                if part == Some(Part::Leaf) && inside(&at) && (TOUCH_BAND.0..=TOUCH_BAND.1).contains(&at.z) {
                    return Some(at);
                }
            }
        }
    }
    None
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Io { path: path.into(), message: e.to_string() }
}

/// Saves a PNG through a temporary file, then renames it.
fn save_png(path: &Path, img: &image::RgbImage) -> Result<PathBuf, SimError> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).map_err(|e| io_err(path, e))?;
    plantnav::atomic_file::write_atomically(path, &bytes).map_err(|e| io_err(path, e))?;
    Ok(path.to_owned())
}

/// The costmap as a picture: white free, green passable, red inflated,
/// black lethal, grey unknown; the path in blue, the robot in orange.
pub fn write_costmap_png(
    path: &Path,
    costmap: &Costmap2D,
    waypoints: &[(f64, f64)],
    robot: [f64; 2],
) -> Result<PathBuf, SimError> {
    let g = costmap.geometry();
    let mut img = image::RgbImage::from_raw(g.width, g.height, costmap.to_rgb()).expect("3 bytes per cell");
    let mut mark = |x: f64, y: f64, colour: [u8; 3]| {
        if let Some((i, j)) = g.world_to_cell(x, y) {
            img.put_pixel(i, g.height - 1 - j, image::Rgb(colour));
        }
    };
    for w in waypoints {
        mark(w.0, w.1, [30, 60, 255]);
    }
    for dx in [-0.05, 0.0, 0.05] {
        for dy in [-0.05, 0.0, 0.05] {
            mark(robot[0] + dx, robot[1] + dy, [255, 140, 0]);
        }
    }
    // Cells as squares of a few pixels, so that a small map is legible.
    let scale = (480 / g.width).clamp(1, 8);
    let img = image::imageops::resize(&img, g.width * scale, g.height * scale, image::imageops::FilterType::Nearest);
    save_png(path, &img)
}

fn write_rgb_png(path: &Path, f: &RenderedFrame) -> Result<PathBuf, SimError> {
    save_png(path, &image::RgbImage::from_fn(f.width, f.height, |x, y| image::Rgb(f.rgb[(y * f.width + x) as usize])))
}

/// Ground-truth labels: plant green, artificial red, ground grey, none black.
pub fn write_labels_png(path: &Path, f: &RenderedFrame) -> Result<PathBuf, SimError> {
    let img = image::RgbImage::from_fn(f.width, f.height, |x, y| {
        image::Rgb(match f.labels[(y * f.width + x) as usize] {
            0 => [40, 200, 40],
            1 => [220, 40, 40],
            2 => [140, 140, 140],
            _ => [0, 0, 0],
        })
    });
    save_png(path, &img)
}

/// What a person detector reports for a rendered frame: the pixels that
/// show a person (the simulator's part labels; a real detector's mask also
/// misses some and adds some, which the navigator does not rely on).
fn people_in(rendered: &RenderedFrame) -> Vec<bool> {
    let person = Part::Person.index();
    rendered.part.iter().map(|&p| p == person).collect()
}
