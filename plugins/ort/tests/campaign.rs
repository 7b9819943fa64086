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
use plantnav_sim::report::Report;
use plantnav_sim::runner::{RunOptions, run_with_model};
use plantnav_sim::scenario::Scenario;

/// The shipped network and head.
fn shipped() -> (OrtSceneModel, CosineHead) {
    let files = ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"));
    (OrtSceneModel::load(&OrtConfig::new(files.onnx)).unwrap(), CosineHead::load(&files.head).unwrap())
}

/// Bay `index` of the campaign with `seed`, run as the long campaign runs
/// it: with a person detector's mask.
fn run_bay(seed: u64, index: u64, model: &mut OrtSceneModel, head: &CosineHead) -> (Scenario, Report) {
    let s = campaign::generate(seed, index).unwrap();
    let options = RunOptions { person_detector: true, ..Default::default() };
    let r = run_with_model(&s, &options, &mut NullSink, model, head.clone()).unwrap();
    (s, r)
}

#[test]
fn ten_generated_greenhouses_free_no_real_obstacle() {
    let (mut model, head) = shipped();
    let (mut reachable, mut reached) = (0, 0);
    for index in 0..10 {
        let (s, r) = run_bay(1, index, &mut model, &head);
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

/// Seed 3's bay 95: the helper walked up to the robot standing blocked and
/// touched the leaves 0.4 m from its centre, and the robot turned on the
/// spot to face the blockage, struck them in 2 places and stayed wedged.
/// The robot now does not turn while a person's cells lie within the
/// circle its body sweeps; since people also keep their body's half width
/// from a standing robot, this helper no longer reaches those leaves (the
/// touches are printed, not required), and the body must meet no one.
#[test]
fn a_blocked_robot_does_not_turn_into_the_helper_beside_it() {
    let (mut model, head) = shipped();
    let (_, r) = run_bay(3, 95, &mut model, &head);
    println!("parts the helper touched: {}", r.touched_parts);
    assert!(r.people_met.is_empty(), "the body met the helper at {:?}", r.people_met);
    assert!(r.contacts.is_empty(), "the body met something at {:?}", r.contacts);
}
