//! Voxel fusion and costmap behaviour on analytic scenes.

use nalgebra::Point3;
use plantnav::camera::{PinholeIntrinsics, optical_pose};
use plantnav::costmap::{
    CostmapGeometry, FREE_SPACE, InflationConfig, InflationLayer, LETHAL_OBSTACLE, LayeredCostmap, NO_INFORMATION,
    OccupancyGridData, PlantLayer, PlantLayerConfig, StaticLayer,
};
use plantnav::frame::{Frame, SemanticClass};
use plantnav::planner::{PlanOutcome, Planner};
use plantnav::synthetic::{LabelledBox, SyntheticScene};
use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};

fn camera() -> PinholeIntrinsics {
    PinholeIntrinsics::from_fov(1.2, 160, 120).unwrap()
}

/// A camera 0.6 m up at the origin looking along +x, tilted 0.35 rad down.
fn frame(scene: &SyntheticScene, stamp: f64) -> Frame {
    let pose = optical_pose(Point3::new(0.0, 0.0, 0.6), 0.0, 0.35);
    scene.render(&camera(), &pose, 4, 0.9, stamp).unwrap()
}

fn geometry() -> CostmapGeometry {
    CostmapGeometry::new(-1.0, -3.0, 0.05, 140, 120).unwrap()
}

fn plant_only_costmap() -> LayeredCostmap {
    let mut c = LayeredCostmap::new(geometry());
    c.add_layer(PlantLayer::new(PlantLayerConfig::default()));
    c
}

fn full_costmap() -> LayeredCostmap {
    let mut c = plant_only_costmap();
    c.add_layer(InflationLayer::new(InflationConfig::default()));
    c
}

fn block(class: SemanticClass, traversability: f32) -> LabelledBox {
    LabelledBox::new([2.0, -0.4, 0.0], [2.3, 0.4, 0.5], class, traversability)
}

#[test]
fn ground_is_free_and_unseen_is_unknown() {
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    map.integrate(&frame(&SyntheticScene::ground_only(), 0.0)).unwrap();
    let mut cm = plant_only_costmap();
    cm.update(&mut map);
    let m = cm.master();
    assert_eq!(m.cost_at(2.0, 0.0), Some(FREE_SPACE));
    assert_eq!(m.cost_at(-0.5, 0.0), Some(NO_INFORMATION), "behind the camera");
}

#[test]
fn traversable_plant_column_is_passable_and_artificial_object_lethal() {
    let passable = PlantLayerConfig::default().passable_cost;
    for (class, trav, want) in [
        (SemanticClass::Plant, 0.9, passable),
        (SemanticClass::ArtificialObject, 0.9, LETHAL_OBSTACLE),
        (SemanticClass::Plant, 0.1, LETHAL_OBSTACLE),
    ] {
        let scene = SyntheticScene::ground_only().with_box(block(class, trav));
        let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
        for i in 0..3 {
            map.integrate(&frame(&scene, f64::from(i))).unwrap();
        }
        let mut cm = plant_only_costmap();
        cm.update(&mut map);
        assert_eq!(cm.master().cost_at(2.02, 0.0), Some(want), "{class:?} trav {trav}");
        assert_eq!(cm.master().cost_at(1.5, 0.0), Some(FREE_SPACE));
    }
}

#[test]
fn an_obstacle_that_moves_away_is_cleared_by_later_rays() {
    let with_box = SyntheticScene::ground_only().with_box(block(SemanticClass::ArtificialObject, 0.0));
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    let mut cm = full_costmap();
    for i in 0..10 {
        map.integrate(&frame(&with_box, f64::from(i))).unwrap();
    }
    cm.update(&mut map);
    assert_eq!(cm.master().cost_at(2.02, 0.0), Some(LETHAL_OBSTACLE));
    // The box's face lies on a voxel boundary: look on both sides of it.
    let face = Point3::new(2.0, 0.0, 0.3);
    assert!(!map.voxels_in_sphere(&face, 0.04).unwrap().is_empty());

    let without = SyntheticScene::ground_only();
    let mut removed = 0;
    for i in 10..40 {
        removed += map.integrate(&frame(&without, f64::from(i))).unwrap().voxels_removed;
        cm.update(&mut map);
    }
    assert!(removed > 0);
    assert!(map.voxels_in_sphere(&face, 0.04).unwrap().is_empty(), "the box face is still in the map");
    let c = cm.master().cost_at(2.02, 0.0).unwrap();
    assert!(c == FREE_SPACE || c == NO_INFORMATION, "cost {c} where the box was");
    assert!(Planner::default().plan(cm.master(), (0.5, 0.0), (3.0, 0.0)).unwrap().is_path());
}

#[test]
fn incremental_update_equals_a_full_rebuild() {
    let scenes = [
        SyntheticScene::ground_only().with_box(block(SemanticClass::ArtificialObject, 0.0)),
        SyntheticScene::ground_only().with_box(block(SemanticClass::Plant, 0.9)),
        SyntheticScene::ground_only(),
    ];
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    let mut incremental = full_costmap();
    for (i, scene) in scenes.iter().cycle().take(12).enumerate() {
        map.integrate(&frame(scene, i as f64)).unwrap();
        let b = incremental.update(&mut map);
        if i > 0 {
            assert!(b.count() < u64::from(geometry().width * geometry().height), "update {i} recomputed everything");
        }
        let mut rebuilt = full_costmap();
        rebuilt.update(&mut map);
        assert_eq!(incremental.master(), rebuilt.master(), "after frame {i}");
    }
}

/// A static map that knows the corridor (|y| < 0.6 m) and nothing else is free.
fn corridor_static_layer() -> StaticLayer {
    let g = geometry();
    let data = (0..g.height)
        .flat_map(|j| (0..g.width).map(move |i| (i, j)))
        .map(|(i, j)| if g.cell_centre(i, j).1.abs() < 0.6 { 0 } else { 100 })
        .collect();
    StaticLayer::new(OccupancyGridData { geometry: g, data })
}

#[test]
fn a_blocked_corridor_has_no_path_and_names_its_blockers() {
    // Walls either side of a 1.2 m corridor, and in one case a box across it at x = 2.
    let wall =
        |y0: f64, y1: f64| LabelledBox::new([0.0, y0, 0.0], [4.0, y1, 0.8], SemanticClass::ArtificialObject, 0.0);
    let open = SyntheticScene::ground_only().with_box(wall(-0.9, -0.6)).with_box(wall(0.6, 0.9));
    let across = LabelledBox::new([2.0, -0.6, 0.0], [2.2, 0.6, 0.5], SemanticClass::ArtificialObject, 0.0);
    let blocked = open.clone().with_box(across);
    for (scene, expect_path) in [(&open, true), (&blocked, false)] {
        let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
        for i in 0..3 {
            map.integrate(&frame(scene, f64::from(i))).unwrap();
        }
        let mut cm = LayeredCostmap::new(geometry());
        cm.add_layer(corridor_static_layer())
            .add_layer(PlantLayer::new(PlantLayerConfig::default()))
            .add_layer(InflationLayer::new(InflationConfig::default()));
        cm.update(&mut map);
        let outcome = Planner::default().plan(cm.master(), (0.8, 0.0), (3.0, 0.0)).unwrap();
        match (outcome, expect_path) {
            (PlanOutcome::Path(p), true) => assert!(p.length >= 2.1),
            (PlanOutcome::Blocked(b), false) => {
                assert!(!b.blocking_cells.is_empty());
                let g = cm.master().geometry();
                for &(i, j) in &b.blocking_cells {
                    let (x, y) = g.cell_centre(i, j);
                    assert_eq!(cm.master().cost(i, j), LETHAL_OBSTACLE);
                    // The box's visible face, not the walls (|y| >= 0.6).
                    assert!((1.95..2.3).contains(&x) && y.abs() < 0.58, "blocker at ({x}, {y})");
                }
            }
            (o, want) => panic!("expected path = {want}, got {o:?}"),
        }
    }
}

#[test]
fn sphere_query_is_exact() {
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    let scene = SyntheticScene::ground_only().with_box(block(SemanticClass::Plant, 0.9));
    map.integrate(&frame(&scene, 0.0)).unwrap();
    let centre = Point3::new(2.0, 0.05, 0.25);
    let r = 0.12;
    let got = map.keys_in_sphere(&centre, r).unwrap();
    let mut want: Vec<_> = map
        .iter()
        .filter(|(k, _)| {
            let b = map.aabb_of(*k);
            let closest =
                Point3::from(centre.coords.zip_zip_map(&b.mins.coords, &b.maxs.coords, |c, lo, hi| c.clamp(lo, hi)));
            (closest - centre).norm() <= r
        })
        .map(|(k, _)| k)
        .collect();
    want.sort_unstable();
    assert!(!got.is_empty());
    assert_eq!(got, want);
    let marked = map.mark_interacted(&centre, r).unwrap();
    assert_eq!(marked, want);
    assert!(marked.iter().all(|&k| map.get(k).unwrap().interacted()));
}

#[test]
fn pixels_without_a_return_clear_only_beyond_the_near_limit() {
    // A crate taller than the camera (0.6 m): its upper face is seen by
    // rays above the horizon, which find no return once it has gone.
    let tall = LabelledBox::new([2.0, -0.4, 0.0], [2.3, 0.4, 1.2], SemanticClass::ArtificialObject, 0.0);
    let with_box = SyntheticScene::ground_only().with_box(tall);
    let face = Point3::new(2.0, 0.0, 0.75);
    let run = |no_return_clearing: [f64; 2], blind: bool| {
        let mut map = VoxelMap::new(VoxelMapConfig { no_return_clearing, ..Default::default() }).unwrap();
        for i in 0..10 {
            map.integrate(&frame(&with_box, f64::from(i))).unwrap();
        }
        assert!(!map.voxels_in_sphere(&face, 0.04).unwrap().is_empty());
        // The crate has gone: the floor returns, the space above does not.
        for i in 10..40 {
            let mut f = frame(&SyntheticScene::ground_only(), f64::from(i));
            if blind {
                // Or nothing returns at all: something right in front of the lens.
                f.depth = plantnav::camera::DepthImage::new(160, 120, vec![0.0; 160 * 120]).unwrap();
            }
            map.integrate(&f).unwrap();
        }
        map.voxels_in_sphere(&face, 0.04).unwrap().is_empty()
    };
    assert!(run([0.8, 4.0], false), "open space clears where the crate stood");
    assert!(!run([0.0, 0.0], false), "disabled: no return clears nothing");
    assert!(!run([2.5, 4.0], false), "nothing nearer than the near limit is cleared");
    assert!(!run([0.8, 4.0], true), "a frame without returns is a blind sensor, not open space");
    assert!(VoxelMap::new(VoxelMapConfig { no_return_clearing: [2.0, 1.0], ..Default::default() }).is_err());
}

/// `f` with every pixel whose return lies inside `b` marked as a person.
fn with_person_in(mut f: plantnav::frame::Frame, b: &LabelledBox) -> plantnav::frame::Frame {
    f.people = Some(b.mask_of(&f.depth, &f.intrinsics, &f.t_map_camera));
    f
}

#[test]
fn a_detected_person_is_lethal_and_leaves_no_class_behind() {
    // A person standing in traversable leaves: while the detector sees
    // them the cell is lethal (even where the head says passable plant);
    // once the map has seen the leaves for `person_memory_s` without them,
    // the cell is the leaves' again. The person's pixels never taught the
    // leaves a class.
    let leaves = block(SemanticClass::Plant, 0.9);
    let scene = SyntheticScene::ground_only().with_box(leaves);
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    let mut cm = plant_only_costmap();
    for i in 0..5 {
        map.integrate(&frame(&scene, f64::from(i))).unwrap();
    }
    cm.update(&mut map);
    let passable = PlantLayerConfig::default().passable_cost;
    assert_eq!(cm.master().cost_at(2.02, 0.0), Some(passable));
    for i in 5..10 {
        map.integrate(&with_person_in(frame(&scene, f64::from(i) * 0.2 + 4.0), &leaves)).unwrap();
    }
    cm.update(&mut map);
    assert_eq!(cm.master().cost_at(2.02, 0.0), Some(LETHAL_OBSTACLE), "a person is there");
    for i in 0..4 {
        map.integrate(&frame(&scene, 6.0 + f64::from(i) * 0.5)).unwrap();
    }
    cm.update(&mut map);
    assert_eq!(cm.master().cost_at(2.02, 0.0), Some(passable), "the leaves again, 1.5 s after the person");
}

#[test]
fn where_only_a_person_was_seen_is_lethal_and_a_bad_people_mask_is_an_error() {
    // Nothing but a detected person ever returned from these voxels: they
    // carry no class at all (the head's "passable plant" for those pixels
    // is not fused), so the cell is lethal.
    let person = block(SemanticClass::Plant, 0.9);
    let scene = SyntheticScene::ground_only().with_box(person);
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    for i in 0..5 {
        map.integrate(&with_person_in(frame(&scene, f64::from(i)), &person)).unwrap();
    }
    let mut cm = plant_only_costmap();
    cm.update(&mut map);
    assert_eq!(cm.master().cost_at(2.02, 0.0), Some(LETHAL_OBSTACLE));
    let mut short = frame(&scene, 9.0);
    short.people = Some(vec![true; 3]);
    assert!(map.integrate(&short).is_err(), "a people mask of the wrong size is an error");
    // Looked at but not seen (a frame from the same pose where the
    // person's pixels return nothing and the floor returns), what
    // only the person returned is forgotten 3 s after they were last seen:
    // no ray could ever clear it from behind leaves. Out of view it stays:
    // a bystander the robot turned away from is still standing there.
    let face = Point3::new(2.0, 0.0, 0.3);
    assert!(!map.voxels_in_sphere(&face, 0.04).unwrap().is_empty());
    let mut unseen = frame(&scene, 6.5);
    let mask = person.mask_of(&unseen.depth, &unseen.intrinsics, &unseen.t_map_camera);
    let depth: Vec<f32> = unseen.depth.data().iter().zip(&mask).map(|(d, m)| if *m { 0.0 } else { *d }).collect();
    unseen.depth = plantnav::camera::DepthImage::new(160, 120, depth).unwrap();
    map.integrate(&unseen).unwrap();
    assert!(!map.voxels_in_sphere(&face, 0.04).unwrap().is_empty(), "kept 2.5 s after");
    let mut away = unseen.clone();
    away.t_map_camera = optical_pose(Point3::new(0.0, 0.0, 0.6), std::f64::consts::PI, 0.35);
    away.stamp = 7.5;
    map.integrate(&away).unwrap();
    assert!(!map.voxels_in_sphere(&face, 0.04).unwrap().is_empty(), "kept out of view 3.5 s after");
    // A blind frame (leaves against the lens) is no look.
    let blind =
        Frame { depth: plantnav::camera::DepthImage::new(160, 120, vec![0.0; 160 * 120]).unwrap(), ..unseen.clone() };
    map.integrate(&Frame { stamp: 7.8, ..blind }).unwrap();
    assert!(!map.voxels_in_sphere(&face, 0.04).unwrap().is_empty(), "kept by a blind frame 3.8 s after");
    unseen.stamp = 8.0;
    map.integrate(&unseen).unwrap();
    assert!(map.voxels_in_sphere(&face, 0.04).unwrap().is_empty(), "forgotten in view 4 s after");
}

/// A box 0.8 m tall 2 m ahead, the top voxel of its front face, and a
/// close view from 0.7 m before it, where that top lies above the view and
/// the column beneath it in view.
fn tall_box(class: SemanticClass, traversability: f32) -> (LabelledBox, Point3<f64>) {
    (LabelledBox::new([2.0, -0.4, 0.0], [2.3, 0.4, 0.8], class, traversability), Point3::new(2.02, 0.0, 0.775))
}

/// The close view at `stamp`: with the box's pixels a person (`person`),
/// or without the box (the person gone: the floor where they stood).
fn close_up(scene: &SyntheticScene, stamp: f64, person: Option<&LabelledBox>) -> Frame {
    let pose = optical_pose(Point3::new(1.3, 0.0, 0.6), 0.0, 0.35);
    match person {
        Some(b) => with_person_in(scene.render(&camera(), &pose, 4, 0.9, stamp).unwrap(), b),
        None => SyntheticScene::ground_only().render(&camera(), &pose, 4, 0.9, stamp).unwrap(),
    }
}

#[test]
fn close_up_a_person_who_left_is_forgotten_above_the_view_and_one_who_stays_is_kept() {
    // A person seen whole from 2 m, then from close up. A person stands on
    // the floor, so a look at the column beneath their unseen top, with
    // no one seen near it, is a look at where they were.
    let (person, top) = tall_box(SemanticClass::Plant, 0.9);
    let scene = SyntheticScene::ground_only().with_box(person);
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    for i in 0..5 {
        map.integrate(&with_person_in(frame(&scene, f64::from(i) * 0.5), &person)).unwrap();
    }
    assert!(map.voxel_at(&top).unwrap().is_some_and(|v| v.only_person()));
    let close = optical_pose(Point3::new(1.3, 0.0, 0.6), 0.0, 0.35);
    assert!(camera().project(&(close.inverse() * top)).is_none(), "the top is above the close view");
    assert!(camera().project(&(close.inverse() * Point3::new(2.02, 0.0, 0.3))).is_some(), "its column is in view");
    // Still standing there: the top, unseen since 2 s, stays with the rest
    // of them (a torso or an arm overhangs the floor the camera sees).
    let mut stays = map.clone();
    for i in 0..12 {
        stays.integrate(&close_up(&scene, 2.5 + f64::from(i) * 0.5, Some(&person))).unwrap();
    }
    assert!(stays.voxel_at(&top).unwrap().is_some_and(|v| v.only_person()), "the unseen top stays");
    let mut cm = plant_only_costmap();
    cm.update(&mut stays);
    assert_eq!(cm.master().cost_at(2.02, 0.0), Some(LETHAL_OBSTACLE), "the person still there is lethal");
    // Gone: the top is forgotten too, 3 s after it was last seen (before,
    // only a voxel in view was, and the top stayed lethal for good).
    let mut left = map.clone();
    left.integrate(&close_up(&scene, 4.5, None)).unwrap();
    assert!(left.voxel_at(&top).unwrap().is_some(), "kept 2.5 s after");
    left.integrate(&close_up(&scene, 5.5, None)).unwrap();
    assert!(left.voxel_at(&top).unwrap().is_none(), "forgotten 3.5 s after");
}

#[test]
fn a_person_in_front_of_leaves_is_forgotten_and_what_else_returned_stays() {
    // A close look, with the top of the box above the view, after the box
    // was seen `plain` frames without a person and `person` frames as one:
    // the top voxel forgets the person and keeps what else returned, were
    // it most of the returns (leaves the person stood in) or not (the
    // fringe of the person where the mask fell short of the body: dropping
    // it freed a bystander's cell whose legs leaves hid, campaign 00398).
    let (b, top) = tall_box(SemanticClass::ArtificialObject, 0.0);
    let scene = SyntheticScene::ground_only().with_box(b);
    let look = |plain: u32, person: u32| {
        let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
        for i in 0..plain + person {
            let f = frame(&scene, f64::from(i) * 0.25);
            map.integrate(&if i < plain { f } else { with_person_in(f, &b) }).unwrap();
        }
        let v = map.voxel_at(&top).unwrap().cloned().unwrap();
        assert!(v.shows_person(1.0) && !v.only_person(), "the person and something else both returned here");
        map.integrate(&close_up(&scene, 6.0, None)).unwrap();
        map.voxel_at(&top).unwrap().cloned()
    };
    let leaves = look(8, 3).expect("the leaves stay");
    assert!(leaves.person_seen().is_none() && !leaves.shows_person(1.0), "the person is forgotten");
    assert_eq!(leaves.class(), SemanticClass::ArtificialObject, "what the leaves said stays");
    assert!(leaves.occupancy() > 0.5);
    let fringe = look(1, 5).expect("a person's fringe stays");
    assert!(!fringe.shows_person(1.0) && fringe.class() == SemanticClass::ArtificialObject);
}

#[test]
fn stamps_keep_their_order_when_a_long_lived_map_moves_its_epoch() {
    // ROS stamps (seconds since 1970) a month apart: the map's 32-bit
    // millisecond stamps move their epoch, and what was old stays older.
    let scene = SyntheticScene::ground_only().with_box(block(SemanticClass::ArtificialObject, 0.0));
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    let t0 = 1.765e9;
    map.integrate(&frame(&scene, t0)).unwrap();
    map.integrate(&frame(&scene, t0 + 0.25)).unwrap();
    let (k, v) = map.iter().next().unwrap();
    assert_eq!(map.map_stamp(t0 + 0.25), v.last_update());
    assert!((map.seconds(v.created()) - t0).abs() < 1e-3);
    let month = 30.0 * 86_400.0;
    map.integrate(&frame(&scene, t0 + month)).unwrap();
    let v = map.get(k).unwrap();
    assert!((map.seconds(v.last_update()) - t0 - month).abs() < 1e-3);
    assert!(v.created() < map.map_stamp(t0 + month - 3600.0), "created long before");
    assert!(!v.shows_person(3.0));
    let e = map.integrate(&frame(&scene, f64::NAN)).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}

#[test]
fn a_person_who_left_is_cleared_against_a_background_of_depth_edges() {
    // Foliage-like background: 3 cm posts every 6 cm at 2.5 m before a wall
    // at 3.2 m, so every pixel behind the person lies at a depth edge
    // (edge pixels insert nothing); beside them a solid post.
    let post = LabelledBox::new([2.5, 0.5, 0.0], [2.8, 0.8, 1.0], SemanticClass::ArtificialObject, 0.0);
    let mut background = SyntheticScene::ground_only()
        .with_box(LabelledBox::new([3.2, -1.5, 0.0], [3.4, 1.5, 1.5], SemanticClass::ArtificialObject, 0.0))
        .with_box(post);
    for k in 0..20 {
        let y = -0.8 + 0.06 * f64::from(k);
        background =
            background.with_box(LabelledBox::new([2.5, y, 0.0], [2.53, y + 0.03, 1.0], SemanticClass::Plant, 0.9));
    }
    let person = LabelledBox::new([1.2, -0.2, 0.0], [1.5, 0.2, 1.0], SemanticClass::ArtificialObject, 0.0);
    let with_person = background.clone().with_box(person);
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    for i in 0..10 {
        map.integrate(&frame(&with_person, f64::from(i))).unwrap();
    }
    let chest = Point3::new(1.2, 0.0, 0.5);
    assert!(!map.voxels_in_sphere(&chest, 0.04).unwrap().is_empty());
    let around_post =
        parry3d_f64::bounding_volume::Aabb::new(Point3::new(2.4, 0.45, 0.1), Point3::new(2.85, 0.85, 1.0));
    let post_voxels = |map: &VoxelMap| map.voxels_in_aabb(&around_post).unwrap().len();
    let before = post_voxels(&map);
    assert!(before > 10);
    // The person walks off; the rays at the posts' edges clear up to just
    // short of the nearest surface around them.
    for i in 10..40 {
        map.integrate(&frame(&background, f64::from(i))).unwrap();
    }
    assert!(map.voxels_in_sphere(&chest, 0.04).unwrap().is_empty(), "where the person stood is still occupied");
    assert!(post_voxels(&map) >= before, "the solid post was eroded");
}

#[test]
fn what_the_body_met_inside_passable_leaves_stays_lethal_through_rays_and_a_save() {
    // Traversable leaves at 2.0..2.3 m; the robot pushes in and its body
    // meets something the camera never showed (a post among the leaves).
    let leaves = SyntheticScene::ground_only().with_box(block(SemanticClass::Plant, 0.9));
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    for i in 0..3 {
        map.integrate(&frame(&leaves, f64::from(i))).unwrap();
    }
    let mut cm = plant_only_costmap();
    cm.update(&mut map);
    let passable = PlantLayerConfig::default().passable_cost;
    assert_eq!(cm.master().cost_at(2.02, 0.02), Some(passable), "the leaves are passable before");
    let post = Point3::new(2.02, 0.02, 0.3);
    let key = map.add_contact(&post, 3.0).unwrap();
    assert!(map.get(key).unwrap().contact());
    // Later frames see only the leaves (the post is behind them) and, once
    // the leaves are gone, open space: neither clears what the body met.
    for i in 4..10 {
        map.integrate(&frame(&leaves, f64::from(i))).unwrap();
    }
    for i in 10..40 {
        map.integrate(&frame(&SyntheticScene::ground_only(), f64::from(i))).unwrap();
    }
    cm.update(&mut map);
    assert_eq!(cm.master().cost_at(2.02, 0.02), Some(LETHAL_OBSTACLE));
    let (i, j) = geometry().world_to_cell(2.02, 0.02).unwrap();
    let e = PlantLayer::new(PlantLayerConfig::default()).explain_cell(&map, &geometry(), i, j);
    assert_eq!((e.contact, e.lethal_keys.clone()), (1, vec![key]));
    // A saved map keeps it.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.pnvm");
    map.save(&path).unwrap();
    let loaded = VoxelMap::load(&path).unwrap();
    assert!(loaded.get(key).is_some_and(|v| v.contact() && v.occupancy() > 0.9));
    let e = map.add_contact(&Point3::new(f64::NAN, 0.0, 0.3), 41.0).unwrap_err();
    assert!(e.to_string().contains("NaN"), "{e}");
    // A contact stamped far from the frames saturates its own stamps and
    // never moves the map's epoch (which would age every other voxel).
    let before: Vec<_> = map.iter().map(|(k, v)| (k, v.last_update())).collect();
    map.add_contact(&Point3::new(1.5, 0.5, 0.3), 1.0e9).unwrap();
    assert!(before.iter().all(|(k, t)| map.get(*k).unwrap().last_update() == *t));
}
