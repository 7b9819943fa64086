//! The fuzz targets: each takes bytes and panics only on a bug.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use arbitrary::Unstructured;
use byteorder::LittleEndian;
use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector3};
use plantnav::camera::{DepthImage, PinholeIntrinsics};
use plantnav::frame::{Frame, NUM_CLASSES, SemanticClass, SemanticImage};
use plantnav::head::CosineHead;
use plantnav::navigator::{BasePose, CostmapConfig, Navigator, NavigatorConfig};
use plantnav::scene_model::{FeatureMap, RgbImage, SceneModel, SceneModelError, SceneOutput};
use plantnav::synthetic::{TOY_DIM, aisle_camera_pose, aisle_scene, toy_features, toy_head};
use plantnav::touch::HandKeypoint;
use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};
use plantnav_ros2::config::NodeConfig;
use plantnav_ros2::core::{Incoming, NodeCore};
use ros2_interfaces_jazzy_serde::geometry_msgs::msg::{Point, PointStamped, PoseStamped};
use ros2_interfaces_jazzy_serde::nav_msgs::msg::Odometry;
use ros2_interfaces_jazzy_serde::sensor_msgs::msg::{CameraInfo, Image};
use ros2_interfaces_jazzy_serde::std_msgs::msg::Header;
use ros2_interfaces_jazzy_serde::tf2_msgs::msg::TFMessage;

use crate::Target;

#[path = "../../plugins/ros2/tests/support/sim_camera.rs"]
mod sim_camera;

/// Every target, in the order the tests run them.
pub fn all() -> Vec<Target> {
    vec![
        Target {
            name: "scenario_toml",
            about: "a scenario file: load, validate, run 2 steps",
            seeds: scenario_seeds,
            run: scenario,
        },
        Target { name: "world_toml", about: "a world file: load, validate, build", seeds: world_seeds, run: world },
        Target { name: "head_json", about: "a cosine head file: load, predict", seeds: head_seeds, run: head },
        Target { name: "map_server", about: "a map_server YAML and its PGM", seeds: map_seeds, run: map_server },
        Target { name: "node_config", about: "the ROS 2 node's TOML", seeds: node_config_seeds, run: node_config },
        Target {
            name: "voxel_map_file",
            about: "a saved voxel map: load, fuse a frame, save, export .bt",
            seeds: voxel_map_file_seeds,
            run: voxel_map_file,
        },
        Target {
            name: "ros2_messages",
            about: "CDR messages on every topic into the node's core",
            seeds: message_seeds,
            run: ros2_messages,
        },
        Target {
            name: "voxel_map",
            about: "VoxelMap::integrate on arbitrary frames",
            seeds: structured_seeds,
            run: voxel_map,
        },
        Target {
            name: "navigator",
            about: "Navigator calls with arbitrary frames, poses, stamps and hands",
            seeds: structured_seeds,
            run: navigator,
        },
        Target {
            name: "onnx_model",
            about: "an ONNX file given to the loader, then one inference",
            seeds: onnx_seeds,
            run: onnx_model,
        },
    ]
}

/// The target called `name`.
pub fn by_name(name: &str) -> Option<Target> {
    all().into_iter().find(|t| t.name == name)
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn read_dir_files(dir: &Path, ext: &str) -> Vec<Vec<u8>> {
    crate::files_in(dir, |p| p.extension().is_some_and(|x| x == ext)).into_iter().map(|(_, b)| b).collect()
}

/// A folder for the files the text targets write, one per thread.
fn scratch() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary folder");
        // The one world every fuzzed scenario refers to, and a map image.
        std::fs::copy(repo().join("maps/greenhouse_rows.toml"), dir.path().join("world.toml")).expect("the world");
        dir
    })
    .path()
}

/// This thread's name for scratch files, so threads never share one.
fn thread_tag() -> String {
    format!("{:?}", std::thread::current().id()).replace(['(', ')', ' '], "")
}

fn scratch_file(name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch().join(format!("{}-{name}", thread_tag()));
    std::fs::write(&path, bytes).expect("the scratch folder takes files");
    path
}

fn scenario_seeds() -> Vec<Vec<u8>> {
    let mut seeds = read_dir_files(&repo().join("sim_scenarios"), "toml");
    seeds.extend(read_dir_files(&repo().join("sim_scenarios/suite"), "toml"));
    // Every seed refers to the scratch folder's world.
    seeds
        .into_iter()
        .map(|s| {
            let text = String::from_utf8_lossy(&s).into_owned();
            text.lines()
                .map(|l| if l.starts_with("world =") { "world = \"world.toml\"".to_string() } else { l.to_string() })
                .collect::<Vec<_>>()
                .join("\n")
                .into_bytes()
        })
        .collect()
}

fn scenario(bytes: &[u8]) {
    use plantnav_sim::runner::{RunOptions, run};
    use plantnav_sim::scenario::{ModelSpec, Scenario};
    let path = scratch_file("scenario.toml", bytes);
    let Ok(s) = Scenario::load(&path) else { return };
    // What loads must be valid throughout, and run.
    Navigator::new(s.navigator_config()).expect("a loaded scenario's navigator settings are valid");
    let small = u64::from(s.spec.camera.width) * u64::from(s.spec.camera.height) <= 320 * 240;
    if small && matches!(s.spec.model, ModelSpec::Oracle(_)) {
        let _ = run(&s, &RunOptions { max_steps: Some(2), ..Default::default() });
    }
}

fn world_seeds() -> Vec<Vec<u8>> {
    let mut seeds = read_dir_files(&repo().join("maps"), "toml");
    seeds.extend(read_dir_files(&repo().join("maps/suite"), "toml"));
    seeds
}

fn world(bytes: &[u8]) {
    let path = scratch_file("world.fuzz.toml", bytes);
    let Ok(spec) = plantnav_sim::WorldSpec::load(&path) else { return };
    if let Ok(w) = spec.build() {
        let _ = w.point_blocked(&nalgebra::Point3::new(1.0, 0.5, 0.3));
    }
}

fn head_seeds() -> Vec<Vec<u8>> {
    let toy = serde_like_head(&toy_head());
    vec![std::fs::read(repo().join("models/plantnav_scene.head.json")).unwrap_or_default(), toy]
}

/// The toy head as its file would hold it.
fn serde_like_head(head: &CosineHead) -> Vec<u8> {
    let path = scratch().join("toy.head.json");
    head.save(&path).expect("the toy head saves");
    std::fs::read(path).unwrap_or_default()
}

fn head(bytes: &[u8]) {
    let path = scratch_file("head.json", bytes);
    let Ok(h) = CosineHead::load(&path) else { return };
    // Features as a model hands them over: any finite values, normalised
    // by the feature map.
    for value in [1.0, 0.0, f32::MAX, -f32::MAX, 1e-38] {
        let mut x = vec![value; h.dim()];
        x[0] = -value;
        let features = FeatureMap::new(1, 1, h.dim(), x).expect("finite features");
        let p = h.predict(features.pixel(0));
        assert!(p.probs.iter().all(|v| v.is_finite()), "{p:?} for {value}");
        let out = SceneOutput::new(features, vec![0.5]).expect("one pixel");
        h.semantic_image(&out).expect("a loaded head labels features of its dimension");
    }
}

const PGM_SPLIT: &[u8] = b"\n--- pgm ---\n";

fn map_seeds() -> Vec<Vec<u8>> {
    let yaml = b"image: map.pgm\nresolution: 0.05\norigin: [-1.0, -1.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\nmode: trinary\n";
    let mut pgm = b"P5\n8 6\n255\n".to_vec();
    pgm.extend((0..48u8).map(|i| if i % 7 == 0 { 0 } else { 254 }));
    let mut raw = yaml.to_vec();
    raw.extend_from_slice(PGM_SPLIT);
    raw.extend_from_slice(&pgm);
    vec![raw]
}

fn map_server(bytes: &[u8]) {
    let (yaml, pgm) = match bytes.windows(PGM_SPLIT.len()).position(|w| w == PGM_SPLIT) {
        Some(k) => (&bytes[..k], &bytes[k + PGM_SPLIT.len()..]),
        None => (bytes, &[][..]),
    };
    // The YAML names its image relative to itself: the image is map.pgm
    // next to it (a thread's own folder, so threads do not share it).
    let dir = scratch().join(thread_tag());
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    std::fs::write(dir.join("map.pgm"), pgm).expect("scratch");
    std::fs::write(dir.join("map.yaml"), yaml).expect("scratch");
    if let Ok(grid) = plantnav::costmap::load_map_server(&dir.join("map.yaml")) {
        assert_eq!(grid.data.len(), grid.geometry.len());
    }
}

fn voxel_map_file_seeds() -> Vec<Vec<u8>> {
    let mut map = VoxelMap::new(VoxelMapConfig::default()).expect("default config");
    let k = PinholeIntrinsics::from_fov(1.2, 32, 24).expect("camera");
    let frame = aisle_scene().render(&k, &aisle_camera_pose(), 4, 0.85, 0.0).expect("frame");
    map.integrate(&frame).expect("fuses");
    let path = scratch().join(format!("seed-{}.pnvm", thread_tag()));
    map.save(&path).expect("saves");
    vec![std::fs::read(path).unwrap_or_default()]
}

fn voxel_map_file(bytes: &[u8]) {
    let path = scratch_file("map.pnvm", bytes);
    let Ok(mut map) = VoxelMap::load(&path) else { return };
    // A loaded map behaves as one built by fusion: it fuses, saves, reloads
    // the same, and exports.
    let k = PinholeIntrinsics::from_fov(1.2, 32, 24).expect("camera");
    let frame = aisle_scene().render(&k, &aisle_camera_pose(), 4, 0.85, 1.0).expect("frame");
    let _ = map.integrate(&frame);
    map.save(&path).expect("a loaded map saves");
    let again = VoxelMap::load(&path).expect("a saved map loads");
    assert_eq!(again.len(), map.len());
    let _ = map.write_octomap_bt(&path.with_extension("bt"));
}

fn node_config_seeds() -> Vec<Vec<u8>> {
    vec![std::fs::read(repo().join("config/plantnav_node.toml")).unwrap_or_default()]
}

fn node_config(bytes: &[u8]) {
    let path = scratch_file("node.toml", bytes);
    if let Ok(c) = NodeConfig::load(&path) {
        c.validate().expect("a loaded config is valid");
        Navigator::new(c.navigator).expect("its navigator settings are valid");
    }
}

/// A stand-in for the network: green pixels come out as plants, grey as
/// objects, the rest as ground, at stride 4 in the toy head's space.
struct ColourModel;

impl SceneModel for ColourModel {
    fn feature_dim(&self) -> usize {
        TOY_DIM
    }

    fn stride(&self) -> u32 {
        4
    }

    fn infer(&mut self, rgb: &RgbImage) -> Result<SceneOutput, SceneModelError> {
        let (w, h) = (rgb.width() / 4, rgb.height() / 4);
        let (mut data, mut trav) = (Vec::new(), Vec::new());
        for row in 0..h {
            for col in 0..w {
                let [r, g, b] = rgb.pixels()[(row * 4 * rgb.width() + col * 4) as usize];
                let class = if g > r.saturating_add(20) && g > b {
                    SemanticClass::Plant
                } else if r.abs_diff(g) < 10 && g.abs_diff(b) < 10 && r > 60 {
                    SemanticClass::ArtificialObject
                } else {
                    SemanticClass::Ground
                };
                data.extend(toy_features(class));
                trav.push(if class == SemanticClass::ArtificialObject { 0.0 } else { 0.8 });
            }
        }
        SceneOutput::new(FeatureMap::new(w, h, TOY_DIM, data)?, trav)
    }
}

/// A message stream: `[topic byte][u16 length][CDR bytes]…`.
fn frame_message(topic: u8, cdr: Vec<u8>) -> Vec<u8> {
    let mut out = vec![topic];
    out.extend((cdr.len().min(usize::from(u16::MAX)) as u16).to_le_bytes());
    out.extend(cdr.into_iter().take(usize::from(u16::MAX)));
    out
}

fn cdr<T: serde::Serialize>(m: &T) -> Vec<u8> {
    cdr_encoding::to_vec::<T, LittleEndian>(m).expect("messages serialise")
}

fn message_seeds() -> Vec<Vec<u8>> {
    let Ok(frames) = sim_camera::crate_frames(3, 10.0, 64, 48) else { return Vec::new() };
    let mut seed = Vec::new();
    let header = Header { stamp: plantnav_ros2::convert::time_of(10.0), frame_id: "map".into() };
    let goal = PoseStamped { header: header.clone(), ..PoseStamped::default() };
    seed.extend(frame_message(6, cdr(&goal)));
    for f in &frames {
        seed.extend(frame_message(2, cdr(&f.info)));
        seed.extend(frame_message(0, cdr(&f.colour)));
        seed.extend(frame_message(1, cdr(&f.depth)));
        seed.extend(frame_message(3, cdr(&f.pose)));
    }
    let hand = PointStamped { header: frames[2].colour.header.clone(), point: Point { x: 32.0, y: 24.0, z: 0.9 } };
    seed.extend(frame_message(5, cdr(&hand)));
    let mut others = Vec::new();
    others.extend(frame_message(4, cdr(&Odometry { header: header.clone(), ..Odometry::default() })));
    others.extend(frame_message(7, cdr(&TFMessage::default())));
    others.extend(frame_message(8, cdr(&TFMessage::default())));
    vec![seed, others]
}

fn decode<T: serde::de::DeserializeOwned>(b: &[u8]) -> Option<T> {
    cdr_encoding::from_bytes::<T, LittleEndian>(b).ok().map(|(m, _)| m)
}

fn ros2_messages(bytes: &[u8]) {
    static HEAD: OnceLock<CosineHead> = OnceLock::new();
    let head = HEAD.get_or_init(toy_head).clone();
    let mut config = NodeConfig::new("unused.onnx", "unused.head.json");
    config.navigator.costmap = CostmapConfig { origin: [-1.0, -3.0], size: [6.0, 6.0], ..CostmapConfig::default() };
    let mut core = NodeCore::with_model(config, Box::new(ColourModel), head).expect("the node starts");
    let mut rest = bytes;
    while rest.len() >= 3 {
        let (topic, len) = (rest[0], usize::from(u16::from_le_bytes([rest[1], rest[2]])));
        let end = (3 + len).min(rest.len());
        let body = &rest[3..end];
        rest = &rest[end..];
        let message = match topic % 9 {
            0 => decode::<Image>(body).map(|m| Incoming::Colour(Box::new(m))),
            1 => decode::<Image>(body).map(|m| Incoming::Depth(Box::new(m))),
            2 => decode::<CameraInfo>(body).map(|m| Incoming::CameraInfo(Box::new(m))),
            3 => decode::<PoseStamped>(body).map(Incoming::CameraPose),
            4 => decode::<Odometry>(body).map(|m| Incoming::Odometry(Box::new(m))),
            5 => decode::<PointStamped>(body).map(Incoming::Hand),
            6 => decode::<PoseStamped>(body).map(Incoming::Goal),
            7 => decode::<TFMessage>(body).map(Incoming::Tf),
            _ => decode::<TFMessage>(body).map(Incoming::TfStatic),
        };
        if let Some(m) = message {
            let _ = core.handle(m);
        }
    }
    let stats = core.stats();
    assert!(stats.costmaps <= stats.frames + stats.refinements + 1, "{stats:?}");
}

/// Seeds for the structured targets: a few byte patterns; the mutations
/// and `Unstructured` do the rest.
fn structured_seeds() -> Vec<Vec<u8>> {
    vec![vec![0; 64], vec![0xff; 64], (0..=255).collect(), (0..=255).rev().cycle().take(1024).collect()]
}

/// A value that breaks numeric code now and then, a sane one otherwise.
fn number(u: &mut Unstructured, sane: f64) -> f64 {
    const SPECIAL: [f64; 9] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -1.0, 1e300, -1e300, 1e-300, 1e6];
    match u.int_in_range(0..=7u8).unwrap_or(0) {
        0 => SPECIAL[u.choose_index(SPECIAL.len()).unwrap_or(0)],
        1 => u.arbitrary::<f64>().unwrap_or(0.0),
        k => sane * (1.0 + f64::from(k) * f64::from(u.int_in_range(-100..=100i16).unwrap_or(0)) / 500.0),
    }
}

fn pose(u: &mut Unstructured) -> Isometry3<f64> {
    let base = aisle_camera_pose();
    if u.ratio(3u8, 4u8).unwrap_or(true) {
        let t = base.translation.vector;
        let offset = Vector3::new(number(u, 0.1), number(u, 0.1), number(u, 0.05));
        let yaw = number(u, 0.1);
        // nalgebra normalises axis-angle input; NaN stays NaN, as a bad message's would.
        Isometry3::from_parts(
            Translation3::from(t + offset),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * base.rotation,
        )
    } else {
        let q = nalgebra::Quaternion::new(number(u, 1.0), number(u, 0.0), number(u, 0.0), number(u, 0.0));
        Isometry3::from_parts(
            Translation3::new(number(u, 1.0), number(u, 1.0), number(u, 0.6)),
            UnitQuaternion::new_unchecked(q),
        )
    }
}

/// A depth image of the aisle seen from `pose`, with some pixels replaced.
fn depth(u: &mut Unstructured, k: &PinholeIntrinsics, pose: &Isometry3<f64>) -> DepthImage {
    let n = k.width as usize * k.height as usize;
    let mut data = match aisle_scene().render(k, pose, 1, 1.0, 0.0) {
        Ok(f) => f.depth.data().to_vec(),
        Err(_) => vec![1.0; n],
    };
    const SPECIAL: [f32; 7] = [f32::NAN, f32::INFINITY, -1.0, 0.0, 1e-9, 1e9, f32::MAX];
    for _ in 0..u.int_in_range(0..=8u8).unwrap_or(0) {
        let i = u.choose_index(n.max(1)).unwrap_or(0);
        if let Some(d) = data.get_mut(i) {
            *d = SPECIAL[u.choose_index(SPECIAL.len()).unwrap_or(0)];
        }
    }
    DepthImage::new(k.width, k.height, data).unwrap_or_else(|_| DepthImage::new(1, 1, vec![1.0]).expect("1x1"))
}

fn intrinsics(u: &mut Unstructured) -> PinholeIntrinsics {
    let w = 4 * u32::from(u.int_in_range(1..=12u8).unwrap_or(8));
    let h = 4 * u32::from(u.int_in_range(1..=9u8).unwrap_or(6));
    let f = f64::from(w) * 0.6;
    let fallback = PinholeIntrinsics::from_fov(1.5, w, h).expect("a plain camera");
    if u.ratio(4u8, 5u8).unwrap_or(true) {
        fallback
    } else {
        PinholeIntrinsics::new(
            number(u, f),
            number(u, f),
            number(u, f64::from(w) / 2.0),
            number(u, f64::from(h) / 2.0),
            w,
            h,
        )
        .unwrap_or(fallback)
    }
}

fn semantics(u: &mut Unstructured, w: u32, h: u32) -> Option<SemanticImage> {
    let n = (w * h) as usize;
    let mut probs = Vec::with_capacity(n);
    let mut trav = Vec::with_capacity(n);
    for _ in 0..n {
        let c = u.choose_index(NUM_CLASSES).unwrap_or(0);
        let mut p = [0.0f32; NUM_CLASSES];
        p[c] = 1.0;
        probs.push(p);
        trav.push(f32::from(u.int_in_range(0..=10u8).unwrap_or(5)) / 10.0);
    }
    SemanticImage::new(w, h, probs, trav).ok()
}

fn voxel_map(bytes: &[u8]) {
    let mut u = Unstructured::new(bytes);
    let config = VoxelMapConfig { voxel_size: [0.05, 0.1, 0.2][u.choose_index(3).unwrap_or(0)], ..Default::default() };
    let Ok(mut map) = VoxelMap::new(config) else { return };
    for step in 0..u.int_in_range(1..=4u8).unwrap_or(1) {
        let k = intrinsics(&mut u);
        let t_map_camera = pose(&mut u);
        let depth = depth(&mut u, &k, &t_map_camera);
        let Some(semantics) = semantics(&mut u, k.width, k.height) else { return };
        let stamp = if u.ratio(1u8, 8u8).unwrap_or(false) { number(&mut u, 1.0) } else { f64::from(step) };
        let people = u
            .ratio(1u8, 4u8)
            .unwrap_or(false)
            .then(|| vec![u.arbitrary::<bool>().unwrap_or(false); depth.data().len()]);
        let frame = Frame { depth, intrinsics: k, t_map_camera, semantics, stamp, people };
        let _ = map.integrate(&frame);
    }
    for (_, v) in map.iter() {
        assert!(v.occupancy().is_finite() && (0.0..=1.0).contains(&v.occupancy()), "{v:?}");
        assert!(v.traversability().is_finite(), "{v:?}");
        assert!(v.class_probs().iter().all(|p| p.is_finite()), "{v:?}");
    }
}

fn navigator(bytes: &[u8]) {
    let mut u = Unstructured::new(bytes);
    let config = NavigatorConfig {
        costmap: CostmapConfig { origin: [-2.0, -3.0], size: [8.0, 6.0], resolution: 0.1, ..CostmapConfig::default() },
        ..NavigatorConfig::default()
    };
    let mut nav = Navigator::new(config).expect("valid settings").with_head(toy_head()).expect("the toy head");
    let cells = nav.costmap().costs().len();
    let mut t = 0.0;
    for _ in 0..u.int_in_range(1..=24u8).unwrap_or(1) {
        t += if u.ratio(1u8, 10u8).unwrap_or(false) { number(&mut u, 0.1) } else { 0.1 };
        match u.int_in_range(0..=7u8).unwrap_or(0) {
            0 => {
                let p = BasePose {
                    position: Point2::new(number(&mut u, 0.3), number(&mut u, 0.1)),
                    yaw: number(&mut u, 0.1),
                };
                let _ = nav.set_base_pose(p, t);
            }
            1 => {
                let _ = nav.set_goal(Point2::new(number(&mut u, 3.0), number(&mut u, 0.2)));
            }
            2 | 3 => {
                let k = intrinsics(&mut u);
                let t_map_camera = pose(&mut u);
                let depth = depth(&mut u, &k, &t_map_camera);
                let scene = aisle_scene();
                let stamp = if u.ratio(1u8, 8u8).unwrap_or(false) { number(&mut u, t) } else { t };
                if let Ok(mut kf) = scene.render_keyframe(&k, &t_map_camera, 4, stamp, toy_features) {
                    kf.depth = depth;
                    let _ = nav.observe_output(kf);
                }
            }
            4 => {
                let hand = HandKeypoint {
                    u: number(&mut u, 16.0),
                    v: number(&mut u, 12.0),
                    confidence: number(&mut u, 0.9) as f32,
                };
                let _ = nav.hand(&hand, if u.ratio(1u8, 2u8).unwrap_or(true) { t } else { number(&mut u, t) });
            }
            5 => {
                let _ = nav.plan();
            }
            6 => {
                let _ = nav.check_progress(number(&mut u, 0.3), number(&mut u, 1.0));
            }
            _ => {
                let _ = if u.ratio(1u8, 2u8).unwrap_or(true) { nav.undo_refinement().map(|_| ()) } else { nav.reset() };
            }
        }
        assert_eq!(nav.costmap().costs().len(), cells, "the costmap keeps its size");
    }
}

fn onnx_seeds() -> Vec<Vec<u8>> {
    read_dir_files(&repo().join("plugins/ort/tests/data"), "onnx")
}

fn onnx_model(bytes: &[u8]) {
    use plantnav_ort::{OrtConfig, OrtSceneModel};
    let path = scratch_file("model.onnx", bytes);
    let mut config = OrtConfig::new(&path);
    config.threads = 1;
    let Ok(mut model) = OrtSceneModel::load(&config) else { return };
    let rgb = RgbImage::new(32, 24, vec![[90, 140, 60]; 32 * 24]).expect("an image");
    if let Ok(out) = model.infer(&rgb) {
        assert!(out.traversability.iter().all(|t| t.is_finite()), "traversability is finite");
    }
}
