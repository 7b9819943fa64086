//! The campaign generator: deterministic, valid files the loader takes
//! back unchanged, and expectations from the true geometry.

use plantnav_sim::ObjectSpec;
use plantnav_sim::campaign::{self, goal_reachable};
use plantnav_sim::scenario::Scenario;

#[test]
fn generated_scenarios_are_deterministic_valid_files() {
    let dir = tempfile::tempdir().unwrap();
    let mut turned = std::collections::BTreeSet::new();
    for index in 0..20 {
        let a = campaign::generate(3, index).unwrap();
        let b = campaign::generate(3, index).unwrap();
        assert_eq!(a.spec, b.spec, "scenario {index} is the same every time");
        assert_eq!(a.world, b.world);
        let path = campaign::write(&a, dir.path()).unwrap();
        let loaded = Scenario::load(&path).unwrap();
        assert_eq!(loaded.spec, a.spec, "the file reads back as written");
        assert_eq!(loaded.world, a.world);
        assert!(a.spec.expect.goal_reached != Some(false) && a.spec.expect.max_touches.is_some());
        turned.insert(a.spec.robot.start[2].rem_euclid(360.0).round() as i64);
    }
    assert_ne!(campaign::generate(3, 0).unwrap().world, campaign::generate(4, 0).unwrap().world);
    assert!(turned.len() >= 3, "layouts are turned every way: {turned:?}");
}

#[test]
fn reachability_comes_from_the_true_geometry() {
    // Some generated bays can be crossed through leaves and some cannot;
    // a wall across the cross aisle always closes the way.
    // Where it finds no way the goal is not judged (None), never "must
    // not be reached".
    let reachable: Vec<Option<bool>> =
        (0..20).map(|i| campaign::generate(5, i).unwrap().spec.expect.goal_reached).collect();
    assert!(reachable.iter().filter(|r| **r == Some(true)).count() >= 10, "{reachable:?}");
    assert!(reachable.contains(&None), "{reachable:?}");
    let mut s =
        (0..20).map(|i| campaign::generate(5, i).unwrap()).find(|s| s.spec.expect.goal_reached == Some(true)).unwrap();
    let (start, goal) = ([s.spec.robot.start[0], s.spec.robot.start[1]], s.spec.robot.goal);
    let mid = [(start[0] + goal[0]) / 2.0, (start[1] + goal[1]) / 2.0];
    // A wall 20 m long through the middle, across the way from start to goal.
    let along = [goal[0] - start[0], goal[1] - start[1]];
    let yaw_deg = along[1].atan2(along[0]).to_degrees();
    s.world.objects.push(ObjectSpec::Box { at: mid, size: [0.2, 20.0, 1.0], yaw_deg });
    assert!(!goal_reachable(&s, &s.world.build().unwrap()).unwrap(), "a wall across the way closes it");
}

#[test]
fn reachability_counts_what_the_costmap_band_holds() {
    // A bar across the way above the body (0.5 m) but below the height
    // the costmap keeps clear (1.0 m), like a bystander's torso or a shelf
    // board: the judge fails any plan under it, so the way is closed.
    // Above the band it closes nothing.
    let base =
        (0..20).map(|i| campaign::generate(5, i).unwrap()).find(|s| s.spec.expect.goal_reached == Some(true)).unwrap();
    let band = base.spec.costmap.plant_layer;
    assert!(base.spec.robot.body.body_height < 0.75 && 0.75 < band.robot_height, "{band:?}");
    let (start, goal) = ([base.spec.robot.start[0], base.spec.robot.start[1]], base.spec.robot.goal);
    let mid = [(start[0] + goal[0]) / 2.0, (start[1] + goal[1]) / 2.0];
    let along = [goal[0] - start[0], goal[1] - start[1]];
    let across = [-along[1] / along[0].hypot(along[1]) * 10.0, along[0] / along[0].hypot(along[1]) * 10.0];
    let with_bar = |z: f64| {
        let mut s = base.clone();
        s.world.objects.push(ObjectSpec::Pipe {
            from: [mid[0] - across[0], mid[1] - across[1], z],
            to: [mid[0] + across[0], mid[1] + across[1], z],
            radius: 0.05,
        });
        goal_reachable(&s, &s.world.build().unwrap()).unwrap()
    };
    assert!(!with_bar(0.75), "a bar within the band closes the way");
    assert!(with_bar(band.robot_height + 0.3), "a bar above the band does not");
}

#[test]
fn a_bays_walls_are_surveyed_structure_and_its_boxes_are_not() {
    // A surveyed map shows the building's walls, so the robot knows that
    // the cross aisle is the only way; the boxes inside the bay are not on it.
    let mut boxes = 0;
    for index in 0..12 {
        let s = campaign::generate(1, index).unwrap();
        let walls = s.world.objects.iter().filter(|o| matches!(o, ObjectSpec::Wall { .. })).count();
        assert_eq!(walls, 2, "{:?}", s.world.objects);
        let world = s.world.build().unwrap();
        let c = &s.spec.costmap;
        let g = plantnav::costmap::CostmapGeometry::new(
            c.origin[0],
            c.origin[1],
            c.resolution,
            (c.size[0] / c.resolution).ceil() as u32,
            (c.size[1] / c.resolution).ceil() as u32,
        )
        .unwrap();
        let fixed = world.fixed_structure_map(&g, 0.05, 1.0);
        for o in &s.world.objects {
            let (ObjectSpec::Wall { at, .. } | ObjectSpec::Box { at, .. }) = o else { continue };
            boxes += usize::from(matches!(o, ObjectSpec::Box { .. }));
            let (i, j) = g.world_to_cell(at[0], at[1]).unwrap();
            let surveyed = fixed.data[g.index(i, j)] == 100;
            assert_eq!(surveyed, matches!(o, ObjectSpec::Wall { .. }), "{index}: {o:?}");
        }
    }
    assert!(boxes > 0, "some bays hold a box");
}
