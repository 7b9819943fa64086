//! The simulator: scenario files, determinism, physics, sensing, and the
//! runner's claims on the oracle model.

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use plantnav::camera::PinholeIntrinsics;
use plantnav::frame::SemanticClass;
use plantnav_sim::dataset::DatasetConfig;
use plantnav_sim::oracle::{Confusion, OracleModel};
use plantnav_sim::person::{Person, PersonSpec};
use plantnav_sim::render::NO_LABEL;
use plantnav_sim::robot::{Robot, RobotSpec};
use plantnav_sim::runner::{RunOptions, StayLethal, run_file};
use plantnav_sim::scenario::Scenario;
use plantnav_sim::{CameraRig, Part, Renderer, SensorNoise, SimError, Variety, WorldSpec};

/// A path in the repository (tests run in this crate's folder).
fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

fn scenario_files() -> Vec<PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(repo("sim_scenarios"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

fn rows_world() -> plantnav_sim::World {
    WorldSpec::load(&repo("maps/greenhouse_rows.toml")).unwrap().build().unwrap()
}

fn rig(robot: &Robot) -> CameraRig {
    CameraRig {
        intrinsics: PinholeIntrinsics::from_fov(87f64.to_radians(), 160, 120).unwrap(),
        t_map_camera: robot.t_map_camera(),
    }
}

#[test]
fn every_scenario_file_loads() {
    let files = scenario_files();
    assert!(files.len() >= 6, "{files:?}");
    for f in files {
        Scenario::load(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
    }
}

#[test]
fn open_aisle_reaches_the_goal() {
    let (scenario, report) = run_file(&repo("sim_scenarios/open_aisle.toml"), &RunOptions::default()).unwrap();
    assert!(report.goal_reached, "{report}");
    assert!(report.stuck_events.is_empty(), "{report}");
    assert!(report.failures(&scenario).is_empty(), "{report}");
    assert!(report.timings.render_ms > 0.0);
}

#[test]
fn a_real_obstacle_is_never_planned_through() {
    let dir = tempfile::tempdir().unwrap();
    let options = RunOptions { output_dir: Some(dir.path().into()), ..Default::default() };
    let (scenario, report) = run_file(&repo("sim_scenarios/obstacle_behind_leaves.toml"), &options).unwrap();
    assert!(report.planned_through.is_empty(), "{report}");
    assert!(report.stay_lethal.iter().all(|(_, s)| *s == StayLethal::Lethal), "{report}");
    assert!(report.blocked_before_refinement && !report.goal_reached, "{report}");
    // The crate's face is what blocks the way.
    let stuck = &report.stuck_events[0];
    assert!(stuck.blocking_points.iter().all(|p| (3.6..4.3).contains(&p[0]) && (0.2..1.4).contains(&p[1])), "{report}");
    assert!(report.touch_keypoints > 0, "the touching hand was never seen: {report}");
    assert!(report.failures(&scenario).is_empty(), "{report}");
    for o in &report.outputs {
        assert!(image::open(o).is_ok(), "{} is not an image", o.display());
    }
    assert_eq!(report.outputs.len(), 4, "{report}");
}

#[test]
fn the_leaves_the_oracle_misreads_are_what_closes_the_way_at_the_end() {
    // The oracle calls the flowering overgrowth an artificial object and
    // has no head to refine: by the world's geometry, leaves keep the way
    // closed at the end.
    let (_, report) = run_file(&repo("sim_scenarios/overgrown_row_end.toml"), &RunOptions::default()).unwrap();
    assert!(!report.goal_reached && report.blocked_at_end > 0, "{report}");
    let e = report.end_voxels;
    assert!(e.leaves_seen + e.leaves_unseen > 2 * (e.objects + e.nothing_there), "{e:?}");
}

#[test]
fn rendering_is_deterministic_by_seed() {
    let world = rows_world();
    let robot = Robot::new(RobotSpec::default(), [0.2, 0.8, 0.0]);
    let r = Renderer { seed: 9, ..Default::default() };
    let (a, b) = (r.render(&world, &rig(&robot), 3), r.render(&world, &rig(&robot), 3));
    let bits = |f: &plantnav_sim::RenderedFrame| f.depth.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(a.rgb, b.rgb);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.labels, b.labels);
    let c = Renderer { seed: 10, ..Default::default() }.render(&world, &rig(&robot), 3);
    assert_ne!(bits(&a), bits(&c), "noise ignores the seed");
    assert_eq!(a.labels, c.labels, "ground truth depends on the seed");
    // And worlds are deterministic by their seed.
    let w2 = rows_world();
    assert_eq!(world.primitives().len(), w2.primitives().len());
}

#[test]
fn objects_nobody_sees_do_not_change_what_a_ray_hits() {
    // A camera inside overlapping parts (a leaf on a stem) hits all of them
    // at distance 0. Which one it sees must not depend on the BVH's shape,
    // which every other object changes, even one 280 m away: it changed the
    // demo's whole run (sim_scenarios/suite/row_end_far_boxes.toml).
    let cube = |at: [f64; 3], part: Part| plantnav_sim::Primitive {
        pose: nalgebra::Isometry3::translation(at[0], at[1], at[2]),
        shape: parry3d_f64::shape::SharedShape::cuboid(0.2, 0.2, 0.2),
        class: part.class(),
        traversable: part.traversable(),
        appearance: plantnav_sim::Appearance::plain([0.5; 3]),
        part,
        fixed: false,
    };
    let origin = Point3::new(0.0, 0.0, 1.0);
    for far in 0..64 {
        let mut prims = vec![cube([0.05, 0.0, 1.0], Part::Stem), cube([-0.05, 0.0, 1.0], Part::Leaf)];
        prims.extend((0..far).map(|i| cube([200.0 + f64::from(i), 200.0, 0.2], Part::Box)));
        let world = plantnav_sim::World::new(plantnav_sim::GroundKind::default(), prims).unwrap();
        for dir in [nalgebra::Vector3::x(), -nalgebra::Vector3::y(), nalgebra::Vector3::new(0.6, 0.0, -0.8)] {
            let hit = world.cast_ray(&origin, &dir, 10.0).unwrap();
            assert_eq!((hit.toi, hit.primitive), (0.0, Some(0)), "{far} far boxes, ray {dir:?}");
        }
    }
}

#[test]
fn renders_every_class_and_any_resolution() {
    let world = rows_world();
    let robot = Robot::new(RobotSpec::default(), [0.2, 0.8, 0.0]);
    let mut rig = rig(&robot);
    rig.intrinsics = PinholeIntrinsics::from_fov(87f64.to_radians(), 640, 480).unwrap();
    let f = Renderer::default().render(&world, &rig, 0);
    assert_eq!((f.width, f.height, f.rgb.len()), (640, 480, 640 * 480));
    for class in SemanticClass::ALL {
        assert!(f.labels.iter().filter(|&&l| l == class as u8).count() > 500, "{class:?} missing");
    }
    assert!(f.labels.contains(&NO_LABEL), "no sky");
    assert!(f.valid_depth_fraction() > 0.5);
}

#[test]
fn depth_noise_grows_with_distance_and_is_registered_with_an_offset() {
    let world = rows_world();
    let robot = Robot::new(RobotSpec::default(), [0.2, 0.8, 0.0]);
    let rig = rig(&robot);
    let noise = SensorNoise {
        missing_rate: 0.0,
        grazing_missing: 0.0,
        flying_pixel_rate: 0.0,
        registration_offset: [0, 0],
        ..Default::default()
    };
    let f = Renderer { noise, ..Default::default() }.render(&world, &rig, 0);
    let (mut near, mut far) = (Vec::new(), Vec::new());
    for (d, t) in f.depth.data().iter().zip(&f.true_depth) {
        if t.is_finite() && d.is_finite() {
            let rel = f64::from(d - t);
            if *t < 1.5 {
                near.push(rel)
            } else if *t > 3.0 {
                far.push(rel)
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    assert!(near.len() > 100 && far.len() > 100);
    assert!(rms(&far) > 3.0 * rms(&near), "near {} far {}", rms(&near), rms(&far));
    // A registration offset moves depth against colour.
    let shifted =
        Renderer { noise: SensorNoise { registration_offset: [3, 0], ..SensorNoise::none() }, ..Default::default() }
            .render(&world, &rig, 0);
    let exact = Renderer { noise: SensorNoise::none(), ..Default::default() }.render(&world, &rig, 0);
    let w = 160usize;
    for row in 0..120usize {
        for col in 3..w {
            let (a, b) = (shifted.depth.data()[row * w + col], exact.depth.data()[row * w + col - 3]);
            assert!(a == b || (a.is_nan() && b.is_nan()));
        }
    }
    // Missing returns happen.
    let holes = Renderer::default().render(&world, &rig, 0);
    assert!(holes.valid_depth_fraction() < exact.valid_depth_fraction());
}

#[test]
fn the_robot_pushes_through_leaves_but_not_pots() {
    // Leaves of a row reach 0.45 m into the aisle; pots stand on the row line.
    let spec: WorldSpec =
        toml::from_str("seed = 1\n[[rows]]\nfrom = [2.0, 0.0]\nto = [2.0, 3.0]\nleaf_reach = 0.6\n").unwrap();
    let world = spec.build().unwrap();
    // Driving along the row at 0.45 m from it brushes the leaves: free.
    let mut alongside = Robot::new(RobotSpec::default(), [2.45 + 0.2, -0.5, 90.0]);
    let moved = alongside.drive(&world, 0.4, 0.0, 8.0);
    assert!(moved > 3.0, "stopped by leaves after {moved} m");
    // Driving into the row stops at the pot.
    let mut into = Robot::new(RobotSpec::default(), [0.5, 1.0, 0.0]);
    let moved = into.drive(&world, 0.4, 0.0, 8.0);
    assert!(moved < 1.5 && into.x < 2.0, "drove through a pot to x = {}", into.x);
    assert!(!into.in_collision(&world));
    // What a bumper reports there: points on the pot (or its plant's stem),
    // just ahead of the body.
    let contacts = into.contacts(&world, 0.4, 0.0, 8.0);
    assert!(!contacts.is_empty(), "the next step meets the pot");
    for (k, p) in &contacts {
        let q = &world.primitives()[*k];
        assert!(matches!(q.part, Part::Pot | Part::Stem), "met a {:?}", q.part);
        assert!(q.shape.distance_to_point(&q.pose, p, true) < 1e-6, "{p} lies on its surface");
        // Within the next small step (8 s / 5 at 0.4 m/s) of the body's front.
        assert!(p.x > into.x && p.x - into.x < 0.35 + 0.64, "ahead of the body at {}: {p}", into.x);
    }
    assert!(alongside.contacts(&world, 0.4, 0.0, 0.2).is_empty(), "brushing leaves meets nothing");
}

#[test]
fn every_part_label_agrees_with_its_class() {
    // A person and a box in front of the rows: every labelled pixel's part
    // has the pixel's class, and the ground and sky have no part.
    let world: WorldSpec = toml::from_str(
        "[[rows]]\nfrom = [0.0, 0.6]\nto = [4.0, 0.6]\n\n[[objects]]\nkind = \"person\"\nat = [2.0, 0.0]\n\n\
         [[objects]]\nkind = \"box\"\nat = [2.0, -0.6]\nsize = [0.4, 0.4, 0.5]\n",
    )
    .unwrap();
    let world = world.build().unwrap();
    let robot = Robot::new(RobotSpec::default(), [0.0, 0.0, 0.0]);
    let f = Renderer::default().render(&world, &rig(&robot), 0);
    let mut seen = std::collections::HashSet::new();
    for (&label, &part) in f.labels.iter().zip(&f.part) {
        match Part::ALL.get(part as usize) {
            Some(p) => {
                assert_eq!(p.class() as u8, label, "{p:?}");
                seen.insert(*p);
            }
            None => assert!(label == NO_LABEL || label == SemanticClass::Ground as u8),
        }
    }
    for p in [Part::Leaf, Part::Box, Part::Person] {
        assert!(seen.contains(&p), "{p:?} not in view");
    }
}

/// The [`one_touch`] person 2 s on: walked up, the hand on the part
/// (dwell 5 s: still touching).
fn touching(start: [f64; 2], touch: [f64; 3]) -> Person {
    let mut p = Person::new(one_touch(start, touch)).unwrap();
    for _ in 0..20 {
        p.step(0.1);
    }
    assert!(p.touching().is_some());
    p
}

/// A person at `start` who walks up to `touch` and rests a hand there for 5 s.
fn one_touch(start: [f64; 2], touch: [f64; 3]) -> PersonSpec {
    PersonSpec {
        start,
        walk: Vec::new(),
        touch: vec![touch],
        speed: 1.0,
        dwell: 5.0,
        wait_for_stuck: false,
        touch_named: 0,
        keypoint_noise_px: 1.0,
    }
}

#[test]
fn the_hand_is_seen_only_when_visible() {
    // An open floor with a tall crate at x = 3..3.4.
    let world: WorldSpec =
        toml::from_str("[[objects]]\nkind = \"box\"\nat = [3.2, 0.0]\nsize = [0.4, 1.0, 1.8]\n").unwrap();
    let world = world.build().unwrap();
    let robot = Robot::new(RobotSpec::default(), [0.0, 0.0, 0.0]);
    let rig = rig(&robot);
    let seen = |p: &Person| p.detect_hand(&world.with_extra(&p.shapes()).unwrap(), &rig, 0);
    // Touching the crate's near face, standing beside it: seen, where the hand is.
    let p = touching([2.6, 0.9], [3.0, 0.3, 0.8]);
    let k = seen(&p).expect("hand in view");
    let (u, v) = rig.intrinsics.project(&(rig.t_map_camera.inverse() * p.hand())).unwrap();
    assert!((k.u - u).hypot(k.v - v) < 6.0 && k.confidence > 0.3, "{k:?} vs ({u}, {v})");
    // Touching the crate's far face: hidden behind it.
    let p = touching([3.9, 0.2], [3.4, 0.1, 0.8]);
    assert!(seen(&p).is_none());
    // Behind the robot: out of view.
    let p = touching([-2.0, 0.5], [-2.0, 0.0, 0.7]);
    assert!(seen(&p).is_none());
    assert!(Person::new(PersonSpec { speed: -1.0, ..one_touch([0.0, 0.0], [0.0, 0.0, 0.0]) }).is_err());
}

#[test]
fn the_own_forearm_does_not_hide_the_hand_and_the_legs_do() {
    // A touch low in front of the camera, the helper standing between: the
    // arm reaches down along the line of sight, its forearm 8 cm in front
    // of the hand (as in `campaign_1_00011`, 6.5 cm there).
    let empty = toml::from_str::<WorldSpec>("").unwrap().build().unwrap();
    let robot = Robot::new(RobotSpec::default(), [0.0, 0.0, 0.0]);
    let rig = rig(&robot);
    let cam = Point3::from(rig.t_map_camera.translation.vector);
    let p = touching([-0.4, 0.0], [0.8, 0.0, 0.15]);
    let world = empty.with_extra(&p.shapes()).unwrap();
    assert!(!world.visible(&cam, &p.hand(), 0.06), "the forearm must lie in front of the hand");
    assert!(p.detect_hand(&world, &rig, 0).is_some());
    // Standing between the camera and a hand at knee height: a leg hides it.
    let p = touching([0.5, 0.1], [1.45, 0.1, 0.5]);
    let world = empty.with_extra(&p.shapes()).unwrap();
    assert!(rig.intrinsics.project(&(rig.t_map_camera.inverse() * p.hand())).is_some(), "in view");
    assert!(p.detect_hand(&world, &rig, 0).is_none());
}

#[test]
fn people_do_not_walk_into_a_moving_robot_and_a_withdrawn_touch_is_not_made() {
    let spec = PersonSpec {
        touch: Vec::new(),
        dwell: 1.0,
        wait_for_stuck: true,
        touch_named: 2,
        ..one_touch([0.0; 2], [0.0; 3])
    };
    let mut p = Person::new(spec).unwrap();
    assert!(p.wants_named_part());
    p.touch_named_part(Point3::new(3.0, 0.0, 0.5));
    // A robot moving at x = 1.5 is kept clear of by 0.8 m: the person waits.
    p.keep_clear_of(Some(([1.5, 0.0], 0.8)));
    for _ in 0..20 {
        p.step(0.1);
    }
    let x = p.position().x;
    assert!((0.6..0.71).contains(&x), "stopped at the disc's edge, at {x}");
    // Walking away from it is never held back.
    assert!(p.withdraw_named_part(), "the touch was not begun");
    assert!(!p.withdraw_named_part(), "nothing left to withdraw");
    assert!(p.wants_named_part(), "the withdrawn touch is not used up");
    p.keep_clear_of(None);
    for _ in 0..30 {
        p.step(0.1);
    }
    assert!((p.position().x - x).abs() < 1e-9, "told not to touch, they stay where they stood");
    // A touch under way is not withdrawn.
    p.touch_named_part(Point3::new(1.0, 0.0, 0.5));
    for _ in 0..5 {
        p.step(0.1);
    }
    assert!(p.touching().is_some());
    assert!(!p.withdraw_named_part());
}

#[test]
fn the_oracle_can_misread_a_variety() {
    let spec: WorldSpec =
        toml::from_str("seed = 1\n[[rows]]\nfrom = [2.0, -1.0]\nto = [2.0, 1.0]\nvariety = \"flowering\"\n").unwrap();
    let world = spec.build().unwrap();
    let robot = Robot::new(RobotSpec::default(), [0.5, 0.0, 0.0]);
    let f = Renderer::default().render(&world, &rig(&robot), 0);
    let plain = OracleModel::default().predict(&f, 0).unwrap();
    let confused = OracleModel {
        confusion: vec![Confusion {
            variety: Variety::Flowering,
            predict_as: SemanticClass::ArtificialObject,
            probability: 1.0,
        }],
        ..Default::default()
    }
    .predict(&f, 0)
    .unwrap();
    let count = |s: &plantnav::frame::SemanticImage, c: SemanticClass| {
        (0..s.height())
            .flat_map(|r| (0..s.width()).map(move |q| (q, r)))
            .filter(|&(q, r)| s.class_probs(q, r)[c as usize] > 0.5)
            .count()
    };
    assert!(count(&plain, SemanticClass::Plant) > 50);
    assert!(count(&confused, SemanticClass::Plant) < count(&plain, SemanticClass::Plant) / 5);
    assert!(count(&confused, SemanticClass::ArtificialObject) > count(&plain, SemanticClass::ArtificialObject) + 40);
}

#[test]
fn dataset_samples_are_deterministic_and_mostly_common() {
    let cfg = DatasetConfig { width: 96, height: 72, ..Default::default() };
    let (a, b) = (cfg.sample(5, 2).unwrap(), cfg.sample(5, 2).unwrap());
    assert_eq!(a.frame.rgb, b.frame.rgb);
    assert_eq!(a.world, b.world);
    assert_ne!(cfg.sample(5, 3).unwrap().world, a.world);
    let mut per_variety = [0usize; 4];
    for i in 0..40 {
        for r in cfg.sample(1, i).unwrap().world.rows {
            per_variety[Variety::ALL.iter().position(|&v| v == r.variety).unwrap()] += 1;
        }
    }
    assert!(per_variety[0] > per_variety[1] + per_variety[2] + per_variety[3], "{per_variety:?}");
    assert!(DatasetConfig { variety_weights: [0.0; 4], ..Default::default() }.validate().is_err());
}

/// Writes a scenario based on open_aisle with `edit` applied, and loads it.
fn load_edited(edit: impl Fn(String) -> String) -> Result<Scenario, SimError> {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo("sim_scenarios/open_aisle.toml")).unwrap();
    let text = edit(text).replace("../maps/", &format!("{}/../maps/", env!("CARGO_MANIFEST_DIR")));
    let path = dir.path().join("s.toml");
    std::fs::write(&path, text).unwrap();
    Scenario::load(&path)
}

#[test]
fn bad_scenario_files_name_the_field() {
    let err = |edit: &dyn Fn(String) -> String| load_edited(edit).err().map(|e| e.to_string()).unwrap_or_default();
    let e = err(&|s| s.replace("seed = 1", "seed = 1\ncolour = \"red\""));
    assert!(e.contains("colour"), "{e}");
    let e = err(&|s| s.replace("greenhouse_rows.toml", "missing.toml"));
    assert!(e.contains("world") && e.contains("missing.toml"), "{e}");
    let e = err(&|s| s.replace("time_limit = 40.0", "time_limit = -4.0"));
    assert!(e.contains("time_limit"), "{e}");
    // Unbounded durations hung the runner; a huge goal tolerance passed any run.
    let e = err(&|s| s.replace("time_limit = 40.0", "time_limit = 1e12"));
    assert!(e.contains("time_limit") && e.contains("3600"), "{e}");
    let e = err(&|s| {
        s.replace(
            "[robot]",
            "[robot]
goal_tolerance = 1e9",
        )
    });
    assert!(e.contains("robot.goal_tolerance"), "{e}");
    let e = err(&|s| s.replace("start = [0.2, 0.8, 0.0]", "start = [nan, 0.8, 0.0]"));
    assert!(e.contains("robot.start"), "{e}");
    let e = err(&|s| s + "\n[camera]\nwidth = 0\n");
    assert!(e.contains("camera"), "{e}");
    let e = err(&|s| s + "\n[camera]\nwidth = 40000\nheight = 40000\n");
    assert!(e.contains("camera") && e.contains("4096"), "{e}");
    let e = err(&|s| s.replace("goal = [8.8, 0.8]", "goal = [4.0, 0.0]"));
    assert!(e.contains("robot.goal") && e.contains("inside an obstacle"), "{e}");
    let e = err(&|s| s.replace("start = [0.2, 0.8, 0.0]", "start = [1.0, 0.0, 0.0]"));
    assert!(e.contains("robot.start"), "{e}");
    let e = err(&|s| s.replace("[robot]", "[robot]\nbody = { footprint = [-0.5, 0.4] }"));
    assert!(e.contains("robot.body.footprint[0]"), "{e}");
    // Each of these once reached parry3d, the renderer or the costmap
    // unchecked, or was blamed on another key.
    for (edit, key) in [
        ("[robot]\nbody = { camera_position = [nan, 0.0, 0.6] }", "robot.body.camera_position"),
        ("[robot]\nbody = { camera_pitch_deg = 400.0 }", "robot.body.camera_pitch_deg"),
        ("[robot]\nbody = { body_height = 0.04 }", "robot.body.body_height"),
        ("[robot]\nbody = { max_speed = 1e9 }", "robot.body.max_speed"),
    ] {
        let e = err(&|s| s.replace("[robot]", edit));
        assert!(e.contains(key), "{edit}: {e}");
    }
    for (section, key) in [
        ("[noise]\nmax_depth = 0.01", "noise.max_depth"),
        ("[noise]\nregistration_offset = [100000, 0]", "noise.registration_offset"),
        ("[lighting]\nsun = nan", "lighting.sun"),
        ("[lighting]\nsun_direction = [0.0, 0.0, 0.0]", "lighting.sun_direction"),
    ] {
        let e = err(&|s| format!("{s}\n{section}\n"));
        assert!(e.contains(key), "{section}: {e}");
    }
    for (line, key) in [
        ("resolution = 1e-9", "costmap.resolution"),
        ("inflation_radius = nan", "costmap.inflation_radius"),
        ("inflation_radius = -5.0", "costmap.inflation_radius"),
    ] {
        let e = err(&|s| s.replace("[costmap]", &format!("[costmap]\n{line}")));
        assert!(e.contains(key), "{line}: {e}");
    }
    // A NaN origin was blamed on robot.start (outside the costmap).
    let e = err(&|s| s.replace("origin = [-1.0, -4.0]", "origin = [nan, -4.0]"));
    assert!(e.contains("costmap.origin"), "{e}");
    // A world with a negative size.
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("w.toml");
    std::fs::write(&world, "[[objects]]\nkind = \"box\"\nat = [3.0, 3.0]\nsize = [0.5, -0.5, 0.5]\n").unwrap();
    let e =
        load_edited(|s| s.replace("../maps/greenhouse_rows.toml", world.to_str().unwrap())).err().unwrap().to_string();
    assert!(e.contains("objects[0].size[1]"), "{e}");
}

#[test]
fn a_camera_looking_at_nothing_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo("sim_scenarios/open_aisle.toml"))
        .unwrap()
        .replace("../maps/", &format!("{}/../maps/", env!("CARGO_MANIFEST_DIR")))
        .replace("[robot]", "[robot]\nbody = { camera_pitch_deg = -80.0 }");
    let path = dir.path().join("s.toml");
    std::fs::write(&path, text).unwrap();
    let e = run_file(&path, &RunOptions::default()).err().unwrap().to_string();
    assert!(e.contains("robot.body") && e.contains("camera_pitch_deg = -80") && e.contains("looks at nothing"), "{e}");
    let _ = Point3::<f64>::origin();
}

#[test]
fn every_suite_scenario_loads_and_validates() {
    // The suite (sim_scenarios/suite) is run with the network by
    // `cargo run --release -p plantnav-ort --example suite`; here each file
    // must at least load, name its world and pass validation.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../sim_scenarios/suite");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let s = plantnav_sim::scenario::Scenario::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!(p.file_stem().unwrap().to_str().unwrap(), s.spec.name);
            n += 1;
        }
    }
    assert!(n >= 16, "{n} suite scenarios");
}

#[test]
fn bad_worlds_name_the_key_instead_of_panicking() {
    // Each of these once reached parry3d (NaN or huge positions), a
    // negative cylinder (a row shorter than its pots) or memory (a huge
    // overgrowth); now each is an error that names the key.
    let row = "[[rows]]\nfrom = [0.0, 0.0]\nto = [4.0, 0.0]\n";
    for (text, key) in [
        ("[[objects]]\nkind = \"box\"\nat = [nan, 0.0]\nsize = [0.4, 0.4, 0.4]\n", "objects[0].at"),
        ("[[objects]]\nkind = \"box\"\nat = [1e12, 0.0]\nsize = [0.4, 0.4, 0.4]\n", "objects[0].at"),
        ("[[objects]]\nkind = \"box\"\nat = [1.0, 0.0]\nsize = [0.4, 0.4, 0.4]\nyaw_deg = inf\n", "objects[0].yaw_deg"),
        ("[[objects]]\nkind = \"person\"\nat = [nan, 0.0]\n", "objects[0].at"),
        (
            "[[objects]]\nkind = \"pipe\"\nfrom = [0.0, 0.0, 0.1]\nto = [inf, 0.0, 0.1]\nradius = 0.05\n",
            "objects[0].to",
        ),
        (&format!("{row}height = 0.1\n"), "rows[0].height"),
        (&format!("{row}end_overgrowth = 1e6\n"), "rows[0].end_overgrowth"),
        ("[[rows]]\nfrom = [nan, 0.0]\nto = [4.0, 0.0]\n", "rows[0].from"),
        // Found by the world_toml fuzz target: a row of 1e-320 m.
        ("[[rows]]\nfrom = [0.0, 0.0]\nto = [1e-320, 0.0]\n", "rows[0]"),
        ("[[objects]]\nkind = \"box\"\nat = [1.0, 0.0]\nsize = [0.4, 1e-300, 0.4]\n", "objects[0].size[1]"),
    ] {
        let spec: WorldSpec = toml::from_str(text).unwrap();
        let e = spec.build().unwrap_err();
        assert!(e.to_string().contains(key), "{text:?}: {e}");
    }
}

#[test]
fn a_person_who_would_never_let_go_is_an_error() {
    let spec = |dwell: f64| PersonSpec {
        start: [0.0, 0.0],
        walk: Vec::new(),
        touch: vec![[1.0, 0.0, 0.5]],
        speed: 1.0,
        dwell,
        wait_for_stuck: false,
        touch_named: 0,
        keypoint_noise_px: 1.0,
    };
    for dwell in [f64::NAN, 1e12, -1.0] {
        let e = Person::new(spec(dwell)).err().unwrap();
        assert!(e.to_string().contains("person.dwell"), "{dwell}: {e}");
    }
    // Found by the scenario_toml fuzz target: a person at 1e308 m reached parry3d.
    let far = PersonSpec { start: [1e308, 2.4], ..spec(5.0) };
    let e = far.validate().unwrap_err().to_string();
    assert!(e.contains("person.start"), "{e}");
    let e = load_edited(|s| s + "\n[person]\nstart = [1e308, 2.4]\ntouch = [[3.6, 0.45, 0.6]]\n")
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("person.start"), "{e}");
    assert!(Person::new(spec(5.0)).is_ok());
}

#[test]
fn outputs_that_cannot_be_written_fail_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a_file");
    std::fs::write(&file, "keep me").unwrap();
    let scenario = repo("sim_scenarios/open_aisle.toml");
    let e = run_file(&scenario, &RunOptions { output_dir: Some(file.clone()), ..Default::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("--out") && e.contains("not a folder"), "{e}");
    let e = run_file(&scenario, &RunOptions { head_out: Some(file.join("head.json")), ..Default::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("head_out") && e.contains("folder does not exist"), "{e}");
    let e = run_file(&scenario, &RunOptions { head_out: Some(dir.path().into()), ..Default::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("head_out") && e.contains("is a folder"), "{e}");
    let e = run_file(&scenario, &RunOptions { output_dir: Some("/proc/plantnav_out".into()), ..Default::default() })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("--out") && e.contains("/proc/plantnav_out"), "{e}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no probe file left behind");
}

#[test]
fn a_short_drive_into_the_whole_greenhouse_maps_it() {
    // The short version of `--example bench_greenhouse`: the 100 m × 40 m
    // house and the start of its drive, through the navigator.
    use plantnav::navigator::{BasePose, Navigator};
    use plantnav_sim::house;
    let world = house::house().build().unwrap();
    assert!(world.primitives().len() > 50_000, "{} primitives", world.primitives().len());
    let poses = house::drive(0.9);
    assert!(poses.len() >= 2000, "the whole drive is {} frames", poses.len());
    let mut nav = Navigator::new(house::navigator_config()).unwrap();
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), 160, 120).unwrap();
    let oracle = OracleModel::default();
    for (i, &(x, y, yaw, goal)) in poses.iter().take(25).enumerate() {
        let t_map_camera = house::camera_pose(x, y, yaw);
        let rendered = Renderer::default().render(&world, &CameraRig { intrinsics: k, t_map_camera }, i as u64);
        let semantics = oracle.predict(&rendered, i as u64).unwrap();
        let stamp = i as f64 / 30.0;
        nav.set_base_pose(BasePose { position: nalgebra::Point2::new(x, y), yaw }, stamp).unwrap();
        nav.set_goal(goal).unwrap();
        let frame = plantnav::frame::Frame {
            depth: rendered.depth,
            intrinsics: k,
            t_map_camera,
            semantics,
            stamp,
            people: None,
        };
        let update = nav.observe_semantics(frame).unwrap();
        assert!(update.events.is_empty(), "frame {i}: {:?}", update.events);
        nav.plan().unwrap();
    }
    // 25 frames along the first aisle see both its rows.
    let map = nav.voxel_map();
    assert!(map.len() > 5_000, "{} voxels", map.len());
    let lethal = nav.costmap().costs().iter().filter(|&&c| c == plantnav::costmap::LETHAL_OBSTACLE).count();
    assert!(lethal > 100, "{lethal} lethal cells");
}

#[test]
fn a_helper_the_robot_names_as_its_blockage_steps_out_of_its_way() {
    // The helper waits half a metre past the goal, in the aisle: to the
    // robot they are an artificial object that closes the goal off. Told
    // what blocks it, they step aside, and the robot drives on.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo("sim_scenarios/open_aisle.toml")).unwrap();
    let text = text.replace("../maps/", &format!("{}/../maps/", env!("CARGO_MANIFEST_DIR")))
        + "\n[person]\nstart = [3.5, 0.8]\ntouch_named = 1\n";
    let text = text.replace("goal = [8.8, 0.8]", "goal = [3.0, 0.8]");
    let text = text.replace("blocked_before_refinement = false\n", "");
    let path = dir.path().join("helper_in_the_way.toml");
    std::fs::write(&path, text).unwrap();
    let (scenario, report) = run_file(&path, &RunOptions::default()).unwrap();
    assert!(!report.stuck_events.is_empty() && !report.helper_named.is_empty(), "the helper blocked the way: {report}");
    assert!(report.goal_reached, "{report}");
    assert!(report.failures(&scenario).is_empty(), "{report}");
}

#[test]
fn a_person_who_stands_in_the_way_at_the_end_is_no_phantom() {
    // A bystander stands in the aisle just past the goal and closes it
    // off: the run ends blocked by cells lethal by a detected person's
    // voxels, and since the person stands there none of them is counted
    // as a phantom.
    let dir = tempfile::tempdir().unwrap();
    let world = std::fs::read_to_string(repo("maps/greenhouse_rows.toml")).unwrap()
        + "\n[[objects]]\nkind = \"person\"\nat = [3.5, 0.8]\n";
    std::fs::write(dir.path().join("rows_with_a_bystander.toml"), world).unwrap();
    let text = std::fs::read_to_string(repo("sim_scenarios/open_aisle.toml")).unwrap();
    let text = text
        .replace("../maps/greenhouse_rows.toml", "rows_with_a_bystander.toml")
        .replace("goal = [8.8, 0.8]", "goal = [3.0, 0.8]")
        .replace("time_limit = 40.0", "time_limit = 20.0")
        .replace("blocked_before_refinement = false\n", "");
    let path = dir.path().join("bystander_in_the_way.toml");
    std::fs::write(&path, text).unwrap();
    let (_, report) = run_file(&path, &RunOptions { person_detector: true, ..Default::default() }).unwrap();
    assert!(!report.goal_reached && report.blocked_at_end > 0, "{report}");
    assert!(report.person_phantoms.is_empty(), "{:?}", report.person_phantoms);
    // What closes the way is the person's body (an object to the judge),
    // never leaves: the aisle has none.
    let e = report.end_voxels;
    assert!(e.objects > 0 && e.leaves_seen + e.leaves_unseen == 0, "{e:?}");
    assert!(report.to_string().contains(&format!("{} objects", e.objects)), "{report}");
}
