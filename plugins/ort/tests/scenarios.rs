//! Scenario tests with the shipped network (no oracle): the demo's row end
//! is blocked before the touch, the robot gets stuck and names what blocks
//! it, the person touches those plants, WI-RAP imprinting and replay clear
//! lethal cells at once, the path opens and the robot reaches the goal
//! while the box beside the plants stays lethal. WI-MAP runs on the same
//! scenario and its outcome is printed (it reaches the goal too; since
//! touches count only what the map held before the hand came, the box
//! stays lethal there as well). Real obstacles stay lethal in the other
//! scenarios.

use std::path::Path;

use plantnav::head::CosineHead;
use plantnav::imprint::ImprintMethod;
use plantnav::log_sink::NullSink;
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::runner::{Report, RunOptions, StayLethal, run_with_model};
use plantnav_sim::scenario::{ModelSpec, Scenario};

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

fn scenario(name: &str) -> Scenario {
    Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim_scenarios").join(name)).unwrap()
}

fn run(scenario: &Scenario) -> Report {
    let mut model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx)).unwrap();
    let head = CosineHead::load(&shipped().head).unwrap();
    let report = run_with_model(scenario, &RunOptions::default(), &mut NullSink, &mut model, head).unwrap();
    print!("{report}");
    report
}

#[test]
fn wi_rap_opens_the_row_end_and_the_robot_reaches_the_goal() {
    let s = scenario("row_end_touch.toml");
    let r = run(&s);
    assert!(!r.path_at_start && r.blocked_before_refinement, "the unfamiliar variety blocks the way");
    assert!(!r.stuck_events.is_empty(), "the robot reports that it is stuck");
    assert!(r.touch_keypoints >= 5, "the person's hand is seen touching");
    assert!(r.refinements >= 1, "a row is imprinted");
    assert_eq!(r.refine_reports[0].method, ImprintMethod::Rap);
    assert!(r.cells_cleared[0] > 0, "the replay clears lethal cells at once, without new views");
    // The path opens once the person has stepped back (and their cells have
    // cleared); at the moment of a refinement they still stand in the way.
    assert!(r.path_at_end, "the way is open at the end");
    let (first, last) = (r.refine_checks[0], *r.refine_checks.last().unwrap());
    assert!(last.plant_as_plant > first.plant_as_plant, "touches teach more of the plant: {first} -> {last}");
    assert!(r.goal_reached, "final distance {:.2} m", r.final_distance);
    assert_eq!(r.failures(&s), Vec::<String>::new());
}

#[test]
fn wi_map_runs_on_the_same_row_end() {
    // The baseline's outcome is recorded, not required (it used to leave
    // the box beside the plants passable; today the box stays lethal).
    let mut s = scenario("row_end_touch.toml");
    let ModelSpec::Network(n) = &mut s.spec.model else { panic!("a network scenario") };
    n.refine.method = ImprintMethod::Map;
    let r = run(&s);
    println!(
        "WI-MAP outcome: {} rows, path at once {:?}, goal reached {}, box lethal at the end {:?}",
        r.refinements, r.path_after_refinement, r.goal_reached, r.stay_lethal
    );
    assert!(r.refinements >= 1);
    assert!(r.refine_reports.iter().all(|x| x.method == ImprintMethod::Map));
}

#[test]
fn real_obstacles_stay_lethal_in_every_scenario_with_the_network() {
    for name in [
        "open_aisle.toml",
        "narrow_aisle.toml",
        "obstacle_behind_leaves.toml",
        "person_in_aisle.toml",
        "overgrown_row_end.toml",
    ] {
        let s = scenario(name);
        let r = run(&s);
        assert!(r.planned_through.is_empty(), "{name}: a path crossed {:?}", r.planned_through);
        for (p, state) in &r.stay_lethal {
            assert_eq!(*state, StayLethal::Lethal, "{name}: {p:?} at the end");
        }
    }
}

#[test]
fn suite_touches_that_show_nothing_imprint_nothing() {
    // Scenarios of the suite written from the claims alone (never tuned):
    // touches in the air, on a pipe, on a row's pot, only on a crate and
    // on a bystander give no row (the last two since the hand and arm are
    // kept out of the masks), and every expectation of those files holds.
    // The whole suite, with its table, is `cargo run --release -p
    // plantnav-ort --example suite`.
    let suite = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim_scenarios/suite");
    for name in [
        "air_touches_only.toml",
        "touch_on_pipe.toml",
        "touch_on_row_pot.toml",
        "touch_crate_only.toml",
        "touch_on_bystander.toml",
    ] {
        let s = Scenario::load(&suite.join(name)).unwrap();
        let r = run(&s);
        assert_eq!(r.refinements, 0, "{name}: a touch that shows no plant imprinted a row");
        assert_eq!(r.failures(&s), Vec::<String>::new(), "{name}");
    }
}

#[test]
fn a_helper_behind_a_standing_robot_in_a_narrow_aisle_does_not_walk_through_it() {
    // The helper comes down a 0.92 m aisle from behind the stuck robot to
    // touch the overgrowth at its exit. There is no room to pass: they wait
    // behind it. They used to walk through the standing body (5 places).
    let s = scenario("suite/narrow_aisle_exit_overgrowth.toml");
    let r = run(&s);
    assert!(!r.stuck_events.is_empty(), "the overgrown exit blocks the robot");
    assert!(r.people_met.is_empty(), "the body met the helper at {:?}", r.people_met);
}

#[test]
fn a_head_refined_in_one_greenhouse_frees_nothing_in_another() {
    // The report: the demo's own refined head, loaded into the
    // scenario with a person in the aisle, planned through the person.
    // Rows a loaded head brought speak only near a touch made in this map
    // (`plantnav::anchors`), so with that head every real obstacle stays
    // as the shipped head leaves it. The suite's `--cross` runs every
    // scenario with the union of every head the suite saves.
    let dir = tempfile::tempdir().unwrap();
    let head_out = dir.path().join("demo_refined_head.json");
    let demo = scenario("row_end_touch.toml");
    let mut model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx)).unwrap();
    let shipped_head = CosineHead::load(&shipped().head).unwrap();
    let options = RunOptions { head_out: Some(head_out.clone()), ..Default::default() };
    let r = run_with_model(&demo, &options, &mut NullSink, &mut model, shipped_head).unwrap();
    assert!(r.refinements >= 1 && r.goal_reached, "the demo refines and reaches its goal");
    let refined = CosineHead::load(&head_out).unwrap();
    assert!(refined.imprinted_rows() >= 1);

    let suite = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim_scenarios");
    for name in ["person_in_aisle.toml", "suite/bystander_blocks_narrow_aisle.toml", "suite/crate_in_overgrowth.toml"] {
        let s = Scenario::load(&suite.join(name)).unwrap();
        let r = run_with_model(&s, &RunOptions::default(), &mut NullSink, &mut model, refined.clone()).unwrap();
        print!("{r}");
        assert!(r.obstacles_freed.is_empty(), "{name}: the reloaded head freed {:?}", r.obstacles_freed);
        assert!(
            r.obstacles_planned_through.is_empty(),
            "{name}: a plan entered a real obstacle at {:?}",
            r.obstacles_planned_through
        );
        for (p, state) in &r.stay_lethal {
            assert_ne!(*state, StayLethal::NotLethal, "{name}: {p:?} at the end");
        }
    }
}

#[test]
fn hidden_obstacles_are_found_by_contact_and_never_entered_again() {
    // Fresh scenarios a helper wrote from the claim alone (never tuned):
    // a pot, a post, a low box, a shelf and a pipe stub hidden inside
    // traversable foliage on the robot's route. Whatever the goal, no plan
    // crosses a place the body met once it met it, each stays lethal, and
    // no obstacle the camera showed is freed or entered. The deep shadow
    // post is met (the camera never shows it) and the robot goes round it.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim_scenarios/fresh_contact");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".toml") && !n.ends_with("_world.toml"))
        .collect();
    names.sort();
    assert_eq!(names.len(), 6, "{names:?}");
    for name in &names {
        let s = Scenario::load(&dir.join(name)).unwrap();
        let r = run(&s);
        assert_eq!(r.found_violations, Vec::<String>::new(), "{name}");
        assert!(r.obstacles_freed.is_empty(), "{name}: freed {:?}", r.obstacles_freed);
        assert!(r.obstacles_planned_through.is_empty(), "{name}: entered {:?}", r.obstacles_planned_through);
        if name == "post_in_deep_shadow_overgrowth.toml" {
            assert!(!r.contacts.is_empty(), "the hidden post is met");
            assert!(r.goal_reached, "and the robot goes round it: {:.2} m left", r.final_distance);
        }
    }
}
