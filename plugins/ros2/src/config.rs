//! The node's configuration file (TOML) and `ROS_DOMAIN_ID`.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use plantnav_ort::OrtConfig;
use serde::{Deserialize, Serialize};

use crate::sync::SyncConfig;
use plantnav::navigator::NavigatorConfig;

/// Topic names (absolute, or relative to the node's namespace).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Topics {
    /// `sensor_msgs/Image`, rgb8 or bgr8.
    pub colour: String,
    /// `sensor_msgs/Image` registered to the colour image, 16UC1 (mm) or 32FC1 (m).
    pub depth: String,
    /// `sensor_msgs/CameraInfo` of the colour camera.
    pub camera_info: String,
    /// `geometry_msgs/PoseStamped`: the camera's optical frame in the map frame
    /// (when `pose.source = "pose_stamped"`).
    pub camera_pose: String,
    /// `nav_msgs/Odometry` of the base (when `pose.source = "odometry"`).
    pub odometry: String,
    /// `geometry_msgs/PointStamped`: the hand keypoint, x/y its pixel, z the confidence.
    pub hand: String,
    /// `geometry_msgs/PointStamped`: where the robot's body met something
    /// rigid (a bumper, a stalled drive), in `publish.frame_id`.
    pub contact: String,
    /// `geometry_msgs/PoseStamped`: the navigation goal in the map frame.
    pub goal: String,
    /// `geometry_msgs/Twist`: what the controller commands (nav2's
    /// `cmd_vel`), for the no-progress check.
    pub cmd_vel: String,
    /// `nav_msgs/OccupancyGrid` out: the costmap.
    pub costmap: String,
    /// `visualization_msgs/MarkerArray` out: voxels by class.
    pub voxels: String,
    /// `std_msgs/String` out: JSON events (stuck, unstuck, refined, dropped).
    pub events: String,
    /// `tf2_msgs/TFMessage` (when `pose.source = "tf"`).
    pub tf: String,
    /// `tf2_msgs/TFMessage`, transient_local (when `pose.source = "tf"`).
    pub tf_static: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            colour: "/camera/color/image_raw".into(),
            depth: "/camera/aligned_depth_to_color/image_raw".into(),
            camera_info: "/camera/color/camera_info".into(),
            camera_pose: "/plantnav/camera_pose".into(),
            odometry: "/odom".into(),
            hand: "/plantnav/hand".into(),
            contact: "/plantnav/contact".into(),
            goal: "/goal_pose".into(),
            cmd_vel: "/cmd_vel".into(),
            costmap: "/plantnav/costmap".into(),
            voxels: "/plantnav/voxels".into(),
            events: "/plantnav/events".into(),
            tf: "/tf".into(),
            tf_static: "/tf_static".into(),
        }
    }
}

/// Where the camera pose comes from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "snake_case", deny_unknown_fields)]
pub enum PoseSource {
    /// `topics.camera_pose`: the optical frame's pose in the map frame.
    #[default]
    PoseStamped,
    /// `topics.odometry` (the base in the map frame) and the camera's mount
    /// on the base: its body frame (REP 103: x forward, y left, z up)
    /// at `mount_xyz` metres, rotated by `mount_rpy` radians (roll, pitch, yaw).
    Odometry {
        /// Camera position on the base, metres.
        mount_xyz: [f64; 3],
        /// Camera orientation on the base, radians.
        mount_rpy: [f64; 3],
    },
    /// TF (`topics.tf`, `topics.tf_static`): the colour image's
    /// `header.frame_id` (or `camera_frame`), an optical frame, looked up in
    /// `map_frame` at the image's stamp.
    Tf {
        /// The fixed frame the map is built in.
        #[serde(default = "default_map_frame")]
        map_frame: String,
        /// Overrides the colour image's frame id.
        #[serde(default)]
        camera_frame: Option<String>,
        /// How far a dynamic transform may be from the image's stamp, seconds.
        #[serde(default = "default_tf_tolerance")]
        tolerance_s: f64,
    },
}

fn default_map_frame() -> String {
    "map".into()
}
fn default_tf_tolerance() -> f64 {
    0.1
}

/// Farthest a camera may sit from the base, metres: a larger mount is a
/// unit mistake (millimetres for metres), not a robot.
const MAX_MOUNT_M: f64 = 10.0;
/// Longest TF tolerance, seconds.
const MAX_TF_TOLERANCE_S: f64 = 10.0;

impl PoseSource {
    /// Checks the mount and the TF tolerance; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            PoseSource::PoseStamped => Ok(()),
            PoseSource::Odometry { mount_xyz, mount_rpy } => {
                if !mount_xyz.iter().all(|v| v.is_finite() && v.abs() <= MAX_MOUNT_M) {
                    return Err(format!("pose.mount_xyz = {mount_xyz:?} must be finite, within {MAX_MOUNT_M} m"));
                }
                if !mount_rpy.iter().all(|v| v.is_finite() && v.abs() <= 2.0 * std::f64::consts::PI) {
                    return Err(format!("pose.mount_rpy = {mount_rpy:?} must be finite radians within ±2π"));
                }
                Ok(())
            }
            PoseSource::Tf { map_frame, camera_frame, tolerance_s } => {
                if !(tolerance_s.is_finite() && (0.0..=MAX_TF_TOLERANCE_S).contains(tolerance_s)) {
                    return Err(format!("pose.tolerance_s = {tolerance_s} must be in [0, {MAX_TF_TOLERANCE_S}] s"));
                }
                if map_frame.trim().is_empty() {
                    return Err("pose.map_frame must not be empty".into());
                }
                if camera_frame.as_ref().is_some_and(|f| f.trim().is_empty()) {
                    return Err("pose.camera_frame must not be empty when given".into());
                }
                Ok(())
            }
        }
    }

    /// `t_base_optical` for the odometry source.
    pub(crate) fn mount(&self) -> Option<Isometry3<f64>> {
        let PoseSource::Odometry { mount_xyz: t, mount_rpy: r } = self else { return None };
        // Body (x forward, y left, z up) to optical (x right, y down, z forward).
        let body_to_optical =
            UnitQuaternion::from_euler_angles(-std::f64::consts::FRAC_PI_2, 0.0, -std::f64::consts::FRAC_PI_2);
        Some(Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_euler_angles(r[0], r[1], r[2]) * body_to_optical,
        ))
    }
}

/// What gets published how often.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PublishConfig {
    /// `header.frame_id` of the costmap and the markers.
    pub frame_id: String,
    /// Publish the voxel markers every this many frames (0 = never).
    pub voxels_every: u64,
}

impl Default for PublishConfig {
    fn default() -> Self {
        Self { frame_id: "map".into(), voxels_every: 5 }
    }
}

/// The node's configuration file (TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeConfig {
    /// Node name.
    #[serde(default = "default_name")]
    pub name: String,
    /// Node namespace.
    #[serde(default = "default_namespace")]
    pub namespace: String,
    /// The scene model (ONNX file, provider, threads); a relative path is
    /// relative to the config file.
    pub model: OrtConfig,
    /// The cosine head file; relative to the config file.
    pub head: PathBuf,
    /// Topics.
    #[serde(default)]
    pub topics: Topics,
    /// Where the camera pose comes from.
    #[serde(default)]
    pub pose: PoseSource,
    /// Frame matching.
    #[serde(default)]
    pub sync: SyncConfig,
    /// Mapping, costmap, refinement, planning.
    #[serde(default)]
    pub navigator: NavigatorConfig,
    /// A nav2 map_server YAML of the surveyed structure (row pots and stems,
    /// pipes) with the costmap's geometry: a static layer, never blamed for
    /// a blockage. Relative to this file.
    #[serde(default)]
    pub known_structure: Option<PathBuf>,
    /// Record every stage in Rerun: an `.rrd` file (relative to this file)
    /// or a viewer's URL (`rerun+http://127.0.0.1:9876/proxy`).
    #[serde(default)]
    pub rerun: Option<String>,
    /// A voxel map that outlives the node: loaded at start when the file
    /// exists, saved there (atomically) when the node stops and every
    /// `save_every_s` while it runs.
    #[serde(default)]
    pub voxel_map: Option<VoxelMapFile>,
    /// Publications.
    #[serde(default)]
    pub publish: PublishConfig,
}

/// Where the node keeps its voxel map between runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VoxelMapFile {
    /// The saved map (`VoxelMap::save`'s format); relative to the config file.
    pub path: PathBuf,
    /// Also save every this many seconds (0: only when the node stops), so
    /// a crash loses at most this much.
    #[serde(default)]
    pub save_every_s: f64,
}

fn default_name() -> String {
    "plantnav".into()
}
fn default_namespace() -> String {
    "/".into()
}

/// Why the node could not start.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The config file.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// `ROS_DOMAIN_ID` is not a domain id.
    #[error("ROS_DOMAIN_ID={0:?} is not an integer in 0..=232")]
    DomainId(String),
    /// DDS or ros2-client refused.
    #[error("ROS 2: {0}")]
    Ros(String),
    /// The model or head.
    #[error("{0}")]
    Model(String),
    /// The navigator refused its settings.
    #[error(transparent)]
    Navigator(#[from] plantnav::navigator::NavigatorError),
}

pub(crate) fn ros(e: impl std::fmt::Display) -> NodeError {
    NodeError::Ros(e.to_string())
}

impl NodeConfig {
    /// The defaults around a model and its head.
    pub fn new(model: impl Into<PathBuf>, head: impl Into<PathBuf>) -> Self {
        Self {
            name: default_name(),
            namespace: default_namespace(),
            model: OrtConfig::new(model),
            head: head.into(),
            topics: Topics::default(),
            pose: PoseSource::default(),
            sync: SyncConfig::default(),
            navigator: NavigatorConfig::default(),
            known_structure: None,
            rerun: None,
            voxel_map: None,
            publish: PublishConfig::default(),
        }
    }

    /// Reads and checks a config file; relative model paths become
    /// relative to its folder.
    pub fn load(path: &Path) -> Result<Self, NodeError> {
        let bad = |m: String| NodeError::Config { path: path.display().to_string(), message: m };
        let text = plantnav::input_file::read_text(path).map_err(|e| bad(e.to_string()))?;
        let mut c: NodeConfig =
            toml::from_str(&text).map_err(|e| bad(plantnav::input_file::short_message(&e.to_string())))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let map_file = c.voxel_map.as_mut().map(|m| &mut m.path);
        for p in [&mut c.model.model, &mut c.head].into_iter().chain(c.known_structure.as_mut()).chain(map_file) {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        }
        if let Some(r) = c.rerun.as_mut().filter(|r| !r.starts_with("rerun+") && Path::new(r.as_str()).is_relative()) {
            *r = dir.join(r.as_str()).display().to_string();
        }
        c.validate().map_err(bad)?;
        Ok(c)
    }

    /// Checks every value that does not need a file or the network: names
    /// and topics as ROS 2 parses them, the pose source, matching and the
    /// navigator. The error starts with the key.
    pub fn validate(&self) -> Result<(), String> {
        ros2_client::NodeName::new(&self.namespace, &self.name).map_err(|e| {
            format!(
                "name = {:?}, namespace = {:?}: not a ROS 2 node name ({e}); a name is letters, digits and \
                 underscores, not starting with a digit, and a namespace starts with '/'",
                self.name, self.namespace
            )
        })?;
        let t = &self.topics;
        for (key, topic) in [
            ("colour", &t.colour),
            ("depth", &t.depth),
            ("camera_info", &t.camera_info),
            ("camera_pose", &t.camera_pose),
            ("odometry", &t.odometry),
            ("hand", &t.hand),
            ("contact", &t.contact),
            ("goal", &t.goal),
            ("cmd_vel", &t.cmd_vel),
            ("costmap", &t.costmap),
            ("voxels", &t.voxels),
            ("events", &t.events),
            ("tf", &t.tf),
            ("tf_static", &t.tf_static),
        ] {
            ros2_client::Name::parse(topic)
                .map_err(|e| format!("topics.{key} = {topic:?}: not a ROS 2 topic name ({e})"))?;
        }
        if self.publish.frame_id.trim().is_empty() {
            return Err("publish.frame_id must not be empty".into());
        }
        if let Some(m) = &self.voxel_map
            && !(m.save_every_s.is_finite() && m.save_every_s >= 0.0)
        {
            return Err(format!("voxel_map.save_every_s = {}: must be finite and >= 0", m.save_every_s));
        }
        self.pose.validate()?;
        self.sync.validate()?;
        self.model.validate().map_err(|e| format!("model: {e}"))?;
        self.navigator.validate().map_err(|e| format!("navigator.{e}"))
    }
}

/// `ROS_DOMAIN_ID` as ROS 2 reads it (unset or empty = 0).
pub fn domain_id() -> Result<u16, NodeError> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(s) if s.trim().is_empty() => Ok(0),
        Ok(s) => s.trim().parse::<u16>().ok().filter(|d| *d <= 232).ok_or(NodeError::DomainId(s)),
    }
}
