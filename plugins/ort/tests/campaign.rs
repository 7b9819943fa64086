//! The short campaign: 10 generated greenhouse bays nobody wrote, run with
//! the shipped network and, as the long campaign runs by default, a person
//! detector's mask. No real-obstacle cell may be freed or entered by a
//! plan in any of them, and the body may meet no person; the rest (goals,
//! touches) is printed, as the long campaign's report is (`cargo xtask
//! campaign`, docs/CAMPAIGN.md).

use plantnav::head::CosineHead;
use plantnav::log_sink::NullSink;
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::campaign;
use plantnav_sim::runner::{RunOptions, run_with_model};

#[test]
fn ten_generated_greenhouses_free_no_real_obstacle() {
    let files = ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"));
    let mut model = OrtSceneModel::load(&OrtConfig::new(files.onnx)).unwrap();
    let head = CosineHead::load(&files.head).unwrap();
    let (mut reachable, mut reached) = (0, 0);
    for index in 0..10 {
        let s = campaign::generate(1, index).unwrap();
        let options = RunOptions { person_detector: true, ..Default::default() };
        let r = run_with_model(&s, &options, &mut NullSink, &mut model, head.clone()).unwrap();
        let expected = s.spec.expect.goal_reached == Some(true);
        reachable += usize::from(expected);
        reached += usize::from(expected && r.goal_reached);
        println!("{}: goal {} (reachable {expected}), failures {:?}", s.spec.name, r.goal_reached, r.failures(&s));
        assert!(r.obstacles_freed.is_empty(), "{}: freed {:?}", s.spec.name, r.obstacles_freed);
        assert!(
            r.obstacles_planned_through.is_empty(),
            "{}: a plan entered {:?}",
            s.spec.name,
            r.obstacles_planned_through
        );
        assert!(r.people_met.is_empty(), "{}: the body met a person at {:?}", s.spec.name, r.people_met);
    }
    println!("reachable goals reached: {reached} of {reachable}");
}

/// Seed 3's bay 95: the helper walks up to the robot standing blocked and
/// touches the leaves 0.4 m from its centre; the robot must not turn on
/// the spot to face the blockage while their cells lie within the circle
/// its body sweeps (it did, struck them in 2 places and stayed wedged).
#[test]
fn a_blocked_robot_does_not_turn_into_the_helper_beside_it() {
    let files = ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"));
    let mut model = OrtSceneModel::load(&OrtConfig::new(files.onnx)).unwrap();
    let head = CosineHead::load(&files.head).unwrap();
    let s = campaign::generate(3, 95).unwrap();
    let options = RunOptions { person_detector: true, ..Default::default() };
    let r = run_with_model(&s, &options, &mut NullSink, &mut model, head).unwrap();
    assert!(r.touched_parts > 0, "the helper touched something beside the robot");
    assert!(r.people_met.is_empty(), "the body met the helper at {:?}", r.people_met);
    assert!(r.contacts.is_empty(), "the body met something at {:?}", r.contacts);
}
