//! nav2 map_server files: the shipped map loads, and export round-trips.

use std::path::Path;

use plantnav::costmap::{
    Costmap2D, CostmapError, CostmapGeometry, FREE_SPACE, INSCRIBED_INFLATED_OBSTACLE, LETHAL_OBSTACLE, LayeredCostmap,
    MapIoError, NO_INFORMATION, StaticLayer, load_map_server, save_map_server,
};

#[test]
fn shipped_greenhouse_map_loads_as_nav2_would() {
    let layer = StaticLayer::from_file(Path::new("maps/greenhouse_20x20.yaml")).unwrap();
    let g = *layer.geometry();
    assert_eq!((g.width, g.height, g.resolution, g.origin_x, g.origin_y), (400, 400, 0.05, -10.0, -10.0));
    let mut cm = LayeredCostmap::new(g);
    cm.add_layer(layer);
    cm.update_without_map();
    assert_eq!(cm.master().cost_at(0.0, 0.0), Some(FREE_SPACE));
    assert_eq!(cm.master().cost_at(-9.95, 0.0), Some(LETHAL_OBSTACLE));
    assert_eq!(cm.master().cost_at(0.0, 9.95), Some(LETHAL_OBSTACLE));
}

#[test]
fn export_round_trips_through_map_server_files() {
    let g = CostmapGeometry::new(-1.25, 3.5, 0.05, 7, 5).unwrap();
    let mut m = Costmap2D::new(g, FREE_SPACE);
    let costs = [FREE_SPACE, 50, 200, INSCRIBED_INFLATED_OBSTACLE, LETHAL_OBSTACLE, NO_INFORMATION];
    for (n, (i, j)) in g.full_bounds().cells().enumerate() {
        m.set_cost(i, j, costs[n % costs.len()]);
    }
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("saved.yaml");
    save_map_server(&m.to_occupancy_grid(), &yaml).unwrap();
    assert!(dir.path().join("saved.pgm").exists());
    let back = load_map_server(&yaml).unwrap();
    assert_eq!(back.geometry, g);
    for (i, j) in g.full_bounds().cells() {
        // Trinary with nav2's thresholds: 50 → 19 % is free, 200 → 77 % occupied.
        let want = match m.cost(i, j) {
            FREE_SPACE | 50 => 0,
            NO_INFORMATION => -1,
            _ => 100,
        };
        assert_eq!(back.data[g.index(i, j)], want, "cell ({i}, {j}) cost {}", m.cost(i, j));
    }
    // And loading it as a static layer restores the nav2 costs.
    let mut cm = LayeredCostmap::new(g);
    cm.add_layer(StaticLayer::new(back));
    cm.update_without_map();
    for (i, j) in g.full_bounds().cells() {
        let want = match m.cost(i, j) {
            FREE_SPACE | 50 => FREE_SPACE,
            NO_INFORMATION => NO_INFORMATION,
            _ => LETHAL_OBSTACLE,
        };
        assert_eq!(cm.master().cost(i, j), want);
    }
    // Nothing but the two files is left behind.
    let mut names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    assert_eq!(names, ["saved.pgm", "saved.yaml"]);
}

#[test]
fn bad_map_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    std::fs::copy("maps/greenhouse_20x20.pgm", dir.path().join("m.pgm")).unwrap();
    let good = "image: m.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n";
    assert!(load_map_server(&write("good.yaml", good)).is_ok());

    let e = load_map_server(&write("unknown.yaml", &format!("{good}colour: red\n"))).unwrap_err();
    assert!(matches!(e, MapIoError::Yaml { .. }) && e.to_string().contains("colour"), "{e}");
    let e = load_map_server(&write("missing.yaml", &good.replace("resolution: 0.05\n", ""))).unwrap_err();
    assert!(e.to_string().contains("resolution"), "{e}");
    let e = load_map_server(&write("res.yaml", &good.replace("0.05", "-0.05"))).unwrap_err();
    assert!(e.to_string().contains("resolution"), "{e}");
    let e = load_map_server(&write("yaw.yaml", &good.replace("0.0, 0.0, 0.0", "0.0, 0.0, 0.5"))).unwrap_err();
    assert!(matches!(e, MapIoError::BadField { field: "origin", .. }), "{e}");
    let e = load_map_server(&write("img.yaml", &good.replace("m.pgm", "nope.pgm"))).unwrap_err();
    assert!(matches!(e, MapIoError::Image { .. }) && e.to_string().contains("nope.pgm"), "{e}");
    let e = StaticLayer::from_file(&dir.path().join("absent.yaml")).err().unwrap();
    assert!(matches!(e, CostmapError::MapIo(MapIoError::Io { .. })), "{e}");
}

#[test]
fn saving_over_an_existing_map_replaces_it_whole() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("m.yaml");
    let a = Costmap2D::new(CostmapGeometry::new(0.0, 0.0, 0.1, 4, 4).unwrap(), LETHAL_OBSTACLE);
    let b = Costmap2D::new(CostmapGeometry::new(0.0, 0.0, 0.1, 8, 2).unwrap(), FREE_SPACE);
    save_map_server(&a.to_occupancy_grid(), &yaml).unwrap();
    save_map_server(&b.to_occupancy_grid(), &yaml).unwrap();
    let back = load_map_server(&yaml).unwrap();
    assert_eq!((back.geometry.width, back.geometry.height), (8, 2));
    assert!(back.data.iter().all(|&v| v == 0));
}
