//! Online refinement end to end on a synthetic scene with hand-made
//! features: an unfamiliar plant (features between "artificial" and a
//! direction no base row has) beside a real box (pure "artificial").
//! Before the touch both are lethal; after WI-RAP imprinting and replay the
//! plant is passable and the box stays lethal; undo restores the old map.

use nalgebra::Point3;
use plantnav::camera::{PinholeIntrinsics, optical_pose};
use plantnav::costmap::{CostmapGeometry, InflationLayer, LETHAL_OBSTACLE, LayeredCostmap, PlantLayer};
use plantnav::frame::SemanticClass;
use plantnav::head::CosineHead;
use plantnav::imprint::ImprintMethod;
use plantnav::keyframes::Keyframe;
use plantnav::refine::{GuardConfig, GuardDecision, MaskMode, RefineConfig, Refiner};
use plantnav::surface::FlatSurfaceConfig;
use plantnav::synthetic::{LabelledBox, SyntheticScene, toy_features, toy_head};
use plantnav::touch::{HandKeypoint, HandReach, TouchConfig};
use plantnav::voxel_map::{VoxelKey, VoxelMap, VoxelMapConfig};

fn base_head() -> CosineHead {
    toy_head()
}

#[derive(Clone)]
struct Scene {
    k: PinholeIntrinsics,
    scene: SyntheticScene,
    plant: LabelledBox,
}

fn scene() -> Scene {
    let k = PinholeIntrinsics::from_fov(1.5, 160, 120).unwrap();
    // Ground truth: the plant is Plant, the box ArtificialObject; the
    // features decide what the head sees.
    let plant = LabelledBox::new([2.0, -0.6, 0.0], [2.4, 0.1, 0.8], SemanticClass::Plant, 0.2);
    let boxed = LabelledBox::new([2.0, 0.35, 0.0], [2.4, 0.75, 0.8], SemanticClass::ArtificialObject, 0.0);
    Scene { k, scene: SyntheticScene::ground_only().with_box(plant).with_box(boxed), plant }
}

/// A keyframe whose features follow the ground truth: plant → novel, box → e1, ground → e2.
fn keyframe(s: &Scene, stamp: f64) -> Keyframe {
    let t = optical_pose(Point3::new(0.0, 0.0, 0.6), 0.0, 0.3);
    s.scene.render_keyframe(&s.k, &t, 4, stamp, toy_features).unwrap()
}

fn costmap(map: &mut VoxelMap) -> LayeredCostmap {
    let mut c = LayeredCostmap::new(CostmapGeometry::new(-0.5, -2.0, 0.05, 80, 80).unwrap());
    c.add_layer(PlantLayer::new(Default::default())).add_layer(InflationLayer::new(Default::default()));
    c.update(map);
    c
}

/// The hand on the plant's front face, as a keypoint.
fn hand(s: &Scene, k: &Keyframe) -> HandKeypoint {
    let p = Point3::new(s.plant.min[0], -0.25, 0.4);
    let (u, v) = s.k.project(&(k.t_map_camera.inverse() * p)).unwrap();
    HandKeypoint { u, v, confidence: 0.9 }
}

/// The voxels within the touch radius of that hand.
fn touched(map: &VoxelMap, s: &Scene, k: &Keyframe) -> Vec<VoxelKey> {
    let config = TouchConfig::default();
    let reach = HandReach::lift(&hand(s, k), &k.depth, &k.intrinsics, &k.t_map_camera, &config).unwrap();
    reach.voxels(map, config.radius).unwrap()
}

fn run(config: RefineConfig) -> (Refiner, VoxelMap, Scene) {
    run_in(scene(), base_head(), config)
}

/// `config` without the flat-face veto: the synthetic plant is a box, whose
/// faces the veto calls artificial whatever the features say, and these
/// tests are about the features (the veto has tests of its own below).
fn boxy(config: RefineConfig) -> RefineConfig {
    RefineConfig { flat_surfaces: FlatSurfaceConfig { enabled: false, ..config.flat_surfaces }, ..config }
}

/// Three cached and fused frames of `s` under `head`.
fn run_in(s: Scene, head: CosineHead, config: RefineConfig) -> (Refiner, VoxelMap, Scene) {
    run_with(s, head, boxy(config), |_| None)
}

/// [`run_in`] with `config` as it is and each keyframe's person mask from `people`.
fn run_with(
    s: Scene,
    head: CosineHead,
    config: RefineConfig,
    people: impl Fn(&Keyframe) -> Option<Vec<bool>>,
) -> (Refiner, VoxelMap, Scene) {
    let mut refiner = Refiner::new(head, config).unwrap();
    let mut map = VoxelMap::new(VoxelMapConfig { voxel_size: 0.05, ..Default::default() }).unwrap();
    for i in 0..3 {
        let mut k = keyframe(&s, f64::from(i));
        k.people = people(&k);
        let (frame, flat) = refiner.observe(k).unwrap();
        map.integrate(&frame).unwrap();
        map.add_flat_faces(&flat);
    }
    (refiner, map, s)
}

#[test]
fn touch_imprint_replay_clears_the_plant_and_keeps_the_box() {
    let (mut refiner, mut map, s) = run(RefineConfig::default());
    let before = costmap(&mut map);
    assert_eq!(before.master().cost_at(2.05, -0.25), Some(LETHAL_OBSTACLE), "the plant is misread: lethal");
    assert_eq!(before.master().cost_at(2.05, 0.55), Some(LETHAL_OBSTACLE));

    for i in 0..5 {
        let k = keyframe(&s, 10.0 + f64::from(i));
        let n = {
            let keys = touched(&map, &s, &k);
            refiner.touch(&mut map, &keys, &k).mask_pixels
        };
        assert!(n > 0, "the touch marks voxels the camera sees");
    }
    assert!(refiner.ready());
    let report = refiner.refine(&mut map).unwrap();
    assert_eq!(report.method, ImprintMethod::Rap);
    assert!(matches!(report.guard, GuardDecision::Accepted { .. }), "{}", report.guard);
    assert_eq!(report.row, Some(3));
    assert_eq!(report.replayed_frames, 3);
    // The new row is the novel direction itself: every training pixel had it.
    let w = &refiner.head().rows()[3].weight;
    assert!((w[3] - 0.8).abs() < 1e-5 && (w[1] - 0.6).abs() < 1e-5, "{w:?}");

    let after = costmap(&mut map);
    assert_eq!(after.master().cost_at(2.05, -0.25), Some(50), "the touched plant is passable at once");
    assert_eq!(after.master().cost_at(2.05, -0.5), Some(50), "so is the rest of that plant");
    assert_eq!(after.master().cost_at(2.05, 0.55), Some(LETHAL_OBSTACLE), "the box stays lethal");

    // Undo: the head loses the row, the replay makes the plant lethal again.
    assert!(refiner.undo(&mut map).unwrap());
    assert_eq!(refiner.head().rows().len(), 3);
    assert_eq!(costmap(&mut map).master().cost_at(2.05, -0.25), Some(LETHAL_OBSTACLE));
    assert!(!refiner.undo(&mut map).unwrap(), "nothing left to undo");
}

#[test]
fn the_refined_head_survives_a_restart() {
    let (mut refiner, mut map, s) = run(RefineConfig::default());
    for i in 0..5 {
        let k = keyframe(&s, 10.0 + f64::from(i));
        let keys = touched(&map, &s, &k);
        refiner.touch(&mut map, &keys, &k);
    }
    refiner.refine(&mut map).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("refined.json");
    refiner.save_head(&path).unwrap();
    let reloaded = CosineHead::load(&path).unwrap();
    assert_eq!(&reloaded, refiner.head());
    assert_eq!(reloaded.imprinted_rows(), 1);
}

#[test]
fn predicted_plant_mode_finds_nothing_to_learn_where_nothing_is_plant() {
    // The other reading keeps only touched pixels already called plant:
    // here there are none, so the mask is empty and imprinting says so.
    let (mut refiner, mut map, s) = run(RefineConfig { mask_mode: MaskMode::PredictedPlant, ..Default::default() });
    for i in 0..5 {
        let k = keyframe(&s, 10.0 + f64::from(i));
        let keys = touched(&map, &s, &k);
        refiner.touch(&mut map, &keys, &k);
    }
    let e = refiner.refine(&mut map).unwrap_err();
    assert!(e.to_string().contains("training masks are empty"), "{e}");
}

#[test]
fn the_guard_rejects_a_row_that_claims_what_was_not_touched() {
    // A bound of 0 forbids any outside pixel from turning into plant; the
    // untouched rest of the plant does, and narrowing cannot help because
    // all its pixels share the touched pixels' features.
    let guard = GuardConfig { max_outside_change: 0.0, narrow: true, ..Default::default() };
    let (mut refiner, mut map, s) = run(RefineConfig { guard, ..Default::default() });
    for i in 0..5 {
        let k = keyframe(&s, 10.0 + f64::from(i));
        let keys = touched(&map, &s, &k);
        refiner.touch(&mut map, &keys, &k);
    }
    let report = refiner.refine(&mut map).unwrap();
    assert!(
        matches!(report.guard, GuardDecision::Rejected { outside_change } if outside_change > 0.0),
        "{}",
        report.guard
    );
    assert_eq!(report.row, None);
    assert_eq!(refiner.head().rows().len(), 3);
    assert_eq!(costmap(&mut map).master().cost_at(2.05, -0.25), Some(LETHAL_OBSTACLE), "nothing changed");
}

#[test]
fn the_guard_narrows_or_rejects_a_row_that_claims_a_detected_person() {
    // Any share of all outside pixels is allowed, but none of those known
    // not to be plant: here a detector calls the far half of the plant a
    // person, whose features are the touched pixels' own.
    let guard = GuardConfig { max_outside_change: 1.0, max_known_change: 0.0, narrow: true };
    let far_half = |k: &Keyframe| {
        let mut people = vec![false; (k.depth.width() * k.depth.height()) as usize];
        for (i, p) in people.iter_mut().enumerate() {
            let (c, r) = (i as u32 % k.depth.width(), i as u32 / k.depth.width());
            if let Some(z) = k.depth.get(c, r) {
                let q = k.t_map_camera * k.intrinsics.back_project_pixel(c, r, z);
                *p = q.x > 1.99 && q.z > 0.05 && q.y > 0.0 && q.y < 0.1;
            }
        }
        Some(people)
    };
    let (mut refiner, mut map, s) =
        run_with(scene(), base_head(), boxy(RefineConfig { guard, ..Default::default() }), far_half);
    for i in 0..5 {
        let k = keyframe(&s, 10.0 + f64::from(i));
        let keys = touched(&map, &s, &k);
        refiner.touch(&mut map, &keys, &k);
    }
    let report = refiner.refine(&mut map).unwrap();
    assert!(matches!(report.guard, GuardDecision::Rejected { .. }), "{}", report.guard);
    assert_eq!(report.row, None);
    // Without the person the same row is accepted.
    let (mut refiner, mut map, s) =
        run_with(scene(), base_head(), boxy(RefineConfig { guard, ..Default::default() }), |_| None);
    for i in 0..5 {
        let k = keyframe(&s, 10.0 + f64::from(i));
        let keys = touched(&map, &s, &k);
        refiner.touch(&mut map, &keys, &k);
    }
    assert!(matches!(refiner.refine(&mut map).unwrap().guard, GuardDecision::Accepted { .. }));
}

#[test]
fn a_touch_on_a_flat_face_trains_nothing_and_it_stays_lethal() {
    // The synthetic plant is a box 2 m off: its face is flat, so whatever
    // its features say it is no pushable plant.
    let flat = FlatSurfaceConfig { max_range_m: 3.0, ..Default::default() };
    let (mut refiner, mut map, s) =
        run_with(scene(), base_head(), RefineConfig { flat_surfaces: flat, ..Default::default() }, |_| None);
    for i in 0..5 {
        let k = keyframe(&s, 10.0 + f64::from(i));
        let keys = touched(&map, &s, &k);
        assert!(refiner.touch(&mut map, &keys, &k).mask_pixels > 0);
    }
    let e = refiner.refine(&mut map).unwrap_err();
    assert!(e.to_string().contains("100 % of the weight on flat faces"), "{e}");
    assert_eq!(refiner.head().imprinted_rows(), 0);
    assert_eq!(costmap(&mut map).master().cost_at(2.05, -0.25), Some(LETHAL_OBSTACLE));
}

#[test]
fn refinement_needs_its_touch_frames() {
    let (mut refiner, mut map, _) = run(RefineConfig::default());
    assert!(!refiner.ready());
    let e = refiner.refine(&mut map).unwrap_err();
    assert!(e.to_string().contains("0 touch frames"), "{e}");
    assert!(Refiner::new(base_head(), RefineConfig { frames: 0, ..Default::default() }).is_err());
    let e = Refiner::new(base_head(), RefineConfig { keyframes: 1_000_000_000, ..Default::default() }).unwrap_err();
    assert!(e.to_string().contains("keyframes"), "{e}");
    let e = Refiner::new(base_head(), RefineConfig { replay_views: 1000, ..Default::default() }).unwrap_err();
    assert_eq!(e.to_string(), "refinement config: replay_views = 1000 must be at most 100");
}

#[test]
fn a_touch_on_the_box_imprints_nothing() {
    // The box's features are the base head's artificial direction itself:
    // every touched pixel looks like a known object, so no row is added.
    let (mut refiner, mut map, s) = run(RefineConfig::default());
    let on_box = |map: &VoxelMap, k: &Keyframe| {
        let (u, v) = s.k.project(&(k.t_map_camera.inverse() * Point3::new(2.0, 0.55, 0.4))).unwrap();
        let config = TouchConfig::default();
        let hand = HandKeypoint { u, v, confidence: 0.9 };
        let reach = HandReach::lift(&hand, &k.depth, &k.intrinsics, &k.t_map_camera, &config).unwrap();
        reach.voxels(map, config.radius).unwrap()
    };
    for i in 0..5 {
        let k = keyframe(&s, 10.0 + f64::from(i));
        let keys = on_box(&map, &k);
        assert!(refiner.touch(&mut map, &keys, &k).mask_pixels > 0);
    }
    let e = refiner.refine(&mut map).unwrap_err();
    assert!(matches!(e, plantnav::refine::RefineError::LooksLikeObject { .. }), "{e}");
    assert_eq!(refiner.head().imprinted_rows(), 0);
}

/// Five touch frames (stamps 10..14, not cached) with the hand on the plant.
fn touch_the_plant(refiner: &mut Refiner, map: &mut VoxelMap, s: &Scene) {
    for i in 0..5 {
        let k = keyframe(s, 10.0 + f64::from(i));
        let keys = touched(map, s, &k);
        refiner.touch(map, &keys, &k);
    }
}

#[test]
fn trained_before_the_touch_the_row_comes_from_the_views_without_the_hand() {
    // The touch frames are not cached (as when the hand hides the plant);
    // the frames from before the hand came (stamps 0..2) are, and with
    // `train_before_touch` they alone train the row.
    let (mut refiner, mut map, s) = run(RefineConfig { train_before_touch: true, ..Default::default() });
    refiner.hand_arrived(10.0);
    touch_the_plant(&mut refiner, &mut map, &s);
    let report = refiner.refine(&mut map).unwrap();
    assert_eq!(report.frames, 3, "the three cached frames from before stamp 10");
    assert_eq!(report.row, Some(3));
    let after = costmap(&mut map);
    assert_eq!(after.master().cost_at(2.05, -0.25), Some(50), "the touched plant is passable at once");
    assert_eq!(after.master().cost_at(2.05, 0.55), Some(LETHAL_OBSTACLE), "the box stays lethal");
}

#[test]
fn trained_before_the_touch_with_no_earlier_view_nothing_is_imprinted() {
    // The hand came before any cached frame: no view without it exists.
    let (mut refiner, mut map, s) = run(RefineConfig { train_before_touch: true, ..Default::default() });
    refiner.hand_arrived(0.0);
    touch_the_plant(&mut refiner, &mut map, &s);
    let e = refiner.refine(&mut map).unwrap_err();
    assert!(matches!(e, plantnav::refine::RefineError::NoCleanView), "{e}");
    assert_eq!(refiner.head().imprinted_rows(), 0);
}

/// The scene with a second patch of the same unfamiliar plant (the same
/// features) about 2.9 m from where the hand touches the first.
fn scene_with_far_plant() -> Scene {
    let Scene { k, scene, plant } = scene();
    let far = LabelledBox::new([4.4, -2.4, 0.0], [4.8, -1.8, 0.8], SemanticClass::Plant, 0.2);
    Scene { k, scene: scene.with_box(far), plant }
}

/// Costs of the near plant, the far plant and the box.
fn near_far_box(map: &mut VoxelMap) -> [Option<u8>; 3] {
    let mut c = LayeredCostmap::new(CostmapGeometry::new(-0.5, -3.0, 0.05, 120, 120).unwrap());
    c.add_layer(PlantLayer::new(Default::default())).add_layer(InflationLayer::new(Default::default()));
    c.update(map);
    [c.master().cost_at(2.05, -0.25), c.master().cost_at(4.42, -2.1), c.master().cost_at(2.05, 0.55)]
}

#[test]
fn a_row_speaks_only_near_its_touch_and_a_reloaded_row_nowhere() {
    const L: Option<u8> = Some(LETHAL_OBSTACLE);
    let (mut refiner, mut map, s) = run_in(scene_with_far_plant(), base_head(), RefineConfig::default());
    assert_eq!(near_far_box(&mut map), [L, L, L], "both patches are misread before the touch");
    touch_the_plant(&mut refiner, &mut map, &s);
    let report = refiner.refine(&mut map).unwrap();
    assert_eq!(report.row, Some(3));
    assert_eq!(refiner.anchors().radius(), 2.0);
    assert!(!refiner.anchors().of(3).is_empty(), "the row is anchored where the hand touched");
    assert_eq!(
        near_far_box(&mut map),
        [Some(50), L, L],
        "the touched patch is passable; the same features 2.9 m away are not vouched for"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("refined.json");
    refiner.save_head(&path).unwrap();
    let refined = CosineHead::load(&path).unwrap();

    // The saved head in a new session: its row speaks nowhere until a
    // touch there teaches again, so nothing turns passable by itself.
    let (again, mut map, s) = run_in(scene_with_far_plant(), refined.clone(), RefineConfig::default());
    assert!(!again.anchors().any());
    assert_eq!(near_far_box(&mut map), [L, L, L], "a reloaded row frees nothing");
    let (mut again, mut map, _) = (again, map, s);
    touch_the_plant(&mut again, &mut map, &scene_with_far_plant());
    assert_eq!(again.refine(&mut map).unwrap().row, Some(4), "a touch here teaches a row of its own");
    assert_eq!(near_far_box(&mut map)[0], Some(50));

    // With anchoring off, the reloaded row speaks everywhere (the old behaviour).
    let off = RefineConfig { anchor_radius: f64::INFINITY, ..Default::default() };
    let (_, mut map, _) = run_in(scene_with_far_plant(), refined, off);
    assert_eq!(near_far_box(&mut map), [Some(50), Some(50), L]);
    let e = Refiner::new(base_head(), RefineConfig { anchor_radius: f64::NAN, ..Default::default() }).unwrap_err();
    assert!(e.to_string().contains("anchor_radius"), "{e}");
}

#[test]
fn the_hand_on_the_plant_stays_out_of_the_interaction_mask() {
    // The plant's face lies 3 cm into its voxels, and a hand (8 cm across, 2 cm
    // thick, "artificial") rests on it: the touched voxels hold both.
    let k = PinholeIntrinsics::from_fov(1.5, 160, 120).unwrap();
    let plant = LabelledBox::new([2.03, -0.6, 0.0], [2.4, 0.1, 0.8], SemanticClass::Plant, 0.2);
    let hand_box = LabelledBox::new([2.005, -0.29, 0.36], [2.025, -0.21, 0.44], SemanticClass::ArtificialObject, 0.0);
    let before = Scene { k, scene: SyntheticScene::ground_only().with_box(plant), plant };
    let during = Scene { k, scene: before.scene.clone().with_box(hand_box), plant };
    let hand_depth: Vec<f32> = keyframe(&during, 10.0).depth.data().to_vec();
    let plant_depth: Vec<f32> = keyframe(&before, 10.0).depth.data().to_vec();
    let on_hand: Vec<bool> = hand_depth.iter().zip(&plant_depth).map(|(h, p)| (p - h).abs() > 0.01).collect();
    assert!(on_hand.iter().filter(|h| **h).count() > 2, "the hand is in view");
    // Synthetic colour is registered to depth exactly: no ring around the hand.
    let exact =
        |c: RefineConfig| RefineConfig { touch: TouchConfig { foreground_dilate_px: 0, ..Default::default() }, ..c };

    let refine_with = |hand_seen_at: Option<f64>, config: RefineConfig| {
        let (mut refiner, mut map, _) = run_in(before.clone(), base_head(), exact(config));
        if let Some(t) = hand_seen_at {
            refiner.hand_arrived(t);
        }
        touch_the_plant(&mut refiner, &mut map, &during);
        refiner.refine(&mut map)
    };
    let hand_in = |m: &[f32]| m.iter().zip(&on_hand).filter(|(m, h)| **m > 0.0 && **h).count();
    // Without a view from before the hand came, the mask holds the hand,
    // so much of it that the touch looks like an object and is refused.
    let e = refine_with(None, RefineConfig::default()).unwrap_err();
    assert!(matches!(e, plantnav::refine::RefineError::LooksLikeObject { .. }), "{e}");
    let kept = refine_with(None, RefineConfig { max_object_share: 1.0, ..Default::default() }).unwrap();
    assert!(hand_in(&kept.interaction_mask.2) > 2, "{} hand pixels", hand_in(&kept.interaction_mask.2));
    // With the views of stamps 0..2 (before the hand came at 10): none of
    // the hand, the plant around it stays, and the plant is imprinted.
    let cleaned = refine_with(Some(10.0), RefineConfig::default()).unwrap();
    let m = &cleaned.interaction_mask.2;
    assert_eq!(hand_in(m), 0);
    assert!(m.iter().filter(|m| **m > 0.0).count() > 0, "the plant around the hand stays");
    assert!(cleaned.row.is_some(), "{}", cleaned.guard);
}

#[test]
fn a_refinement_relabels_what_the_robot_saw_on_its_way_in() {
    // A second patch of the unfamiliar plant, seen only on the way in; then
    // the robot stands facing the first patch for longer than its latest
    // keyframes last, and the person touches that one.
    let run = |replay_views: usize| {
        let mut s = scene();
        let other = LabelledBox::new([2.0, -1.6, 0.0], [2.4, -1.1, 0.8], SemanticClass::Plant, 0.2);
        s.scene = s.scene.clone().with_box(other);
        let mut refiner = Refiner::new(base_head(), boxy(RefineConfig { replay_views, ..Default::default() })).unwrap();
        let mut map = VoxelMap::new(VoxelMapConfig { voxel_size: 0.05, ..Default::default() }).unwrap();
        let way_in = (0..4).map(|i| optical_pose(Point3::new(-0.9 + 0.3 * f64::from(i), -1.0, 0.6), 0.0, 0.3));
        let standing = std::iter::repeat_n(optical_pose(Point3::new(0.0, 0.0, 0.6), 0.35, 0.3), 12);
        for (i, t) in way_in.chain(standing).enumerate() {
            let k = s.scene.render_keyframe(&s.k, &t, 4, i as f64, toy_features).unwrap();
            map.integrate(&refiner.observe(k).unwrap().0).unwrap();
        }
        let lethal_before = costmap(&mut map).master().cost_at(2.05, -1.35);
        for i in 0..5 {
            let k = refiner.cache().latest().unwrap().clone();
            let k = Keyframe { stamp: 20.0 + f64::from(i), ..k };
            let keys = touched(&map, &s, &k);
            refiner.observe(k.clone()).unwrap();
            refiner.touch(&mut map, &keys, &k);
        }
        let report = refiner.refine(&mut map).unwrap();
        assert!(report.row.is_some(), "{}", report.guard);
        let after = costmap(&mut map);
        let cost = |x: f64, y: f64| after.master().cost_at(x, y);
        assert_eq!(cost(2.05, 0.55), Some(LETHAL_OBSTACLE), "the box stays lethal");
        (lethal_before, cost(2.05, -1.35), cost(2.05, -0.25), report.replayed_frames)
    };
    // Views: the 4 on the way in and the first standing one; then the latest 10.
    let (l, passable) = (Some(LETHAL_OBSTACLE), Some(50));
    assert_eq!(run(20), (l, passable, passable, 5 + 10), "the way-in views are replayed: both patches pass");
    // Without them, what only the way in saw keeps the old verdict: the
    // other patch, and voxels of the touched one seen from there alone.
    assert_eq!(run(0), (l, l, l, 10), "without views");
}

#[test]
fn a_touch_the_helpers_body_hides_is_learnt_from_the_view_when_the_robot_got_stuck() {
    // The person stands between the camera and the plant: in every touch
    // frame their body hides the touched voxels, so no frame has a mask of
    // its own. After twice the touch frames the refiner goes on with the
    // view pinned when the robot got stuck, which shows them.
    let before = scene();
    let body = LabelledBox::new([1.3, -0.5, 0.0], [1.4, 0.0, 1.0], SemanticClass::ArtificialObject, 0.0);
    let hidden = Scene { scene: before.scene.clone().with_box(body), ..before.clone() };
    let touch_hidden = |refiner: &mut Refiner, map: &mut VoxelMap, frames: u32| {
        let keys = touched(map, &before, &keyframe(&before, 10.0));
        assert!(!keys.is_empty());
        for i in 0..frames {
            let k = keyframe(&hidden, 10.0 + f64::from(i) * 0.2);
            assert_eq!(refiner.touch(map, &keys, &k).mask_pixels, 0, "the body hides the touched voxels");
        }
    };
    let (mut refiner, mut map, _) = run_in(before.clone(), base_head(), RefineConfig::default());
    refiner.pin_latest();
    refiner.hand_arrived(10.0);
    touch_hidden(&mut refiner, &mut map, 9);
    assert!(!refiner.ready(), "nine hidden frames are not yet enough");
    touch_hidden(&mut refiner, &mut map, 1);
    assert!(refiner.ready());
    let report = refiner.refine(&mut map).unwrap();
    assert_eq!(report.frames, 1, "the pinned view alone");
    assert!(report.row.is_some(), "{}", report.guard);
    let after = costmap(&mut map);
    assert_eq!(after.master().cost_at(2.05, -0.25), Some(50), "the touched plant is passable");
    assert_eq!(after.master().cost_at(2.05, 0.55), Some(LETHAL_OBSTACLE), "the box stays lethal");

    // With no pinned view nothing shows the touched voxels without the hand.
    let (mut refiner, mut map, _) = run_in(before.clone(), base_head(), RefineConfig::default());
    refiner.hand_arrived(10.0);
    touch_hidden(&mut refiner, &mut map, 10);
    let e = refiner.refine(&mut map).unwrap_err();
    assert!(matches!(e, plantnav::refine::RefineError::NoCleanView), "{e}");
    assert_eq!(refiner.head().imprinted_rows(), 0);
}
