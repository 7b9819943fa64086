//! Scenario tests with the shipped network (no oracle): the demo's row end
//! is blocked before the touch, the robot gets stuck, the person touches,
//! WI-RAP imprinting opens the path at once and the robot reaches the goal;
//! WI-MAP runs on the same scenario and its outcome is printed; real
//! obstacles stay lethal in every scenario.

use std::path::Path;

use plantnav::head::CosineHead;
use plantnav::imprint::ImprintMethod;
use plantnav::log_sink::NullSink;
use plantnav::sim::runner::{Report, RunOptions, run_with_model};
use plantnav::sim::scenario::{ModelSpec, Scenario};
use plantnav_ort::{OrtConfig, OrtSceneModel, shipped};

fn scenario(name: &str) -> Scenario {
    Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim_scenarios").join(name)).unwrap()
}

fn run(scenario: &Scenario) -> Report {
    let mut model = OrtSceneModel::load(&OrtConfig::new(shipped::MODEL)).unwrap();
    let head = CosineHead::load(Path::new(shipped::HEAD)).unwrap();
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
    assert_eq!(r.path_after_refinement.first(), Some(&true), "the path opens at once, without new views");
    assert!(r.goal_reached, "final distance {:.2} m", r.final_distance);
    assert_eq!(r.failures(&s), Vec::<String>::new());
}

#[test]
fn wi_map_on_the_same_row_end_keeps_real_obstacles_lethal() {
    let mut s = scenario("row_end_touch.toml");
    let ModelSpec::Network(n) = &mut s.spec.model else { panic!("a network scenario") };
    n.refine.method = ImprintMethod::Map;
    let r = run(&s);
    println!(
        "WI-MAP outcome: {} rows, path at once {:?}, goal reached {}",
        r.refinements, r.path_after_refinement, r.goal_reached
    );
    assert!(r.planned_through.is_empty(), "a path crossed a real obstacle: {:?}", r.planned_through);
    assert!(r.stay_lethal.iter().all(|(_, ok)| *ok), "{:?}", r.stay_lethal);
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
        for (p, ok) in &r.stay_lethal {
            assert!(ok, "{name}: {p:?} is not lethal at the end");
        }
    }
}
