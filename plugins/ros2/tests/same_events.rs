//! The simulator's runner and the node's DDS-free core are two drivers of
//! one `Navigator`: fed the frames, base poses, goal and hand keypoints of
//! a simulated run of the demo's scenario (its surveyed structure as a
//! map_server file), the node raises the same stuck and refined events as
//! the runner did.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use plantnav::camera::{DepthImage, PinholeIntrinsics};
use plantnav::head::CosineHead;
use plantnav::log_sink::LogSink;
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_ros2::config::{NodeConfig, PoseSource};
use plantnav_ros2::convert::{pose_of, time_of};
use plantnav_ros2::core::{Incoming, NodeCore, Outgoing};
use plantnav_sim::render::CameraRig;
use plantnav_sim::runner::{RunOptions, run_with_model};
use plantnav_sim::scenario::Scenario;
use ros2_interfaces_jazzy_serde::geometry_msgs::msg::{PointStamped, PoseStamped};
use ros2_interfaces_jazzy_serde::nav_msgs::msg::Odometry;
use ros2_interfaces_jazzy_serde::std_msgs::msg::Header;
#[path = "support/sim_camera.rs"]
mod sim_camera;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// One simulated frame as the robot's sensors gave it.
struct Recorded {
    stamp: f64,
    t_map_base: Isometry3<f64>,
    t_map_camera: Isometry3<f64>,
    intrinsics: PinholeIntrinsics,
    rgb: Vec<[u8; 3]>,
    depth: Vec<f32>,
}

/// A sink that keeps what a robot's sensors would have published.
#[derive(Default)]
struct Recorder {
    time: f64,
    base: Option<Isometry3<f64>>,
    camera: Option<(PinholeIntrinsics, Isometry3<f64>)>,
    rgb: Vec<[u8; 3]>,
    frames: Vec<Recorded>,
}

impl LogSink for Recorder {
    fn set_time(&mut self, _frame: u64, seconds: f64) {
        self.time = seconds;
    }
    fn robot(&mut self, t_map_base: &Isometry3<f64>, _footprint: [f64; 2]) {
        self.base = Some(*t_map_base);
    }
    fn camera(&mut self, intrinsics: &PinholeIntrinsics, t_map_camera: &Isometry3<f64>) {
        self.camera = Some((*intrinsics, *t_map_camera));
    }
    fn rgb(&mut self, _width: u32, _height: u32, rgb: &[[u8; 3]]) {
        self.rgb = rgb.to_vec();
    }
    fn depth(&mut self, depth: &DepthImage) {
        let (intrinsics, t_map_camera) = self.camera.expect("camera before depth");
        self.frames.push(Recorded {
            stamp: self.time,
            t_map_base: self.base.expect("base pose before the frame"),
            t_map_camera,
            intrinsics,
            rgb: std::mem::take(&mut self.rgb),
            depth: depth.data().to_vec(),
        });
    }
}

fn header(stamp: f64, frame: &str) -> Header {
    Header { stamp: time_of(stamp), frame_id: frame.into() }
}

/// The frame's messages, depth as 32FC1 metres (exactly what the runner fused).
fn incoming(f: &Recorded) -> Vec<Incoming> {
    let rig = CameraRig { intrinsics: f.intrinsics, t_map_camera: f.t_map_camera };
    let mut m = sim_camera::messages(&f.rgb, &f.depth, &f.intrinsics, &rig, f.stamp);
    m.depth.encoding = "32FC1".into();
    m.depth.step = f.intrinsics.width * 4;
    m.depth.data = f.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
    let mut odom = Odometry { header: header(f.stamp, "map"), ..Odometry::default() };
    odom.pose.pose = pose_of(&f.t_map_base);
    vec![
        Incoming::CameraInfo(Box::new(m.info)),
        Incoming::Colour(Box::new(m.colour)),
        Incoming::Depth(Box::new(m.depth)),
        Incoming::Odometry(Box::new(odom)),
    ]
}

fn events(out: &[Outgoing]) -> Vec<serde_json::Value> {
    out.iter()
        .filter_map(|o| if let Outgoing::Event(e) = o { serde_json::from_str(&e.data).ok() } else { None })
        .collect()
}

#[test]
fn the_node_raises_the_events_the_runner_raised() {
    let scenario = Scenario::load(&repo().join("sim_scenarios/row_end_touch.toml")).unwrap();
    // The runner's surveyed structure, as the node reads it: a map_server file.
    let dir = tempfile::tempdir().unwrap();
    let structure = dir.path().join("structure.yaml");
    let band = scenario.spec.costmap.plant_layer;
    let geometry = scenario.navigator_config().geometry().unwrap();
    let grid = scenario.world.build().unwrap().fixed_structure_map(&geometry, band.ground_clearance, band.robot_height);
    plantnav::costmap::save_map_server(&grid, &structure).unwrap();
    let models = ModelFiles::in_dir(repo().join("models"));
    let mut model = OrtSceneModel::load(&OrtConfig::new(&models.onnx)).unwrap();
    let head = CosineHead::load(&models.head).unwrap();
    let mut recorder = Recorder::default();
    let options = RunOptions::default();
    let report = run_with_model(&scenario, &options, &mut recorder, &mut model, head).unwrap();
    assert!(report.goal_reached && report.refinements > 0, "{report}");

    let body = scenario.spec.robot.body;
    let config = NodeConfig {
        navigator: scenario.navigator_config(),
        pose: PoseSource::Odometry {
            mount_xyz: body.camera_position,
            mount_rpy: [0.0, body.camera_pitch_deg.to_radians(), 0.0],
        },
        known_structure: Some(structure),
        ..NodeConfig::new(&models.onnx, &models.head)
    };
    let mut core = NodeCore::new(config).unwrap();
    let goal = scenario.spec.robot.goal;
    let mut msg = PoseStamped { header: header(0.0, "map"), ..PoseStamped::default() };
    (msg.pose.position.x, msg.pose.position.y) = (goal[0], goal[1]);
    let mut seen = events(&core.handle(Incoming::Goal(msg)));
    let mut touches = report.touches.iter().peekable();
    for f in &recorder.frames {
        for m in incoming(f) {
            seen.extend(events(&core.handle(m)));
        }
        while let Some((stamp, hand)) = touches.next_if(|(t, _)| *t == f.stamp) {
            let mut m = PointStamped { header: header(*stamp, "camera_color_optical_frame"), ..Default::default() };
            (m.point.x, m.point.y, m.point.z) = (hand.u, hand.v, f64::from(hand.confidence));
            seen.extend(events(&core.handle(Incoming::Hand(m))));
        }
    }
    assert_eq!(core.stats().dropped, 0, "{seen:?}");
    let of = |kind: &str| seen.iter().filter(|e| e["event"] == kind).collect::<Vec<_>>();

    let stuck = of("stuck");
    assert_eq!(stuck.len(), report.stuck_events.len(), "node {stuck:?}\nrunner {report}");
    for (node, runner) in stuck.iter().zip(&report.stuck_events) {
        assert!((node["stamp"].as_f64().unwrap() - runner.time).abs() < 1e-9, "{node} vs {runner:?}");
        let points: Vec<[f64; 2]> = serde_json::from_value(node["blocking_points"].clone()).unwrap();
        // The same cells; centres agree to rounding (the map file's origin is decimal).
        assert_eq!(points.len(), runner.blocking_points.len());
        for (a, b) in points.iter().zip(&runner.blocking_points) {
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9, "{a:?} vs {b:?}");
        }
        // The same reason for each, and the same cells to touch.
        let causes = node["causes"].as_array().unwrap();
        assert_eq!(causes.len(), runner.causes.len());
        for (n, r) in causes.iter().zip(&runner.causes) {
            // Kind and counts as the library serialises them, and its sentence
            // (floats are not compared through a JSON round trip).
            let expected = serde_json::to_value(r).unwrap();
            assert_eq!((&n["kind"], &n["voxels"]), (&expected["kind"], &expected["voxels"]));
            assert_eq!(n["text"], r.to_string());
        }
        let touch: Vec<[f64; 2]> = serde_json::from_value(node["touch_points"].clone()).unwrap();
        let expected: Vec<[f64; 2]> = runner.touch_points().collect();
        assert_eq!(touch.len(), expected.len());
        for (a, b) in touch.iter().zip(&expected) {
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9, "{a:?} vs {b:?}");
        }
    }
    let refined = of("refined");
    assert_eq!(refined.len(), report.refine_reports.len(), "node {refined:?}\nrunner {report}");
    for (node, runner) in refined.iter().zip(&report.refine_reports) {
        assert_eq!(node["row"].as_u64().map(|r| r as usize), runner.row);
        assert_eq!(node["guard"].as_str().unwrap(), runner.guard.to_string());
        assert_eq!(node["interaction_pixels"].as_u64().unwrap() as usize, runner.interaction_pixels);
    }
}
