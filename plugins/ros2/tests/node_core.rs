//! The node's message handling without DDS: simulator frames in, the
//! costmap out; a goal behind the crate; a flood of malformed messages.

use std::path::{Path, PathBuf};

use plantnav::navigator::{CostmapConfig, NavigatorConfig};
use plantnav_ros2::config::{NodeConfig, PoseSource, Topics};
use plantnav_ros2::core::{Incoming, NodeCore, Outgoing};
#[path = "support/sim_camera.rs"]
mod sim_camera;
use ros2_interfaces_jazzy_serde::geometry_msgs::msg::{PointStamped, PoseStamped, Twist};
use ros2_interfaces_jazzy_serde::nav_msgs::msg::OccupancyGrid;
use sim_camera::{CameraMessages, crate_frames, crate_scene, flowering_frames};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn config() -> NodeConfig {
    NodeConfig {
        navigator: NavigatorConfig {
            costmap: CostmapConfig { origin: [-1.0, -3.0], size: [6.0, 6.0], ..CostmapConfig::default() },
            ..NavigatorConfig::default()
        },
        ..NodeConfig::new(repo().join("models/plantnav_scene.onnx"), repo().join("models/plantnav_scene.head.json"))
    }
}

fn feed(core: &mut NodeCore, f: &CameraMessages) -> Vec<Outgoing> {
    let mut out = core.handle(Incoming::CameraInfo(Box::new(f.info.clone())));
    out.extend(core.handle(Incoming::Colour(Box::new(f.colour.clone()))));
    out.extend(core.handle(Incoming::Depth(Box::new(f.depth.clone()))));
    out.extend(core.handle(Incoming::CameraPose(f.pose.clone())));
    out
}

fn last_costmap(out: &[Outgoing]) -> Option<&OccupancyGrid> {
    out.iter().rev().find_map(|o| if let Outgoing::Costmap(m) = o { Some(m) } else { None })
}

fn at(grid: &OccupancyGrid, p: [f64; 2]) -> i8 {
    let i = ((p[0] - grid.info.origin.position.x) / f64::from(grid.info.resolution)) as u32;
    let j = ((p[1] - grid.info.origin.position.y) / f64::from(grid.info.resolution)) as u32;
    grid.data[(j * grid.info.width + i) as usize]
}

fn events(out: &[Outgoing]) -> Vec<serde_json::Value> {
    out.iter()
        .filter_map(|o| if let Outgoing::Event(e) = o { serde_json::from_str(&e.data).ok() } else { None })
        .collect()
}

fn check_crate(grid: &OccupancyGrid) {
    let (_, expected) = crate_scene();
    for p in expected.lethal {
        assert_eq!(at(grid, p), 100, "the crate's face at {p:?}");
    }
    for p in expected.free {
        assert_eq!(at(grid, p), 0, "open floor at {p:?}");
    }
}

#[test]
fn the_crate_is_lethal_the_floor_free_and_a_goal_inside_it_is_stuck() {
    let mut core = NodeCore::new(config()).unwrap();
    let frames = crate_frames(10, 100.0, 320, 240).unwrap();
    let mut out = Vec::new();
    for f in &frames {
        out.extend(feed(&mut core, f));
    }
    assert_eq!(core.stats().frames, 10);
    assert_eq!(core.stats().dropped, 0);
    let grid = last_costmap(&out).expect("a costmap per frame");
    assert_eq!(grid.header.frame_id, "map");
    assert_eq!((grid.info.width, grid.info.height), (120, 120));
    check_crate(grid);
    // DELETEALL, four class groups and what the body met.
    assert!(out.iter().any(|o| matches!(o, Outgoing::Voxels(m) if m.markers.len() == 6)));

    // A goal on the crate's face: no path, and the event names cells there.
    let (_, expected) = crate_scene();
    let mut goal = PoseStamped::default();
    goal.pose.orientation.w = 1.0;
    (goal.pose.position.x, goal.pose.position.y) = (expected.lethal[0][0], expected.lethal[0][1]);
    let mut out = core.handle(Incoming::Goal(goal));
    let more = crate_frames(11, 100.0, 320, 240).unwrap();
    out.extend(feed(&mut core, &more[10]));
    let ev = events(&out);
    assert!(ev.iter().any(|e| e["event"] == "goal"), "{ev:?}");
    let stuck = ev.iter().find(|e| e["event"] == "stuck").unwrap_or_else(|| panic!("no stuck event: {ev:?}"));
    let points = stuck["blocking_points"].as_array().unwrap();
    assert!(!points.is_empty());
    assert!(points.iter().all(|p| (p[0].as_f64().unwrap() - 2.0).abs() < 0.6), "{points:?}");
    // Each cell says why it is lethal; what a touch can free is among them.
    assert_eq!(stuck["causes"].as_array().unwrap().len(), points.len(), "{stuck}");
    for c in stuck["causes"].as_array().unwrap() {
        assert!(c["kind"].as_str().is_some_and(|k| !k.is_empty()), "{c}");
        assert!(c["text"].as_str().is_some_and(|t| !t.is_empty()), "{c}");
    }
    let touch = stuck["touch_points"].as_array().unwrap();
    assert!(touch.iter().all(|p| points.contains(p)), "{stuck}");
}

/// Malformed copies of a good frame's messages, each dropped exactly once.
fn malformed(f: &CameraMessages, i: usize, stamp: f64) -> Incoming {
    let mut colour = f.colour.clone();
    let mut depth = f.depth.clone();
    let mut pose = f.pose.clone();
    let mut info = f.info.clone();
    let set =
        |h: &mut ros2_interfaces_jazzy_serde::std_msgs::msg::Header| h.stamp = plantnav_ros2::convert::time_of(stamp);
    match i % 12 {
        0 => {
            colour.encoding = "mono8".into();
            Incoming::Colour(Box::new(colour))
        }
        1 => {
            colour.data.truncate(colour.data.len() - 7);
            Incoming::Colour(Box::new(colour))
        }
        2 => {
            colour.width = 0;
            Incoming::Colour(Box::new(colour))
        }
        3 => {
            depth.step = depth.width; // one byte a pixel for 16UC1
            Incoming::Depth(Box::new(depth))
        }
        4 => {
            depth.encoding = "32FC3".into();
            Incoming::Depth(Box::new(depth))
        }
        5 => {
            set(&mut pose.header);
            pose.pose.position.y = f64::NAN;
            Incoming::CameraPose(pose)
        }
        6 => {
            set(&mut pose.header);
            pose.pose.orientation.w = 0.0;
            (pose.pose.orientation.x, pose.pose.orientation.y, pose.pose.orientation.z) = (0.0, 0.0, 0.0);
            Incoming::CameraPose(pose)
        }
        7 => {
            info.k[0] = f64::NAN;
            Incoming::CameraInfo(Box::new(info))
        }
        8 => {
            // Older than everything seen on the colour topic.
            colour.header.stamp = plantnav_ros2::convert::time_of(1.0);
            Incoming::Colour(Box::new(colour))
        }
        9 => {
            let mut h = PointStamped::default();
            h.point.z = 7.0;
            Incoming::Hand(h)
        }
        10 => {
            let mut g = PoseStamped::default();
            g.pose.position.x = f64::INFINITY;
            g.pose.orientation.w = 1.0;
            Incoming::Goal(g)
        }
        _ => {
            colour.header.stamp.nanosec = 1_500_000_000;
            Incoming::Colour(Box::new(colour))
        }
    }
}

#[test]
fn a_flood_of_malformed_messages_is_dropped_and_the_costmap_stays_right() {
    let mut core = NodeCore::new(config()).unwrap();
    let frames = crate_frames(13, 100.0, 320, 240).unwrap();
    // Prime with two good frames so stamps have a history.
    for f in &frames[..2] {
        feed(&mut core, f);
    }
    let mut sent = 0usize;
    let mut bad = 0u64;
    let mut out = Vec::new();
    let mut next_good = 2;
    while sent < 2000 {
        let i = sent;
        // Every 200 messages, a good frame (4 messages) among the bad ones.
        if i % 200 == 199 && next_good < frames.len() - 1 {
            out.extend(feed(&mut core, &frames[next_good]));
            next_good += 1;
            sent += 4;
            continue;
        }
        let stamp = 100.0 + 0.1 * next_good as f64 + 0.001 * (i % 50) as f64;
        out.extend(core.handle(malformed(&frames[next_good.min(frames.len() - 1)], i, stamp)));
        bad += 1;
        sent += 1;
    }
    // A depth image whose size disagrees with the colour image and camera info.
    let mut small = frames[next_good].clone();
    small.depth.width /= 2;
    small.depth.height /= 2;
    small.depth.step /= 2;
    small.depth.data.truncate((small.depth.step * small.depth.height) as usize);
    out.extend(feed(&mut core, &small));
    bad += 1;
    let stats = core.stats();
    assert_eq!(stats.dropped, bad, "{stats:?}");
    assert_eq!(stats.frames, next_good as u64);
    // Drop events are rate-limited, not one per message.
    let drops = events(&out).into_iter().filter(|e| e["event"] == "dropped").count();
    assert!((1..100).contains(&drops), "{drops} drop events");
    // Good frames still work, and the costmap is what it must be.
    let mut out = Vec::new();
    for f in crate_frames(14, 102.0, 320, 240).unwrap() {
        out.extend(feed(&mut core, &f));
    }
    check_crate(last_costmap(&out).unwrap());
    assert_eq!(core.stats().dropped, bad);
}

/// Every key of a TOML table, as dotted paths, sorted.
fn keys(t: &toml::Table, prefix: &str) -> Vec<String> {
    let mut out: Vec<String> = t
        .iter()
        .flat_map(|(k, v)| match v {
            toml::Value::Table(inner) => keys(inner, &format!("{prefix}{k}.")),
            _ => vec![format!("{prefix}{k}")],
        })
        .collect();
    out.sort();
    out
}

#[test]
fn the_shipped_config_file_loads_and_bad_ones_are_named() {
    let c = NodeConfig::load(&repo().join("config/plantnav_node.toml")).unwrap();
    assert!(c.model.model.ends_with("models/plantnav_scene.onnx") && c.model.model.is_file(), "{:?}", c.model.model);
    assert!(c.head.is_file());
    assert_eq!(c.topics, Topics::default());
    assert_eq!(c.navigator, NavigatorConfig::default());
    // The file lists every navigator parameter, each at its default.
    let text = std::fs::read_to_string(repo().join("config/plantnav_node.toml")).unwrap();
    let file: toml::Table = toml::from_str(&text).unwrap();
    let defaults = toml::Table::try_from(NavigatorConfig::default()).unwrap();
    assert_eq!(keys(file["navigator"].as_table().unwrap(), ""), keys(&defaults, ""));
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replace("footprint = [0.5, 0.4]", "footprint = [0.5, -0.4]")).unwrap();
    let e = NodeConfig::load(&bad).unwrap_err().to_string();
    assert!(e.contains("navigator.robot.footprint"), "{e}");
    std::fs::write(&bad, "head = \"h.json\"\n[model]\nmodel = \"m.onnx\"\n[sync]\ntolerance_s = -1.0\n").unwrap();
    let e = NodeConfig::load(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.toml") && e.contains("tolerance_s"), "{e}");
    std::fs::write(&bad, "head = \"h.json\"\n[model]\nmodel = \"m.onnx\"\n[topicz]\n").unwrap();
    let e = NodeConfig::load(&bad).unwrap_err().to_string();
    assert!(e.contains("topicz"), "{e}");
    // Each of these was accepted (and went wrong later) or failed with a
    // message that did not name the key.
    for (from, to, key) in [
        ("name = \"plantnav\"", "name = \"plant-nav\"", "name = \"plant-nav\""),
        ("namespace = \"/\"", "namespace = \"robot\"", "namespace = \"robot\""),
        ("goal = \"/goal_pose\"", "goal = \"/goal pose\"", "topics.goal"),
        ("source = \"pose_stamped\"", "source = \"tf\"\ntolerance_s = nan", "pose.tolerance_s"),
        (
            "source = \"pose_stamped\"",
            "source = \"odometry\"\nmount_xyz = [0.25, 0.0, 600.0]\nmount_rpy = [0.0, 0.3, 0.0]",
            "pose.mount_xyz",
        ),
        ("threads = 2", "threads = 100000", "threads = 100000"),
        ("hand_tolerance_s = 0.05", "hand_tolerance_s = nan", "navigator.hand_tolerance_s"),
    ] {
        assert!(text.contains(from), "{from}");
        std::fs::write(&bad, text.replace(from, to).replace("../models/", &format!("{}/models/", repo().display())))
            .unwrap();
        let e = NodeConfig::load(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains(key), "{to}: {e}");
    }
    // A folder, a device and a deeply nested file get a short, clear answer.
    let e = NodeConfig::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("folder"), "{e}");
    let e = NodeConfig::load(std::path::Path::new("/dev/zero")).unwrap_err().to_string();
    assert!(e.contains("not a regular file"), "{e}");
    std::fs::write(&bad, format!("a = {}", "[".repeat(100_000))).unwrap();
    let e = NodeConfig::load(&bad).unwrap_err().to_string();
    assert!(e.len() < 2000, "{} bytes", e.len());
    let e = NodeCore::new(
        NodeConfig::load(&repo().join("config/plantnav_node.toml"))
            .map(|mut c| {
                c.head = dir.path().join("missing.head.json");
                c
            })
            .unwrap(),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("missing.head.json"), "{e}");
}

#[test]
fn ros_domain_id_is_read_and_checked() {
    // One test touches the variable, so no other test races with it.
    unsafe { std::env::set_var("ROS_DOMAIN_ID", "42") };
    assert_eq!(plantnav_ros2::config::domain_id().unwrap(), 42);
    unsafe { std::env::set_var("ROS_DOMAIN_ID", "300") };
    assert!(plantnav_ros2::config::domain_id().unwrap_err().to_string().contains("300"));
    unsafe { std::env::set_var("ROS_DOMAIN_ID", "") };
    assert_eq!(plantnav_ros2::config::domain_id().unwrap(), 0);
    unsafe { std::env::remove_var("ROS_DOMAIN_ID") };
}

#[test]
fn hand_keypoints_on_five_frames_refine_the_model() {
    let mut core = NodeCore::new(config()).unwrap();
    let frames = flowering_frames(7, 50.0).unwrap();
    // A goal among the flowering plants: the robot is stuck, so touches teach.
    let mut goal = PoseStamped::default();
    goal.pose.orientation.w = 1.0;
    (goal.pose.position.x, goal.pose.position.y) = (1.4, 0.0);
    core.handle(Incoming::Goal(goal));
    let mut refined = Vec::new();
    for (i, (f, (u, v))) in frames.iter().enumerate() {
        feed(&mut core, f);
        if i < 2 {
            continue; // the robot looks before the person touches
        }
        let mut hand = PointStamped { header: f.colour.header.clone(), ..Default::default() };
        (hand.point.x, hand.point.y, hand.point.z) = (*u, *v, 0.9);
        refined.extend(events(&core.handle(Incoming::Hand(hand))).into_iter().filter(|e| e["event"] == "refined"));
    }
    assert_eq!(core.stats().refinements, 1, "{refined:?}");
    assert_eq!(refined.len(), 1);
    assert_eq!(refined[0]["method"], "WI-RAP");
    assert!(refined[0]["interaction_pixels"].as_u64().unwrap() > 0);
    assert_eq!(
        core.navigator().head().expect("the node has a head").imprinted_rows(),
        usize::from(refined[0]["row"].is_number())
    );
    // A hand with no cached frame near its stamp changes nothing and says why.
    let mut late = PointStamped::default();
    late.header.stamp = plantnav_ros2::convert::time_of(500.0);
    late.point.z = 0.9;
    let out = events(&core.handle(Incoming::Hand(late)));
    assert_eq!(out.len(), 1, "{out:?}");
    assert_eq!((out[0]["event"].as_str(), out[0]["reason"].as_str()), (Some("touch_ignored"), Some("no_frame")));
    assert_eq!(core.navigator().head().unwrap().imprinted_rows(), usize::from(refined[0]["row"].is_number()));
    assert_eq!(core.stats().dropped, 0);
}

#[test]
fn the_camera_pose_can_come_from_tf() {
    use ros2_interfaces_jazzy_serde::geometry_msgs::msg::TransformStamped;
    use ros2_interfaces_jazzy_serde::tf2_msgs::msg::TFMessage;
    let mut c = config();
    c.pose = PoseSource::Tf { map_frame: "map".into(), camera_frame: None, tolerance_s: 0.1 };
    let mut core = NodeCore::new(c).unwrap();
    let frames = crate_frames(6, 100.0, 320, 240).unwrap();
    // map → odom (identity, static) → the camera's optical frame (dynamic, from the frames' poses).
    let mut fixed = TransformStamped::default();
    fixed.header.frame_id = "map".into();
    fixed.child_frame_id = "odom".into();
    fixed.transform.rotation.w = 1.0;
    assert!(core.handle(Incoming::TfStatic(TFMessage { transforms: vec![fixed] })).is_empty());
    let mut out = Vec::new();
    for f in &frames {
        // The image comes before its transform, as it often does.
        out.extend(core.handle(Incoming::CameraInfo(Box::new(f.info.clone()))));
        out.extend(core.handle(Incoming::Colour(Box::new(f.colour.clone()))));
        out.extend(core.handle(Incoming::Depth(Box::new(f.depth.clone()))));
        let p = &f.pose.pose;
        let mut t = TransformStamped { header: f.pose.header.clone(), ..Default::default() };
        t.header.frame_id = "odom".into();
        t.child_frame_id = f.colour.header.frame_id.clone();
        (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z) =
            (p.position.x, p.position.y, p.position.z);
        t.transform.rotation.x = p.orientation.x;
        t.transform.rotation.y = p.orientation.y;
        t.transform.rotation.z = p.orientation.z;
        t.transform.rotation.w = p.orientation.w;
        out.extend(core.handle(Incoming::Tf(TFMessage { transforms: vec![t] })));
    }
    assert_eq!(core.stats().frames, 6, "{:?}", core.stats());
    check_crate(last_costmap(&out).unwrap());
    // Images whose frame is not in the tree wait for it, then are dropped, named.
    let mut ev = Vec::new();
    for i in 0..12 {
        let mut lost = frames[5].colour.clone();
        lost.header.frame_id = "somewhere_else".into();
        lost.header.stamp = plantnav_ros2::convert::time_of(101.0 + 0.1 * f64::from(i));
        ev.extend(events(&core.handle(Incoming::Colour(Box::new(lost)))));
    }
    assert_eq!(core.stats().dropped, 12 - 8, "the sync buffer (8) waits, the rest is dropped");
    assert!(ev.iter().any(|e| e["reason"].as_str().is_some_and(|r| r.contains("somewhere_else"))), "{ev:?}");
}

#[test]
fn the_node_records_every_stage_to_rerun() {
    use plantnav_rerun::rerun::log::{Chunk, LogMsg};
    let (rec, storage) = plantnav_rerun::rerun::RecordingStreamBuilder::new("plantnav-node-test").memory().unwrap();
    let stream = rec.clone();
    let mut core = NodeCore::new(config()).unwrap();
    core.set_sink(plantnav_rerun::RerunSink::new(rec));
    let frames = crate_frames(4, 20.0, 160, 120).unwrap();
    for f in &frames {
        feed(&mut core, f);
    }
    stream.flush_blocking().unwrap();
    let mut paths = std::collections::BTreeMap::<String, usize>::new();
    for msg in storage.take() {
        if let LogMsg::ArrowMsg(_, arrow) = msg {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            *paths.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
        }
    }
    for path in ["/world/camera/rgb", "/world/camera/depth", "/world/camera/segmentation", "/costmap", "/world/robot"] {
        let n = paths.get(path).copied().unwrap_or(0);
        assert!(n >= frames.len(), "{path}: {n} rows for {} frames; logged: {paths:?}", frames.len());
    }
}

#[test]
fn the_voxel_map_outlives_the_node() {
    // A node with a map file: saved when asked (as at stop), loaded by the
    // next node before any frame, so the crate is lethal at once; a damaged
    // file stops the start with its name, and a bad interval is named.
    let dir = tempfile::tempdir().unwrap();
    let file = plantnav_ros2::config::VoxelMapFile { path: dir.path().join("bay.pnvm"), save_every_s: 30.0 };
    let with_file = NodeConfig { voxel_map: Some(file.clone()), ..config() };
    let mut core = NodeCore::new(with_file.clone()).unwrap();
    assert_eq!(core.map_save_interval(), Some(std::time::Duration::from_secs(30)));
    for f in &crate_frames(10, 100.0, 320, 240).unwrap() {
        feed(&mut core, f);
    }
    assert_eq!(core.save_map().unwrap(), Some(file.path.as_path()));
    let next = NodeCore::new(with_file.clone()).unwrap();
    assert_eq!(next.navigator().voxel_map().len(), core.navigator().voxel_map().len());
    assert_eq!(next.navigator().costmap().costs(), core.navigator().costmap().costs());
    let grid = next.navigator().costmap().to_occupancy_grid();
    let (_, expected) = crate_scene();
    let g = grid.geometry;
    for p in expected.lethal {
        let (i, j) = g.world_to_cell(p[0], p[1]).unwrap();
        assert_eq!(grid.data[g.index(i, j)], 100, "the crate at {p:?} before any frame");
    }
    std::fs::write(&file.path, b"plantnav voxel map 2\nnot json\n").unwrap();
    let e = NodeCore::new(with_file.clone()).err().unwrap().to_string();
    assert!(e.contains("bay.pnvm") && e.contains("configuration"), "{e}");
    let bad = NodeConfig {
        voxel_map: Some(plantnav_ros2::config::VoxelMapFile { save_every_s: f64::NAN, ..file }),
        ..config()
    };
    assert!(bad.validate().unwrap_err().contains("voxel_map.save_every_s"));
    assert_eq!(NodeCore::new(config()).unwrap().save_map().unwrap(), None, "no file, no save");
}

#[test]
fn a_contact_is_lethal_at_once_and_one_in_another_frame_is_dropped() {
    let mut core = NodeCore::new(config()).unwrap();
    let frames = crate_frames(3, 100.0, 320, 240).unwrap();
    for f in &frames {
        feed(&mut core, f);
    }
    let (_, expected) = crate_scene();
    // Off the cell boundaries: a voxel and a costmap cell share a grid.
    let floor = [expected.free[0][0] + 0.02, expected.free[0][1] + 0.02];
    let mut contact = PointStamped { header: frames[2].colour.header.clone(), ..Default::default() };
    contact.header.frame_id = "map".into();
    (contact.point.x, contact.point.y, contact.point.z) = (floor[0], floor[1], 0.2);
    let out = core.handle(Incoming::Contact(contact.clone()));
    let ev = events(&out);
    let c = ev.iter().find(|e| e["event"] == "contact").unwrap_or_else(|| panic!("no contact event: {ev:?}"));
    assert_eq!(c["at"][0].as_f64(), Some(floor[0]));
    assert_eq!(c["cell_was"].as_u64(), Some(0), "free floor before");
    assert_eq!(at(last_costmap(&out).expect("the costmap goes out at once"), floor), 100);
    // Later frames of open floor there do not clear it.
    for f in &crate_frames(6, 100.0, 320, 240).unwrap()[3..] {
        feed(&mut core, f);
    }
    let out = feed(&mut core, &crate_frames(7, 100.0, 320, 240).unwrap()[6]);
    assert_eq!(at(last_costmap(&out).unwrap(), floor), 100);
    // Not in the map frame: dropped, and the reason names the field.
    contact.header.frame_id = "base_link".into();
    let ev = events(&core.handle(Incoming::Contact(contact)));
    assert!(ev.iter().any(|e| e["event"] == "dropped" && e["reason"].as_str().unwrap().contains("frame_id")), "{ev:?}");
    assert_eq!(core.stats().dropped, 1);
}

#[test]
fn driving_that_goes_nowhere_is_stuck_and_waiting_is_not() {
    // One view again and again for 6 s: the controller commands 0.3 m/s
    // (nav2's cmd_vel) but the camera does not move, so after the 4 s
    // allowance the node says "stuck, no progress"; with no command (a
    // robot waiting at its goal's way) it never does.
    let run = |commanding: bool| {
        let mut core = NodeCore::new(config()).unwrap();
        let (_, expected) = crate_scene();
        let mut goal = PoseStamped::default();
        goal.pose.orientation.w = 1.0;
        (goal.pose.position.x, goal.pose.position.y) = (expected.free[0][0], expected.free[0][1]);
        core.handle(Incoming::Goal(goal));
        let view = crate_frames(1, 100.0, 160, 120).unwrap().remove(0);
        let mut stuck = Vec::new();
        for i in 0..60 {
            let mut f = view.clone();
            let stamp = plantnav_ros2::convert::time_of(100.0 + 0.1 * f64::from(i));
            for h in [&mut f.colour.header, &mut f.depth.header, &mut f.pose.header, &mut f.info.header] {
                h.stamp = stamp.clone();
            }
            if commanding {
                let mut cmd = Twist::default();
                cmd.linear.x = 0.3;
                core.handle(Incoming::CmdVel(cmd));
            }
            stuck.extend(events(&feed(&mut core, &f)).into_iter().filter(|e| e["event"] == "stuck"));
        }
        assert_eq!(core.stats().dropped, 0);
        stuck
    };
    let stuck = run(true);
    assert_eq!(stuck.len(), 1, "{stuck:?}");
    assert_eq!(stuck[0]["reason"], "no_progress");
    let t = stuck[0]["stamp"].as_f64().unwrap();
    assert!((104.0..105.0).contains(&t), "after the 4 s allowance: {t}");
    assert!(run(false).is_empty(), "waiting is not stuck");
    let mut bad = Twist::default();
    bad.angular.z = f64::NAN;
    let mut core = NodeCore::new(config()).unwrap();
    let ev = events(&core.handle(Incoming::CmdVel(bad)));
    assert!(ev.iter().any(|e| e["event"] == "dropped" && e["reason"].as_str().unwrap().contains("cmd_vel")), "{ev:?}");
}
