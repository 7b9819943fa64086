//! The navigator on a synthetic aisle: leaves of a variety the toy model
//! never saw lie across it between two walls. Before a touch the way is
//! blocked (one `Stuck`); five touch frames on the leaves refine the head,
//! the replay clears them at once, the walls stay lethal and a path opens;
//! undo closes it again, reloading the head opens it (`Unstuck`). Also: touches that
//! teach nothing say why, bad frames are dropped with the reason, bad
//! settings name the field, the head saves and loads.

use nalgebra::{Isometry3, Point2, Point3};
use plantnav::camera::{PinholeIntrinsics, optical_pose};
use plantnav::costmap::{LETHAL_OBSTACLE, PlantLayer};
use plantnav::frame::SemanticClass;
use plantnav::keyframes::Keyframe;
use plantnav::navigator::{
    BasePose, BlockingCause, NavEvent, Navigator, NavigatorConfig, NavigatorError, OBJECT_FRINGE_M, PERSON_FRINGE_M,
    StuckReason, StuckReport, TouchIgnoredReason,
};
use plantnav::synthetic::{LabelledBox, SyntheticScene, toy_features, toy_head};
use plantnav::touch::HandKeypoint;

const DT: f64 = 0.2;
/// A cell on the leaves' front face, and one on the left wall's face.
const LEAVES: (f64, f64) = (2.02, 0.0);
const WALL: (f64, f64) = (1.02, 0.52);

struct RowEnd {
    camera: PinholeIntrinsics,
    t_map_camera: Isometry3<f64>,
    scene: SyntheticScene,
}

/// An aisle between two walls (real obstacles) to the costmap's end, with
/// leaves across it 2 m ahead.
fn row_end() -> RowEnd {
    let wall = |y0, y1| LabelledBox::new([0.3, y0, 0.0], [3.5, y1, 0.8], SemanticClass::ArtificialObject, 0.0);
    let leaves = LabelledBox::new([2.0, -0.5, 0.0], [2.3, 0.5, 0.4], SemanticClass::Plant, 0.2);
    RowEnd {
        camera: PinholeIntrinsics::from_fov(1.5, 160, 120).unwrap(),
        t_map_camera: optical_pose(Point3::new(0.0, 0.0, 0.6), 0.0, 0.3),
        scene: SyntheticScene::ground_only().with_box(wall(0.5, 0.9)).with_box(wall(-0.9, -0.5)).with_box(leaves),
    }
}

/// Events in short, for assertion messages (a report's masks are long).
fn kinds(events: &[NavEvent]) -> Vec<String> {
    events
        .iter()
        .map(|e| match e {
            NavEvent::Refined(r) => format!("Refined(row {:?}, {})", r.report.row, r.report.guard),
            NavEvent::Stuck(r) => format!("Stuck({:?})", r.reason),
            other => format!("{other:?}"),
        })
        .collect()
}

fn config() -> NavigatorConfig {
    let mut c = NavigatorConfig::default();
    (c.costmap.origin, c.costmap.size) = ([-0.5, -1.0], [3.5, 2.0]);
    c
}

impl RowEnd {
    fn keyframe(&self, stamp: f64) -> Keyframe {
        self.scene.render_keyframe(&self.camera, &self.t_map_camera, 4, stamp, toy_features).unwrap()
    }

    /// The hand on the leaves' front face.
    fn hand(&self) -> HandKeypoint {
        let (u, v) = self.camera.project(&(self.t_map_camera.inverse() * Point3::new(2.0, 0.0, 0.2))).unwrap();
        HandKeypoint { u, v, confidence: 0.9 }
    }

    /// A navigator that has seen `frames` frames from the start, with a goal behind the leaves.
    fn navigator(&self, frames: usize) -> Navigator<'static> {
        self.navigator_with(config(), frames)
    }

    fn navigator_with(&self, config: NavigatorConfig, frames: usize) -> Navigator<'static> {
        let mut nav = Navigator::new(config).unwrap().with_head(toy_head()).unwrap();
        nav.set_goal(Point2::new(2.8, 0.0)).unwrap();
        for i in 0..frames {
            self.step(&mut nav, i as f64 * DT);
        }
        nav
    }

    fn step(&self, nav: &mut Navigator<'_>, stamp: f64) {
        nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, stamp).unwrap();
        let update = nav.observe_output(self.keyframe(stamp)).unwrap();
        assert!(update.events.is_empty(), "{:?}", update.events);
    }

    /// Five touch frames; the event of the last.
    fn touch(&self, nav: &mut Navigator<'_>, from: f64) -> Vec<NavEvent> {
        (1..=5)
            .filter_map(|i| {
                let stamp = from + f64::from(i) * DT;
                self.step(nav, stamp);
                nav.hand(&self.hand(), stamp).unwrap()
            })
            .collect()
    }
}

fn lethal(nav: &Navigator<'_>, x: f64, y: f64) -> bool {
    nav.costmap().cost_at(x, y) == Some(LETHAL_OBSTACLE)
}

#[test]
fn a_touch_clears_the_leaves_and_keeps_the_walls() {
    let s = row_end();
    let mut nav = s.navigator(3);
    assert!(
        lethal(&nav, LEAVES.0, LEAVES.1) && lethal(&nav, WALL.0, WALL.1),
        "leaves and wall lethal before the touch"
    );
    let planned = nav.plan().unwrap();
    assert!(!planned.outcome.is_path());
    let [NavEvent::Stuck(stuck)] = planned.events.as_slice() else { panic!("{:?}", planned.events) };
    assert_eq!(stuck.reason, StuckReason::NoPath);
    assert!(!stuck.blocking_cells.is_empty() && stuck.blocking_voxels > 0);
    let on_leaves = |p: &[f64; 2]| (2.0..2.3).contains(&p[0]) && p[1].abs() < 0.5;
    assert!(stuck.blocking_points.iter().any(on_leaves), "{:?}", stuck.blocking_points);
    assert!(nav.plan().unwrap().events.is_empty(), "stuck is raised once");

    let events = s.touch(&mut nav, 1.0);
    let [NavEvent::Refined(r)] = events.as_slice() else { panic!("{:?}", kinds(&events)) };
    assert!(r.report.row.is_some(), "{}", r.report.guard);
    assert!(r.cells_cleared > 0 && r.path_open);
    assert!(nav.stuck().is_none(), "a refinement that adds a row clears the stuck state");
    assert!(!lethal(&nav, LEAVES.0, LEAVES.1), "the leaves are passable at once");
    assert!(lethal(&nav, WALL.0, WALL.1), "the wall stays lethal");
    let planned = nav.plan().unwrap();
    let plantnav::planner::PlanOutcome::Path(path) = &planned.outcome else { panic!("no path after the touch") };
    assert!(path.waypoints.iter().all(|w| w.1.abs() < 0.5), "never through a wall: {:?}", path.waypoints);

    // Undo: the leaves are lethal again; stuck is raised anew.
    assert!(nav.undo_refinement().unwrap());
    assert!(lethal(&nav, LEAVES.0, LEAVES.1));
    let planned = nav.plan().unwrap();
    assert!(matches!(planned.events.as_slice(), [NavEvent::Stuck(_)]), "{:?}", kinds(&planned.events));
    assert!(!nav.undo_refinement().unwrap(), "nothing left to undo");
}

#[test]
fn stuck_then_unstuck_follows_the_path() {
    let s = row_end();
    // Anchoring off, so that a reloaded row speaks again (see below).
    let mut c = config();
    c.refine.anchor_radius = f64::INFINITY;
    let mut nav = s.navigator_with(c, 2);
    let events = nav.plan().unwrap().events;
    assert!(matches!(events.as_slice(), [NavEvent::Stuck(_)]), "{:?}", kinds(&events));
    s.touch(&mut nav, 1.0);
    // The refinement cleared the latch, so the path raises no Unstuck.
    let planned = nav.plan().unwrap();
    assert!(planned.outcome.is_path() && planned.events.is_empty(), "{:?}", kinds(&planned.events));
    // Stuck, then the way opens without a refinement (undo, then redo by
    // loading the head): Unstuck with the path's length.
    let dir = tempfile::tempdir().unwrap();
    nav.save_head(&dir.path().join("h.json")).unwrap();
    nav.undo_refinement().unwrap();
    assert!(matches!(nav.plan().unwrap().events.as_slice(), [NavEvent::Stuck(_)]));
    nav.load_head(&dir.path().join("h.json")).unwrap();
    let events = nav.plan().unwrap().events;
    let [NavEvent::Unstuck { path_length, .. }] = events.as_slice() else { panic!("{:?}", kinds(&events)) };
    assert!(*path_length > 2.0);
    // A new goal clears the stuck state.
    nav.undo_refinement().unwrap();
    nav.plan().unwrap();
    assert!(nav.stuck().is_some());
    nav.set_goal(Point2::new(0.8, 0.0)).unwrap();
    assert!(nav.stuck().is_none(), "a new goal clears the stuck state");
    assert!(nav.plan().unwrap().events.is_empty());
}

#[test]
fn a_report_whose_named_cells_cleared_is_raised_anew_for_what_blocks_now() {
    // Stuck at the leaves; then they are gone (pushed aside, say) and a
    // second patch behind them closes the way. The first report's cells
    // are free now, so the robot names what blocks it instead of waiting
    // for a touch on cells that no longer hold anything.
    // The walls are surveyed structure, never blamed; the patches hang
    // above the floor layer, so that all of their cells are touchable.
    let wall = |y0, y1| LabelledBox::new([0.3, y0, 0.0], [3.5, y1, 0.8], SemanticClass::ArtificialObject, 0.0);
    let aisle = SyntheticScene::ground_only().with_box(wall(0.5, 0.9)).with_box(wall(-0.9, -0.5));
    let leaves = LabelledBox::new([2.0, -0.5, 0.1], [2.3, 0.5, 0.4], SemanticClass::Plant, 0.2);
    let s = RowEnd { scene: aisle.clone().with_box(leaves), ..row_end() };
    let g = *Navigator::new(config()).unwrap().costmap().geometry();
    let walls = (0..g.len())
        .map(|n| {
            let (x, y) = g.cell_centre(n as u32 % g.width, n as u32 / g.width);
            100 * i8::from((0.3..3.5).contains(&x) && (0.45..0.95).contains(&y.abs()))
        })
        .collect();
    let grid = plantnav::costmap::OccupancyGridData { geometry: g, data: walls };
    let mut nav = Navigator::new(config()).unwrap().with_head(toy_head()).unwrap().with_known_structure(grid).unwrap();
    nav.set_goal(Point2::new(2.8, 0.0)).unwrap();
    for i in 0..3 {
        s.step(&mut nav, f64::from(i) * DT);
    }
    let events = nav.plan().unwrap().events;
    let [NavEvent::Stuck(first)] = events.as_slice() else { panic!("{:?}", kinds(&events)) };
    assert!(first.blocking_points.iter().all(|p| p[0] < 2.45), "{:?}", first.blocking_points);
    assert!(first.causes.iter().all(BlockingCause::touchable), "{:?}", first.causes);
    let patch = LabelledBox::new([2.5, -0.5, 0.1], [2.6, 0.5, 0.4], SemanticClass::Plant, 0.2);
    let later = RowEnd { scene: aisle.with_box(patch), ..row_end() };
    let mut events = Vec::new();
    for i in 0..15 {
        let stamp = 1.0 + f64::from(i) * DT;
        nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, stamp).unwrap();
        nav.observe_output(later.keyframe(stamp)).unwrap();
        events.extend(nav.plan().unwrap().events);
    }
    assert!(!lethal(&nav, LEAVES.0, LEAVES.1), "the leaves' cells are cleared");
    let [NavEvent::Stuck(again)] = events.as_slice() else { panic!("{:?}", kinds(&events)) };
    assert!(again.blocking_points.iter().any(|p| (2.45..2.65).contains(&p[0])), "{:?}", again.blocking_points);
    assert!(nav.plan().unwrap().events.is_empty(), "raised once");
}

#[test]
fn touches_that_teach_nothing_say_why() {
    let s = row_end();
    // No head: nothing to refine.
    let mut bare = Navigator::new(config()).unwrap();
    let e = bare.hand(&s.hand(), 0.0).unwrap();
    assert!(matches!(e, Some(NavEvent::TouchIgnored { reason: TouchIgnoredReason::NoHead, .. })), "{e:?}");
    assert!(matches!(bare.observe_output(s.keyframe(0.0)), Err(NavigatorError::NoHead)));

    let mut nav = s.navigator(2);
    // No cached frame near the stamp.
    let e = nav.hand(&s.hand(), 50.0).unwrap();
    assert!(matches!(e, Some(NavEvent::TouchIgnored { reason: TouchIgnoredReason::NoFrame, .. })), "{e:?}");
    // A hand in the air: no depth around the keypoint (above the horizon).
    let sky = HandKeypoint { u: 80.0, v: 1.0, confidence: 0.9 };
    let e = nav.hand(&sky, DT).unwrap();
    assert!(matches!(e, Some(NavEvent::TouchIgnored { reason: TouchIgnoredReason::NoHandDepth, .. })), "{e:?}");
    // Not confident.
    let unsure = HandKeypoint { confidence: 0.1, ..s.hand() };
    let e = nav.hand(&unsure, DT).unwrap();
    assert!(matches!(e, Some(NavEvent::TouchIgnored { reason: TouchIgnoredReason::NoHandDepth, .. })), "{e:?}");
    // Before the robot is stuck a touch has nothing to teach.
    let e = nav.hand(&s.hand(), DT).unwrap();
    assert!(matches!(e, Some(NavEvent::TouchIgnored { reason: TouchIgnoredReason::NotBlocked, .. })), "{e:?}");
    nav.plan().unwrap();
    // A hand over the bare floor: nothing the map held is within reach.
    let floor = HandKeypoint { u: 80.0, v: 110.0, confidence: 0.9 };
    let e = nav.hand(&floor, DT).unwrap();
    assert!(matches!(e, Some(NavEvent::TouchIgnored { reason: TouchIgnoredReason::NothingTouched, .. })), "{e:?}");
    // Touching the leaves again once they are plant: already plant.
    s.touch(&mut nav, 1.0);
    let events = s.touch(&mut nav, 3.0);
    let ignored =
        events.iter().any(|e| matches!(e, NavEvent::TouchIgnored { reason: TouchIgnoredReason::AlreadyPlant, .. }));
    assert!(ignored, "{:?}", kinds(&events));
}

#[test]
fn bad_frames_are_dropped_with_the_reason() {
    let s = row_end();
    let mut nav = s.navigator(3);
    let before = nav.costmap().clone();
    let update = nav.observe_output(s.keyframe(0.1)).unwrap();
    let [NavEvent::FrameDropped { reason, .. }] = update.events.as_slice() else {
        panic!("{:?}", kinds(&update.events))
    };
    assert!(reason.contains("older"), "{reason}");
    let mut k = s.keyframe(10.0);
    k.t_map_camera.translation.x = f64::NAN;
    let update = nav.observe_output(k).unwrap();
    assert!(matches!(update.events.as_slice(), [NavEvent::FrameDropped { .. }]), "{:?}", update.events);
    let mut k = s.keyframe(f64::NAN);
    k.stamp = f64::NAN;
    assert!(!nav.observe_output(k).unwrap().events.is_empty());
    assert_eq!(nav.costmap(), &before, "a dropped frame changes nothing");
}

#[test]
fn bad_settings_and_requests_name_the_problem() {
    let mut c = config();
    c.robot.footprint = [0.5, f64::NAN];
    assert!(Navigator::new(c).unwrap_err().to_string().contains("robot.footprint"));
    let mut c = config();
    c.costmap.resolution = 1e-9;
    assert!(Navigator::new(c).unwrap_err().to_string().contains("costmap.resolution"));
    let mut c = config();
    c.costmap.size = [1e6, 20.0];
    assert!(Navigator::new(c).unwrap_err().to_string().contains("costmap.size[0]"));
    // A NaN or negative inflation radius used to be widened to the robot's.
    for bad in [f64::NAN, -5.0, 1e9] {
        let mut c = config();
        c.costmap.inflation_radius = bad;
        let e = Navigator::new(c).unwrap_err().to_string();
        assert!(e.contains("costmap.inflation_radius"), "{e}");
    }
    let mut c = config();
    c.robot.footprint = [0.5, 1e6];
    assert!(Navigator::new(c).unwrap_err().to_string().contains("robot.footprint"));
    let mut c = config();
    c.progress.movement_time_allowance = -1.0;
    assert!(Navigator::new(c).unwrap_err().to_string().contains("movement_time_allowance"));
    let mut c = config();
    c.refine.frames = 0;
    assert!(Navigator::new(c).unwrap_err().to_string().contains("refine"));
    for bad in [f64::NAN, -1.0, 1e4] {
        let mut c = config();
        c.planner.wait_for_movers_s = bad;
        let e = Navigator::new(c).unwrap_err().to_string();
        assert!(e.contains("planner.wait_for_movers_s"), "{e}");
    }

    let mut nav = Navigator::new(config()).unwrap();
    assert!(matches!(nav.plan(), Err(NavigatorError::NotReady("goal"))));
    assert!(nav.set_goal(Point2::new(50.0, 0.0)).unwrap_err().to_string().contains("not inside the costmap"));
    nav.set_goal(Point2::new(1.0, 0.0)).unwrap();
    assert!(matches!(nav.plan(), Err(NavigatorError::NotReady("base_pose"))));
    let nan = BasePose { position: Point2::new(f64::NAN, 0.0), yaw: 0.0 };
    assert!(nav.set_base_pose(nan, 0.0).is_err());
    // The robot off the map is a planner error, not "stuck".
    nav.set_base_pose(BasePose { position: Point2::new(-30.0, 0.0), yaw: 0.0 }, 0.0).unwrap();
    assert!(matches!(nav.plan(), Err(NavigatorError::Plan(_))));
    assert!(nav.stuck().is_none());
}

#[test]
fn no_progress_while_driving_is_stuck_and_waiting_is_not() {
    let s = row_end();
    let mut nav = s.navigator(1);
    nav.set_goal(Point2::new(0.8, 0.0)).unwrap();
    let pose = BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 };
    // Waiting (no speed) for 10 s: not stuck.
    for i in 0..50 {
        nav.set_base_pose(pose, f64::from(i) * DT).unwrap();
        assert!(nav.check_progress(0.0, 0.0).unwrap().is_none());
    }
    // Driving without moving: stuck after 4 s, naming cells ahead.
    let mut raised = None;
    for i in 50..80 {
        nav.set_base_pose(pose, f64::from(i) * DT).unwrap();
        if let Some(e) = nav.check_progress(0.3, 0.0).unwrap() {
            raised.get_or_insert((i, e));
        }
    }
    let (i, NavEvent::Stuck(r)) = raised.expect("no progress") else { panic!() };
    assert_eq!(r.reason, StuckReason::NoProgress);
    assert!((70..=72).contains(&i), "after the 4 s allowance, at step {i}");
    assert_eq!(nav.stuck(), Some(StuckReason::NoProgress));
}

#[test]
fn a_blocked_turn_on_the_spot_is_stuck_and_a_free_one_is_not() {
    let s = row_end();
    let mut nav = s.navigator(1);
    nav.set_goal(Point2::new(0.8, 0.0)).unwrap();
    // Turning at 1 rad/s on the spot for 10 s: progress all along.
    for i in 0..50 {
        let yaw = f64::from(i) * DT;
        nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw }, f64::from(i) * DT).unwrap();
        assert!(nav.check_progress(0.0, 1.0).unwrap().is_none(), "a free turn at step {i}");
    }
    // The same command with the heading held (a corner against a leg).
    let pose = BasePose { position: Point2::new(0.0, 0.0), yaw: 1.0 };
    let raised = (50..80).find_map(|i| {
        nav.set_base_pose(pose, f64::from(i) * DT).unwrap();
        nav.check_progress(0.0, 1.0).unwrap().map(|e| (i, e))
    });
    let (i, NavEvent::Stuck(r)) = raised.expect("a blocked turn is no progress") else { panic!() };
    assert_eq!(r.reason, StuckReason::NoProgress);
    assert!((70..=72).contains(&i), "after the 4 s allowance, at step {i}");
}

#[test]
fn reset_and_the_head_round_trip() {
    let s = row_end();
    let mut nav = s.navigator(3);
    nav.plan().unwrap();
    s.touch(&mut nav, 1.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("heads/refined.json");
    nav.save_head(&path).unwrap();
    nav.reset().unwrap();
    assert!(nav.voxel_map().is_empty() && nav.goal().is_none());
    assert_eq!(nav.head().unwrap().imprinted_rows(), 1, "reset keeps the head");

    // A fresh navigator with the saved head: its row has no anchor in this
    // map, so the leaves stay lethal until a touch here teaches again.
    let mut fresh = s.navigator(0);
    fresh.load_head(&path).unwrap();
    for i in 0..3 {
        s.step(&mut fresh, f64::from(i) * DT);
    }
    assert_eq!(fresh.head().unwrap().imprinted_rows(), 1);
    assert!(lethal(&fresh, LEAVES.0, LEAVES.1) && lethal(&fresh, WALL.0, WALL.1));
    fresh.plan().unwrap();
    s.touch(&mut fresh, 1.0);
    assert!(!lethal(&fresh, LEAVES.0, LEAVES.1) && lethal(&fresh, WALL.0, WALL.1));
    // With anchoring off, the saved head sees the leaves as passable at once.
    let mut c = config();
    c.refine.anchor_radius = f64::INFINITY;
    let mut fresh = s.navigator_with(c, 0);
    fresh.load_head(&path).unwrap();
    for i in 0..3 {
        s.step(&mut fresh, f64::from(i) * DT);
    }
    assert!(!lethal(&fresh, LEAVES.0, LEAVES.1) && lethal(&fresh, WALL.0, WALL.1));
    assert!(fresh.load_head(&dir.path().join("missing.json")).unwrap_err().to_string().contains("missing.json"));

    // With a head output, every refinement is saved.
    let out = dir.path().join("auto.json");
    let mut nav = s.navigator(0).with_head_output(&out);
    for i in 0..3 {
        s.step(&mut nav, f64::from(i) * DT);
    }
    nav.plan().unwrap();
    s.touch(&mut nav, 1.0);
    assert_eq!(plantnav::head::CosineHead::load(&out).unwrap().imprinted_rows(), 1);
}

#[test]
fn a_blocked_robot_looks_at_what_a_touch_or_a_fresh_view_can_change() {
    // Named for touching: what the head calls artificial. Looked at as
    // well: where a person is (they may have left). Neither: the surveyed
    // structure and a flat face, which no view or touch changes.
    let causes = vec![
        BlockingCause::Person { voxels: 4 },
        BlockingCause::Artificial { voxels: 2 },
        BlockingCause::KnownStructure,
        BlockingCause::FlatFace { voxels: 3 },
    ];
    let stuck = StuckReport {
        time: 1.0,
        reason: StuckReason::NoPath,
        blocking_cells: vec![(0, 0), (1, 0), (2, 0), (3, 0)],
        blocking_points: vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]],
        blocking_voxels: 9,
        causes,
    };
    assert_eq!(stuck.touch_points().collect::<Vec<_>>(), vec![[1.0, 0.0]]);
    assert_eq!(stuck.look_points().collect::<Vec<_>>(), vec![[0.0, 0.0], [1.0, 0.0]]);
}

#[test]
fn a_person_in_the_way_is_never_named_nor_touched() {
    // A person detector sees someone standing in the leaves: those cells
    // block as "a person", are not named for touching, and a hand on
    // them marks nothing (the person's own voxels are never the plant).
    let s = row_end();
    let mut nav = s.navigator(3);
    let standing = LabelledBox::new([1.99, -0.51, 0.0], [2.31, 0.51, 0.5], SemanticClass::ArtificialObject, 0.0);
    let person = |k: &mut Keyframe| k.people = Some(standing.mask_of(&k.depth, &k.intrinsics, &k.t_map_camera));
    for i in 3..8 {
        let stamp = f64::from(i) * DT;
        nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, stamp).unwrap();
        let mut k = s.keyframe(stamp);
        person(&mut k);
        nav.observe_output(k).unwrap();
    }
    // The leaves' cell blocks because of the person in it.
    let layer = PlantLayer::new(config().costmap.plant_layer);
    let g = *nav.costmap().geometry();
    let (i, j) = g.world_to_cell(LEAVES.0, LEAVES.1).unwrap();
    assert!(lethal(&nav, LEAVES.0, LEAVES.1));
    assert!(layer.explain_cell(nav.voxel_map(), &g, i, j).person > 0, "no person voxels in the leaves' cell");
    let planned = nav.plan().unwrap();
    let [NavEvent::Stuck(stuck)] = planned.events.as_slice() else { panic!("{:?}", planned.events) };
    // No cell with a person in it is named for touching.
    for p in stuck.touch_points() {
        let (i, j) = g.world_to_cell(p[0], p[1]).unwrap();
        assert_eq!(layer.explain_cell(nav.voxel_map(), &g, i, j).person, 0, "{p:?}: a person is named to touch");
    }
    let looks: Vec<[f64; 2]> = stuck.look_points().collect();
    assert!(stuck.touch_points().all(|p| looks.contains(&p)), "a blocked robot looks at what it names");
    let stamp = 8.0 * DT;
    nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, stamp).unwrap();
    let mut k = s.keyframe(stamp);
    person(&mut k);
    nav.observe_output(k).unwrap();
    let e = nav.hand(&s.hand(), stamp).unwrap();
    assert!(matches!(e, Some(NavEvent::TouchIgnored { reason: TouchIgnoredReason::NothingTouched, .. })), "{e:?}");
}

#[test]
fn the_fringe_beside_a_person_is_never_named_and_is_named_once_they_left() {
    // Leaves across the whole floor, 2 m ahead (hanging above the floor
    // layer); the detector's mask covers someone standing in them at y in
    // [-0.35, 0.1], their outline missed (the mask ends there, the leaves
    // go on). What the head calls artificial within PERSON_FRINGE_M of the
    // person's cells is their fringe; beyond, the leaves are for a touch.
    let leaves = LabelledBox::new([2.0, -1.2, 0.15], [2.3, 1.2, 0.5], SemanticClass::Plant, 0.2);
    let s = RowEnd { scene: SyntheticScene::ground_only().with_box(leaves), ..row_end() };
    let body = LabelledBox::new([1.99, -0.35, 0.0], [2.31, 0.1, 0.6], SemanticClass::ArtificialObject, 0.0);
    // The synthetic leaves are a box: its face is flat.
    let mut c = config();
    c.refine.flat_surfaces.enabled = false;
    let mut nav = s.navigator_with(c, 0);
    let frame = |nav: &mut Navigator, i: u32, with_person: bool| {
        let stamp = f64::from(i) * DT;
        nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, stamp).unwrap();
        let mut k = s.keyframe(stamp);
        if with_person {
            k.people = Some(body.mask_of(&k.depth, &k.intrinsics, &k.t_map_camera));
        }
        nav.observe_output(k).unwrap();
    };
    for i in 0..8 {
        frame(&mut nav, i, true);
    }
    // On the leaves' front face: in the person (their mask's edge cell
    // included), their fringe two cells on, beyond it.
    let (x, inside, fringe, beyond) = (2.025, 0.125, 0.225, 0.275);
    assert!(matches!(nav.cause_at(x, inside), Some(BlockingCause::Person { .. })), "{:?}", nav.cause_at(x, inside));
    let beside = nav.cause_at(x, fringe).unwrap();
    assert!(matches!(beside, BlockingCause::BesidePerson { .. }) && !beside.touchable(), "{beside:?}");
    assert!(beside.to_string().contains("beside a person"), "{beside}");
    let leaf = nav.cause_at(x, beyond).unwrap();
    assert!(matches!(leaf, BlockingCause::Artificial { .. }) && leaf.touchable(), "{leaf:?}");
    assert_eq!(nav.cause_at(99.0, 0.0), None, "outside the costmap");
    // The stuck report names the leaves beyond the fringe and looks at it.
    let planned = nav.plan().unwrap();
    let [NavEvent::Stuck(stuck)] = planned.events.as_slice() else { panic!("{:?}", planned.events) };
    let touch: Vec<[f64; 2]> = stuck.touch_points().collect();
    assert!(touch.iter().any(|p| (p[1] - beyond).abs() < 1e-6), "{touch:?} {:?}", stuck.causes);
    assert!(touch.iter().all(|p| p[1] > fringe + 0.01), "named beside a person: {touch:?}");
    assert!(fringe - inside <= PERSON_FRINGE_M + 1e-9);
    let fringe_cells: Vec<[f64; 2]> = stuck
        .blocking_points
        .iter()
        .zip(&stuck.causes)
        .filter(|(_, c)| matches!(c, BlockingCause::BesidePerson { .. }))
        .map(|(p, _)| *p)
        .collect();
    assert!(!fringe_cells.is_empty(), "{:?}", stuck.causes);
    let looks: Vec<[f64; 2]> = stuck.look_points().collect();
    assert!(fringe_cells.iter().all(|p| looks.contains(p)), "a blocked robot looks at a person's fringe");
    // They leave: once the map has seen their place without them, the
    // robot says again what blocks it (it had named cells a touch can
    // free, so only their leaving says it), naming where they stood.
    let mut again = None;
    for i in 8..24 {
        frame(&mut nav, i, false);
        if let [NavEvent::Stuck(r)] = nav.plan().unwrap().events.as_slice() {
            again = Some(r.clone());
            break;
        }
    }
    let again = again.expect("no new stuck report once the person left");
    assert!(again.touch_points().any(|p| p[1] <= fringe + 1e-6), "{:?}", again.causes);
}

#[test]
fn what_is_called_artificial_beside_an_object_is_never_named() {
    // The leaves of the fringe test, no one in them; the body met something
    // rigid in their front face. The cells round that cell (OBJECT_FRINGE_M)
    // are taken for the same object and never named; beyond, the leaves are.
    let leaves = LabelledBox::new([2.0, -1.2, 0.15], [2.3, 1.2, 0.5], SemanticClass::Plant, 0.2);
    let s = RowEnd { scene: SyntheticScene::ground_only().with_box(leaves), ..row_end() };
    let mut c = config();
    c.refine.flat_surfaces.enabled = false;
    let mut nav = s.navigator_with(c, 0);
    for i in 0..8 {
        let stamp = f64::from(i) * DT;
        nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, stamp).unwrap();
        nav.observe_output(s.keyframe(stamp)).unwrap();
    }
    let (x, at, fringe, beyond) = (2.025, 0.025, 0.125, 0.175);
    let leaf = nav.cause_at(x, fringe).unwrap();
    assert!(matches!(leaf, BlockingCause::Artificial { .. }), "before the contact: {leaf:?}");
    nav.contact(Point3::new(x, at, 0.3), 7.0 * DT).unwrap();
    assert!(matches!(nav.cause_at(x, at), Some(BlockingCause::Contact { .. })), "{:?}", nav.cause_at(x, at));
    let beside = nav.cause_at(x, fringe).unwrap();
    assert!(matches!(beside, BlockingCause::BesideObject { .. }) && !beside.touchable(), "{beside:?}");
    assert!(beside.to_string().contains("beside an object"), "{beside}");
    assert!(fringe - at <= OBJECT_FRINGE_M + 1e-9);
    let leaf = nav.cause_at(x, beyond).unwrap();
    assert!(matches!(leaf, BlockingCause::Artificial { .. }) && leaf.touchable(), "{leaf:?}");
    // The stuck report names leaves, never what lies beside the contact.
    let planned = nav.plan().unwrap();
    let [NavEvent::Stuck(stuck)] = planned.events.as_slice() else { panic!("{:?}", planned.events) };
    assert!(stuck.touch_points().next().is_some(), "{:?}", stuck.causes);
    let close = |p: [f64; 2]| (p[0] - x).abs() <= OBJECT_FRINGE_M + 1e-6 && (p[1] - at).abs() <= OBJECT_FRINGE_M + 1e-6;
    assert!(stuck.touch_points().all(|p| !close(p)), "named beside an object: {:?}", stuck.causes);
}

#[test]
fn a_saved_map_loads_into_a_new_navigator_with_the_same_costmap() {
    // A robot that comes back: the map of the last run, its costmap rebuilt
    // from it before any frame; a map made with other settings is refused.
    let s = row_end();
    let nav = s.navigator(3);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("greenhouse.pnvm");
    nav.save_map(&path).unwrap();
    let mut again = Navigator::new(config()).unwrap().with_head(toy_head()).unwrap();
    again.load_map(&path).unwrap();
    assert_eq!(again.voxel_map().len(), nav.voxel_map().len());
    assert_eq!(again.costmap().costs(), nav.costmap().costs(), "the same costmap");
    assert!(lethal(&again, LEAVES.0, LEAVES.1) && lethal(&again, WALL.0, WALL.1));
    // It fuses on: a later frame is taken, not dropped as older than the last.
    s.step(&mut again, 3.0 * DT);
    let mut other = config();
    other.costmap.resolution = 0.1;
    let mut coarse = Navigator::new(other).unwrap();
    let e = coarse.load_map(&path).unwrap_err().to_string();
    assert!(e.contains("mapped with") && e.contains("voxel_size: 0.05"), "{e}");
    assert!(coarse.load_map(&dir.path().join("none.pnvm")).is_err());
}

#[test]
fn leaves_with_a_flat_face_block_as_a_flat_face_and_are_never_named() {
    // The synthetic leaves are a box: judged as far as 3 m, their front
    // face is flat, so whatever the head calls it no touch can free its
    // core (the face without the rims a leaf resting on it could reach),
    // and no cell holding it is named for touching.
    let s = row_end();
    let mut config = config();
    config.refine.flat_surfaces.max_range_m = 3.0;
    let mut nav = s.navigator_with(config, 5);
    let layer = PlantLayer::new(config.costmap.plant_layer);
    let g = *nav.costmap().geometry();
    let (i, j) = g.world_to_cell(LEAVES.0, LEAVES.1).unwrap();
    assert!(lethal(&nav, LEAVES.0, LEAVES.1));
    assert!(layer.explain_cell(nav.voxel_map(), &g, i, j).flat_face > 0, "no flat-face voxels in the leaves' cell");
    let planned = nav.plan().unwrap();
    let [NavEvent::Stuck(stuck)] = planned.events.as_slice() else { panic!("{:?}", planned.events) };
    let flat = stuck.causes.iter().filter(|c| matches!(c, BlockingCause::FlatFace { .. })).count();
    assert!(2 * flat > stuck.causes.len(), "{:?}", stuck.causes);
    // A hand on the face teaches nothing: its pixels are known not plant.
    let events = s.touch(&mut nav, 5.0 * DT);
    assert!(
        events.iter().any(|e| matches!(e, NavEvent::TouchIgnored { reason: TouchIgnoredReason::LooksLikeObject, .. })),
        "{:?}",
        kinds(&events)
    );
    assert_eq!(nav.refiner().unwrap().head().imprinted_rows(), 0);
    assert!(lethal(&nav, LEAVES.0, LEAVES.1));
}

#[test]
fn a_hand_resting_on_the_leaves_marks_them_though_it_returns_from_their_voxels() {
    // The person detector's mask covers the hand, and the hand lies on the
    // leaves: its returns fall in the leaves' own voxels. No person stood
    // there in the view from before the hand came, so they are what was
    // touched (the masks leave the hand's pixels out).
    let s = row_end();
    let hand = LabelledBox::new([1.95, -0.1, 0.1], [2.06, 0.1, 0.3], SemanticClass::ArtificialObject, 0.0);
    let mut nav = s.navigator(0);
    // The detector runs on every frame; the hand comes at 1.2 s.
    let frame = |nav: &mut Navigator<'_>, stamp: f64, with_hand: bool| {
        nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, stamp).unwrap();
        let mut k = s.keyframe(stamp);
        let mask = hand.mask_of(&k.depth, &k.intrinsics, &k.t_map_camera);
        assert!(mask.iter().any(|p| *p), "the hand is in view");
        k.people = Some(if with_hand { mask } else { vec![false; mask.len()] });
        nav.observe_output(k).unwrap();
    };
    for i in 0..3 {
        frame(&mut nav, f64::from(i) * DT, false);
    }
    nav.plan().unwrap();
    let events: Vec<NavEvent> = (1..=5)
        .filter_map(|i| {
            let stamp = 1.0 + f64::from(i) * DT;
            frame(&mut nav, stamp, true);
            nav.hand(&s.hand(), stamp).unwrap()
        })
        .collect();
    let [NavEvent::Refined(r)] = events.as_slice() else { panic!("{:?}", kinds(&events)) };
    assert!(r.report.row.is_some(), "{}", r.report.guard);
}

#[test]
fn a_hand_that_moves_on_to_other_leaves_starts_a_new_touch() {
    // The helper touches leaves on the right, then within a second those
    // on the left, which the robot saw only after the first touch began
    // (it turned to face them). They were there before this hand came.
    let s = row_end();
    let left = LabelledBox::new([1.6, -0.45, 0.0], [1.75, -0.1, 0.4], SemanticClass::Plant, 0.2);
    let turned = RowEnd { scene: s.scene.clone().with_box(left), ..row_end() };
    let mut nav = s.navigator(3);
    nav.plan().unwrap();
    let on = |x: f64, y: f64| {
        let (u, v) = s.camera.project(&(s.t_map_camera.inverse() * Point3::new(x, y, 0.2))).unwrap();
        HandKeypoint { u, v, confidence: 0.9 }
    };
    let step = |nav: &mut Navigator<'_>, scene: &RowEnd, stamp: f64| {
        nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, stamp).unwrap();
        nav.observe_output(scene.keyframe(stamp)).unwrap();
    };
    for stamp in [0.6, 0.8] {
        step(&mut nav, &s, stamp);
        nav.hand(&on(2.0, 0.3), stamp).unwrap();
    }
    // The left leaves come into view at 1.0 s; the hand reaches them at 1.4 s.
    step(&mut nav, &turned, 1.0);
    step(&mut nav, &turned, 1.2);
    for stamp in [1.4, 1.6] {
        step(&mut nav, &turned, stamp);
        let e = nav.hand(&on(1.6, -0.3), stamp).unwrap();
        let nothing = matches!(e, Some(NavEvent::TouchIgnored { reason: TouchIgnoredReason::NothingTouched, .. }));
        assert!(!nothing, "at {stamp} s the left leaves were taken for something the hand brought");
    }
}

#[test]
fn what_the_body_meets_among_passable_leaves_is_lethal_for_good_and_never_named() {
    // A touch has made the leaves passable; pushing through them, the body
    // meets a post the camera cannot see (inside the leaves).
    let s = row_end();
    let mut nav = s.navigator(3);
    nav.plan().unwrap();
    let events = s.touch(&mut nav, 1.0);
    assert!(matches!(events.as_slice(), [NavEvent::Refined(r)] if r.path_open), "{:?}", kinds(&events));
    let post = Point3::new(LEAVES.0, 0.02, 0.25);
    assert!(!lethal(&nav, post.x, post.y), "passable leaves before the contact");
    let NavEvent::Contact { at, cell_was, .. } = nav.contact(post, 2.4).unwrap() else { panic!("not a contact event") };
    assert_eq!(at, post);
    assert!(cell_was.is_some_and(|c| c < LETHAL_OBSTACLE), "the map had it passable: {cell_was:?}");
    assert!(lethal(&nav, post.x, post.y), "lethal at once");
    // Fresh frames (the leaves, passable under the refined head) and
    // another touch on the leaves do not free it.
    for i in 0..5 {
        s.step(&mut nav, 2.6 + f64::from(i) * DT);
    }
    s.touch(&mut nav, 3.6);
    assert!(lethal(&nav, post.x, post.y), "still lethal after frames and a touch");
    let planned = nav.plan().unwrap();
    match &planned.outcome {
        plantnav::planner::PlanOutcome::Path(p) => {
            assert!(p.waypoints.iter().all(|w| (w.0 - post.x).hypot(w.1 - post.y) > 0.1), "{:?}", p.waypoints)
        }
        plantnav::planner::PlanOutcome::Blocked(_) => {
            let [NavEvent::Stuck(stuck)] = planned.events.as_slice() else { panic!("{:?}", kinds(&planned.events)) };
            let g = nav.costmap().geometry();
            let cell = g.world_to_cell(post.x, post.y).unwrap();
            if let Some(k) = stuck.blocking_cells.iter().position(|c| *c == cell) {
                assert!(matches!(stuck.causes[k], BlockingCause::Contact { voxels: 1 }), "{:?}", stuck.causes[k]);
            }
            assert!(stuck.touch_points().all(|p| (p[0] - post.x).hypot(p[1] - post.y) > 0.04), "never named");
        }
    }
    let e = nav.contact(Point3::new(2.0, f64::INFINITY, 0.2), 5.0).unwrap_err();
    assert!(e.to_string().contains("finite"), "{e}");
    let e = nav.contact(Point3::new(2.0, 0.3, 1.5), 5.0).unwrap_err();
    assert!(e.to_string().contains("band"), "above the robot: {e}");
    // A stamp far from the frames' (an unstamped bumper message says 0 s
    // while ROS frames say 1.7e9 s) is refused.
    let e = nav.contact(Point3::new(2.0, 0.3, 0.2), 60.0).unwrap_err();
    assert!(e.to_string().contains("from the last frame"), "{e}");
}

#[test]
fn a_blocking_cause_serialises_as_its_kind_and_counts() {
    let json = |c: BlockingCause| serde_json::to_value(c).unwrap();
    assert_eq!(json(BlockingCause::KnownStructure), serde_json::json!({"kind": "known_structure"}));
    assert_eq!(
        json(BlockingCause::UntraversablePlant { voxels: 3, traversability: 0.25 }),
        serde_json::json!({"kind": "untraversable_plant", "voxels": 3, "traversability": 0.25})
    );
    assert_eq!(
        json(BlockingCause::BesidePerson { voxels: 2 }),
        serde_json::json!({"kind": "beside_person", "voxels": 2})
    );
}

/// Open floor; with `mover`, something 0.4 m tall stands across all of it
/// 1.4 m ahead (seen whole, so there is no way round it). Lower than the
/// camera: the rays that would clear a taller one's voxels near the
/// camera's height meet this scene's endless floor only at grazing angles.
fn open_aisle(mover: bool) -> RowEnd {
    let mut scene = SyntheticScene::ground_only();
    if mover {
        scene =
            scene.with_box(LabelledBox::new([1.4, -1.5, 0.0], [1.7, 1.5, 0.4], SemanticClass::ArtificialObject, 0.0));
    }
    RowEnd { scene, ..row_end() }
}

/// Frames of `scene` from `from` for `seconds`, planning after each: the
/// plans' holds and events.
fn watch(scene: &RowEnd, nav: &mut Navigator<'_>, from: f64, seconds: f64) -> (Vec<bool>, Vec<NavEvent>) {
    let (mut holds, mut events) = (Vec::new(), Vec::new());
    for i in 0..(seconds / DT).round() as usize {
        scene.step(nav, from + i as f64 * DT);
        let planned = nav.plan().unwrap();
        holds.push(planned.hold);
        events.extend(planned.events);
    }
    (holds, events)
}

#[test]
fn something_that_steps_into_the_open_aisle_is_waited_for_then_reported() {
    let (open, closed) = (open_aisle(false), open_aisle(true));
    let mut nav = open.navigator(2);
    assert!(nav.plan().unwrap().outcome.is_path(), "the aisle is open");
    let wait = config().planner.wait_for_movers_s;
    // It stays: the robot holds still for `wait_for_movers_s`, then says
    // it is stuck (the aisle is closed: no detour).
    let (holds, events) = watch(&closed, &mut nav, 1.0, wait + 2.0);
    assert!(holds[0], "the first plan after it stepped in holds");
    assert!(
        matches!(events.first(), Some(NavEvent::Waiting { cells, .. }) if !cells.is_empty()),
        "{:?}",
        kinds(&events)
    );
    let held = holds.iter().take_while(|&&h| h).count() as f64 * DT;
    assert!((wait - DT..=wait + DT).contains(&held), "held {held} s for a {wait} s wait");
    assert!(holds.iter().skip_while(|&&h| h).all(|&h| !h), "the wait is spent once: {holds:?}");
    let stuck = events.iter().filter(|e| matches!(e, NavEvent::Stuck(_))).count();
    assert_eq!(stuck, 1, "then stuck: {:?}", kinds(&events));
}

#[test]
fn something_that_crosses_the_aisle_and_leaves_is_not_reported() {
    let (open, closed) = (open_aisle(false), open_aisle(true));
    let mut nav = open.navigator(2);
    assert!(nav.plan().unwrap().outcome.is_path(), "the aisle is open");
    let (holds, events) = watch(&closed, &mut nav, 1.0, 1.0);
    assert!(holds.iter().all(|&h| h), "holding while it stands there: {holds:?}");
    // It walks on; the camera sees the floor where it stood.
    let (holds, more) = watch(&open, &mut nav, 2.0, 2.0);
    assert!(!holds.last().unwrap(), "{holds:?}");
    assert!(nav.plan().unwrap().outcome.is_path(), "the way is open again");
    let all: Vec<_> = events.iter().chain(&more).cloned().collect();
    assert!(!all.iter().any(|e| matches!(e, NavEvent::Stuck(_))), "never stuck: {:?}", kinds(&all));
}

#[test]
fn what_stood_there_from_the_start_is_not_waited_for() {
    // Never seen as bare floor: an obstacle, not something that moved in.
    // The robot first plans through the unknown, as a robot that has seen
    // nothing yet does, so it has a path for the obstacle to close.
    let closed = open_aisle(true);
    let mut nav = closed.navigator(0);
    nav.set_base_pose(BasePose { position: Point2::new(0.0, 0.0), yaw: 0.0 }, 0.0).unwrap();
    assert!(nav.plan().unwrap().outcome.is_path(), "through unknown cells");
    closed.step(&mut nav, 0.2);
    let planned = nav.plan().unwrap();
    assert!(!planned.hold && !planned.outcome.is_path());
    assert!(matches!(planned.events.as_slice(), [NavEvent::Stuck(_)]), "{:?}", kinds(&planned.events));
}

#[test]
fn a_short_way_round_what_moved_in_is_taken_at_once() {
    // Something steps into one side of the open floor: the new plan passes
    // beside it, less than `DETOUR_M` longer. No hold, no event.
    let open = open_aisle(false);
    let beside = RowEnd {
        scene: SyntheticScene::ground_only().with_box(LabelledBox::new(
            [1.4, 0.05, 0.0],
            [1.7, 0.45, 0.4],
            SemanticClass::ArtificialObject,
            0.0,
        )),
        ..row_end()
    };
    let mut nav = open.navigator(2);
    assert!(nav.plan().unwrap().outcome.is_path());
    let (holds, events) = watch(&beside, &mut nav, 1.0, 1.0);
    assert!(holds.iter().all(|&h| !h), "{holds:?}");
    assert!(events.is_empty(), "{:?}", kinds(&events));
    assert!(nav.plan().unwrap().outcome.is_path());
}

#[test]
fn waiting_can_be_switched_off_and_a_new_goal_forgets_the_old_path() {
    let (open, closed) = (open_aisle(false), open_aisle(true));
    let mut c = config();
    c.planner.wait_for_movers_s = 0.0;
    let mut nav = open.navigator_with(c, 2);
    assert!(nav.plan().unwrap().outcome.is_path());
    let (holds, events) = watch(&closed, &mut nav, 1.0, 0.4);
    assert!(holds.iter().all(|&h| !h), "0 never waits: {holds:?}");
    assert!(matches!(events.first(), Some(NavEvent::Stuck(_))), "{:?}", kinds(&events));

    // With waiting on, a new goal drops the path to the old one: nothing
    // the robot no longer drives towards is waited for.
    let mut nav = open.navigator(2);
    assert!(nav.plan().unwrap().outcome.is_path());
    nav.set_goal(Point2::new(2.8, 0.0)).unwrap();
    assert!(nav.path().is_none());
    closed.step(&mut nav, 1.0);
    let planned = nav.plan().unwrap();
    assert!(!planned.hold, "no path was being followed");
}
