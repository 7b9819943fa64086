//! What the node does with each message, without DDS: messages in
//! ([`Incoming`]), messages to publish out ([`Outgoing`]). The DDS side
//! (`node.rs`) only moves them; tests drive this directly. Everything a
//! robot does with a frame is plantnav's [`Navigator`]; this file converts
//! messages and turns its events into JSON.
//!
//! Events are `std_msgs/String` carrying one JSON object each, with an
//! `"event"` field:
//! - `{"event": "goal", "x", "y"}` — a goal was accepted;
//! - `{"event": "stuck", "stamp", "reason": "no_path" | "no_progress", "blocking_points": [[x, y], …],
//!   "causes": [{"kind": "artificial", "voxels": 12, "text": "12 voxels called artificial"}, …] (why each
//!   is lethal: `BlockingCause` with its variant as `kind`, and the sentence), "touch_points": [[x, y], …]
//!   (those a touch can free: what to ask a person to touch)}`
//!   — no path to the goal; the cells (map frame, metres) that block it;
//! - `{"event": "unstuck", "stamp", "path_length"}` — a path exists again;
//! - `{"event": "waiting", "stamp", "cells": [[x, y], …], "wait_s"}` — something moved into the
//!   path there (bare floor seen, then lethal): hold still and watch it for up to `wait_s`
//!   (`planner.wait_for_movers_s`) before taking a detour; the next `stuck` or a costmap with
//!   those cells free ends it;
//! - `{"event": "refined", "stamp", "method", "guard", "row", "interaction_pixels", "replayed_frames",
//!   "cells_cleared", "path_open"}` — a touch refined the model (`row` null: the guard rejected it);
//! - `{"event": "contact", "stamp", "at": [x, y, z], "cell_was"}` — the body met something
//!   rigid there (on `topics.contact`); its cell is lethal from now on (`cell_was`: its cost before);
//! - `{"event": "touch_ignored", "stamp", "reason"}` — a hand keypoint taught nothing
//!   (`no_frame`, `no_hand_depth`, `already_plant`);
//! - `{"event": "plan_failed", "stamp", "reason"}` — the planner cannot run (the robot
//!   or the goal off the costmap), once until it runs again;
//! - `{"event": "dropped", "reason"}` — a message was unusable (at most one
//!   a second, with the count since the last).

use std::path::Path;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Point2, Vector3};
use plantnav::camera::PinholeIntrinsics;
use plantnav::head::CosineHead;
use plantnav::navigator::{
    BasePose, BlockingCause, NavEvent, Navigator, NavigatorError, SensorFrame, StuckReason, TouchIgnoredReason,
};
use plantnav::scene_model::SceneModel;
use plantnav_ort::OrtSceneModel;
use ros2_interfaces_jazzy_serde::geometry_msgs::msg::{PointStamped, PoseStamped, Twist};
use ros2_interfaces_jazzy_serde::nav_msgs::msg::{OccupancyGrid, Odometry};
use ros2_interfaces_jazzy_serde::sensor_msgs::msg::{CameraInfo, Image};
use ros2_interfaces_jazzy_serde::std_msgs::msg::String as StringMsg;
use ros2_interfaces_jazzy_serde::tf2_msgs::msg::TFMessage;
use ros2_interfaces_jazzy_serde::visualization_msgs::msg::MarkerArray;
use serde::Serialize;
use serde_json::json;
use tracing::warn;

use crate::config::PoseSource;
use crate::config::{NodeConfig, NodeError};
use crate::convert::{self, InputError};
use crate::sync::{FrameSync, SyncedFrame};
use crate::tf::TfBuffer;

/// A message that arrived.
#[derive(Debug, Clone)]
pub enum Incoming {
    /// On `topics.colour`.
    Colour(Box<Image>),
    /// On `topics.depth`.
    Depth(Box<Image>),
    /// On `topics.camera_info`.
    CameraInfo(Box<CameraInfo>),
    /// On `topics.camera_pose`.
    CameraPose(PoseStamped),
    /// On `topics.odometry`.
    Odometry(Box<Odometry>),
    /// On `topics.hand`.
    Hand(PointStamped),
    /// On `topics.contact`.
    Contact(PointStamped),
    /// On `topics.cmd_vel`.
    CmdVel(Twist),
    /// On `topics.goal`.
    Goal(PoseStamped),
    /// On `topics.tf`.
    Tf(TFMessage),
    /// On `topics.tf_static`.
    TfStatic(TFMessage),
}

/// A message to publish.
#[derive(Debug, Clone)]
pub enum Outgoing {
    /// On `topics.costmap`.
    Costmap(OccupancyGrid),
    /// On `topics.voxels`.
    Voxels(MarkerArray),
    /// On `topics.events`.
    Event(StringMsg),
}

/// Counts of what the node did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct NodeStats {
    /// Frames processed.
    pub frames: u64,
    /// Messages dropped (malformed, out of order, inconsistent).
    pub dropped: u64,
    /// Costmaps published.
    pub costmaps: u64,
    /// Refinements.
    pub refinements: u64,
}

/// The node's state between messages.
pub struct NodeCore {
    config: NodeConfig,
    mount: Option<Isometry3<f64>>,
    tf: Option<TfBuffer>,
    /// Colour stamps (and frame ids) still waiting for their TF pose, oldest first.
    pending_tf: std::collections::VecDeque<(f64, String)>,
    model: Box<dyn SceneModel + Send>,
    navigator: Navigator<'static>,
    sync: FrameSync,
    intrinsics: Option<PinholeIntrinsics>,
    plan_failed: bool,
    stats: NodeStats,
    dropped_since_event: u64,
    last_drop_event: Option<Instant>,
    /// The controller's last command (speed, turn rate) and when it came.
    command: Option<((f64, f64), Instant)>,
}

/// A command older than this is no command: a controller that stopped
/// publishing has stopped the robot (nav2's runs at 20 Hz).
const COMMAND_TIMEOUT: Duration = Duration::from_millis(500);

impl NodeCore {
    /// Loads the ONNX model and head the config names.
    pub fn new(config: NodeConfig) -> Result<Self, NodeError> {
        let model = OrtSceneModel::load(&config.model).map_err(|e| NodeError::Model(e.to_string()))?;
        let head = CosineHead::load(&config.head).map_err(|e| NodeError::Model(e.to_string()))?;
        model.check_head(&head).map_err(|e| NodeError::Model(e.to_string()))?;
        Self::with_model(config, Box::new(model), head)
    }

    /// Over any scene model.
    pub fn with_model(
        config: NodeConfig,
        model: Box<dyn SceneModel + Send>,
        head: CosineHead,
    ) -> Result<Self, NodeError> {
        head.check_dim(model.feature_dim()).map_err(|e| NodeError::Model(e.to_string()))?;
        let mut navigator = Navigator::new(config.navigator)?.with_head(head)?;
        if let Some(path) = &config.known_structure {
            let grid = plantnav::costmap::load_map_server(path)
                .map_err(|e| NodeError::Config { path: path.display().to_string(), message: e.to_string() })?;
            navigator = navigator.with_known_structure(grid)?;
        }
        if let Some(file) = config.voxel_map.as_ref().filter(|f| f.path.exists()) {
            navigator.load_map(&file.path).map_err(|e| NodeError::Config {
                path: file.path.display().to_string(),
                message: format!("voxel map: {e}"),
            })?;
            tracing::info!(path = %file.path.display(), voxels = navigator.voxel_map().len(), "voxel map loaded");
        }
        let t = &config.topics;
        let pose_topic = match config.pose {
            PoseSource::PoseStamped => &t.camera_pose,
            PoseSource::Odometry { .. } => &t.odometry,
            PoseSource::Tf { .. } => &t.tf,
        };
        let sync = FrameSync::new(config.sync, &t.colour, &t.depth, pose_topic);
        let tf = match &config.pose {
            PoseSource::Tf { tolerance_s, .. } => Some(TfBuffer::new(200, *tolerance_s)),
            _ => None,
        };
        Ok(Self {
            tf,
            pending_tf: std::collections::VecDeque::new(),
            mount: config.pose.mount(),
            config,
            model,
            navigator,
            sync,
            intrinsics: None,
            plan_failed: false,
            stats: NodeStats::default(),
            dropped_since_event: 0,
            last_drop_event: None,
            command: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &NodeConfig {
        &self.config
    }

    /// Reports every stage to `sink` (e.g. plantnav-rerun's).
    pub fn set_sink(&mut self, sink: impl plantnav::log_sink::LogSink + 'static) {
        self.navigator.set_sink(sink);
    }

    /// The navigator (costmap, voxel map, head, stuck state).
    pub fn navigator(&self) -> &Navigator<'static> {
        &self.navigator
    }

    /// Saves the voxel map to the configured file (atomically); the file, or
    /// `None` when the config names none.
    pub fn save_map(&self) -> Result<Option<&Path>, NodeError> {
        let Some(file) = &self.config.voxel_map else { return Ok(None) };
        self.navigator.save_map(&file.path).map_err(|e| NodeError::Config {
            path: file.path.display().to_string(),
            message: format!("voxel map: {e}"),
        })?;
        Ok(Some(&file.path))
    }

    /// Time between saves of the voxel map while running (`None`: only at stop, or no file).
    pub fn map_save_interval(&self) -> Option<Duration> {
        self.config.voxel_map.as_ref().filter(|f| f.save_every_s > 0.0).map(|f| Duration::from_secs_f64(f.save_every_s))
    }

    /// Counts so far.
    pub fn stats(&self) -> NodeStats {
        self.stats
    }

    /// Counts messages the DDS side could not even deserialise.
    pub fn count_dropped(&mut self, n: u64) {
        self.stats.dropped += n;
        self.dropped_since_event += n;
    }

    fn drop_input(&mut self, e: &dyn std::fmt::Display, out: &mut Vec<Outgoing>) {
        warn!(reason = %e, "dropped");
        self.count_dropped(1);
        if self.last_drop_event.is_none_or(|t| t.elapsed().as_secs_f64() >= 1.0) {
            out.push(event(json!({ "event": "dropped", "reason": e.to_string(), "count": self.dropped_since_event })));
            self.dropped_since_event = 0;
            self.last_drop_event = Some(Instant::now());
        }
    }

    /// Handles one message; returns what to publish.
    pub fn handle(&mut self, message: Incoming) -> Vec<Outgoing> {
        let mut out = Vec::new();
        let t = self.config.topics.clone();
        let result: Result<(), InputError> = match message {
            Incoming::CameraInfo(m) => convert::intrinsics(&t.camera_info, &m).map(|k| self.intrinsics = Some(k)),
            Incoming::Goal(m) => {
                convert::goal(&t.goal, &m).map(|g| match self.navigator.set_goal(Point2::new(g.0, g.1)) {
                    Ok(()) => out.push(event(json!({ "event": "goal", "x": g.0, "y": g.1 }))),
                    Err(e) => self.drop_input(&e, &mut out),
                })
            }
            Incoming::Colour(m) => convert::stamp_of(&t.colour, &m.header)
                .and_then(|s| Ok((s, convert::rgb_image(&t.colour, &m)?)))
                .and_then(|(s, rgb)| {
                    self.sync.push_colour(s, rgb)?;
                    if self.tf.is_some() {
                        self.pending_tf.push_back((s, m.header.frame_id.clone()));
                    }
                    Ok(())
                }),
            Incoming::Tf(m) => {
                self.insert_tf(&t.tf, &m, false, &mut out);
                Ok(())
            }
            Incoming::TfStatic(m) => {
                self.insert_tf(&t.tf_static, &m, true, &mut out);
                Ok(())
            }
            Incoming::Depth(m) => convert::stamp_of(&t.depth, &m.header)
                .and_then(|s| Ok((s, convert::depth_image(&t.depth, &m)?)))
                .and_then(|(s, d)| self.sync.push_depth(s, d)),
            Incoming::CameraPose(m) => convert::stamp_of(&t.camera_pose, &m.header)
                .and_then(|s| Ok((s, convert::isometry(&t.camera_pose, &m.pose)?)))
                .and_then(|(s, p)| self.sync.push_pose(s, p)),
            Incoming::Odometry(m) => {
                let mount = self.mount.unwrap_or_else(Isometry3::identity);
                convert::stamp_of(&t.odometry, &m.header)
                    .and_then(|s| Ok((s, convert::isometry(&t.odometry, &m.pose.pose)?)))
                    .and_then(|(s, base)| self.sync.push_pose(s, base * mount))
            }
            Incoming::Hand(m) => convert::stamp_of(&t.hand, &m.header)
                .and_then(|s| Ok((s, convert::hand_keypoint(&t.hand, &m)?)))
                .map(|(stamp, hand)| self.touch(&hand, stamp, &mut out)),
            Incoming::CmdVel(m) => convert::command(&t.cmd_vel, &m).map(|c| self.command = Some((c, Instant::now()))),
            Incoming::Contact(m) => convert::stamp_of(&t.contact, &m.header)
                .and_then(|s| Ok((s, convert::contact_point(&t.contact, &m, &self.config.publish.frame_id)?)))
                .map(|(stamp, at)| self.contact(at, stamp, &mut out)),
        };
        if let Err(e) = result {
            self.drop_input(&e, &mut out);
        }
        self.poses_from_tf(&mut out);
        self.frames(&mut out);
        out
    }

    /// Each transform of a TF message; a bad one is dropped, the rest kept.
    fn insert_tf(&mut self, topic: &str, m: &TFMessage, is_static: bool, out: &mut Vec<Outgoing>) {
        let Some(tf) = &mut self.tf else { return };
        let errors: Vec<InputError> =
            m.transforms.iter().filter_map(|t| tf.insert(topic, t, is_static).err()).collect();
        for e in &errors {
            self.drop_input(e, out);
        }
    }

    /// With the TF pose source: looks up the poses of the colour images
    /// still waiting for one, oldest first, stopping at the first that TF
    /// cannot answer yet (its transforms may still be on the way). Beyond
    /// `sync.buffer` waiting images the oldest is dropped with the reason.
    fn poses_from_tf(&mut self, out: &mut Vec<Outgoing>) {
        let (Some(tf), PoseSource::Tf { map_frame, camera_frame, .. }) = (&self.tf, &self.config.pose) else {
            return;
        };
        let mut failed = None;
        while let Some((stamp, frame)) = self.pending_tf.front() {
            let camera = camera_frame.as_deref().unwrap_or(frame);
            match tf.lookup(map_frame, camera, *stamp) {
                Ok(pose) => {
                    let stamp = *stamp;
                    self.pending_tf.pop_front();
                    if let Err(e) = self.sync.push_pose(stamp, pose) {
                        failed = Some(e);
                        break;
                    }
                }
                Err(e) => {
                    if self.pending_tf.len() > self.config.sync.buffer {
                        self.pending_tf.pop_front();
                        failed = Some(InputError::Transform {
                            topic: self.config.topics.tf.clone(),
                            message: e.to_string(),
                        });
                    }
                    break;
                }
            }
        }
        if let Some(e) = failed {
            self.drop_input(&e, out);
        }
    }

    fn frames(&mut self, out: &mut Vec<Outgoing>) {
        while let Some(frame) = self.sync.take() {
            let Some(k) = self.intrinsics else {
                self.drop_input(&"a frame before any camera info", out);
                continue;
            };
            let stamp = frame.stamp;
            match self.process(frame, k) {
                Ok(mut events) => {
                    self.stats.frames += 1;
                    events.extend(self.plan(stamp, out));
                    self.publish(stamp, events, out);
                }
                Err(e) => self.drop_input(&e, out),
            }
        }
    }

    /// One matched frame through the navigator.
    fn process(&mut self, frame: SyncedFrame, k: PinholeIntrinsics) -> Result<Vec<NavEvent>, FrameError> {
        let (c, d, i) =
            ((frame.rgb.width(), frame.rgb.height()), (frame.depth.width(), frame.depth.height()), (k.width, k.height));
        if c != d || c != i {
            return Err(FrameError::Size { colour: c, depth: d, info: i });
        }
        let sink = self.navigator.sink();
        sink.set_time(self.stats.frames, frame.stamp);
        sink.camera(&k, &frame.t_map_camera);
        sink.rgb(frame.rgb.width(), frame.rgb.height(), frame.rgb.pixels());
        sink.depth(&frame.depth);
        self.navigator.set_base_pose(base_pose(&frame.t_map_camera, self.mount.as_ref()), frame.stamp)?;
        let SyncedFrame { rgb, depth, t_map_camera, stamp } = frame;
        // No person detector is subscribed yet: people are whatever the head calls them.
        let sensor = SensorFrame { rgb, depth, intrinsics: k, t_map_camera, stamp, people: None };
        let update = self.navigator.observe_rgbd(self.model.as_mut(), sensor)?;
        if let Some(NavEvent::FrameDropped { reason, .. }) = update.events.first() {
            return Err(FrameError::Dropped(reason.clone()));
        }
        let mut events = update.events;
        // nav2's progress check on the pose of this frame: driving that
        // goes nowhere is stuck (no progress), waiting is not.
        let (v, w) = self.command.filter(|(_, at)| at.elapsed() < COMMAND_TIMEOUT).map_or((0.0, 0.0), |(c, _)| c);
        events.extend(self.navigator.check_progress(v, w)?);
        Ok(events)
    }

    /// Plans when there is a goal; a planner that cannot run is reported
    /// once (not as "stuck": nothing blocks the way, the robot is lost).
    fn plan(&mut self, stamp: f64, out: &mut Vec<Outgoing>) -> Vec<NavEvent> {
        if self.navigator.goal().is_none() {
            return Vec::new();
        }
        match self.navigator.plan() {
            Ok(p) => {
                self.plan_failed = false;
                p.events
            }
            Err(e) => {
                if !self.plan_failed {
                    warn!(reason = %e, "cannot plan");
                    out.push(event(json!({ "event": "plan_failed", "stamp": stamp, "reason": e.to_string() })));
                }
                self.plan_failed = true;
                Vec::new()
            }
        }
    }

    fn touch(&mut self, hand: &plantnav::touch::HandKeypoint, stamp: f64, out: &mut Vec<Outgoing>) {
        match self.navigator.hand(hand, stamp) {
            Ok(Some(e @ NavEvent::Refined(_))) => {
                self.stats.refinements += 1;
                let mut events = vec![e];
                events.extend(self.plan(stamp, out));
                self.publish(stamp, events, out);
            }
            // An attempt that added no row: the robot says again what blocks it.
            Ok(Some(e @ NavEvent::TouchIgnored { reason, .. })) if reason.ended_an_attempt() => {
                let mut events = vec![e];
                events.extend(self.plan(stamp, out));
                self.publish(stamp, events, out);
            }
            Ok(Some(e)) => out.extend(event_message(&e, stamp)),
            Ok(None) => {}
            Err(e) => self.drop_input(&e, out),
        }
    }

    /// A contact is lethal at once: the costmap goes out, and the plan with it.
    fn contact(&mut self, at: nalgebra::Point3<f64>, stamp: f64, out: &mut Vec<Outgoing>) {
        match self.navigator.contact(at, stamp) {
            Ok(e) => {
                let mut events = vec![e];
                events.extend(self.plan(stamp, out));
                self.publish(stamp, events, out);
            }
            Err(e) => self.drop_input(&e, out),
        }
    }

    fn publish(&mut self, stamp: f64, events: Vec<NavEvent>, out: &mut Vec<Outgoing>) {
        let p = &self.config.publish;
        out.push(Outgoing::Costmap(convert::occupancy_grid(self.navigator.costmap(), &p.frame_id, stamp)));
        self.stats.costmaps += 1;
        if p.voxels_every > 0 && (self.stats.costmaps - 1).is_multiple_of(p.voxels_every) {
            let threshold = self.config.navigator.costmap.plant_layer.traversable_threshold;
            out.push(Outgoing::Voxels(convert::voxel_markers(
                self.navigator.voxel_map(),
                &p.frame_id,
                stamp,
                threshold,
            )));
        }
        out.extend(events.iter().filter_map(|e| event_message(e, stamp)));
    }
}

/// Why a matched frame was not used.
#[derive(Debug, thiserror::Error)]
enum FrameError {
    #[error("sizes disagree: colour {colour:?}, depth {depth:?}, camera info {info:?}")]
    Size { colour: (u32, u32), depth: (u32, u32), info: (u32, u32) },
    #[error(transparent)]
    Navigator(#[from] NavigatorError),
    #[error("{0}")]
    Dropped(String),
}

/// The robot's base from the camera pose: through the mount when the
/// config has one (odometry source), else the optical frame's ground
/// position and the direction it looks in.
fn base_pose(t_map_camera: &Isometry3<f64>, mount: Option<&Isometry3<f64>>) -> BasePose {
    let (position, forward) = match mount {
        Some(m) => {
            let base = t_map_camera * m.inverse();
            (base.translation.vector, base.rotation * Vector3::x())
        }
        None => (t_map_camera.translation.vector, t_map_camera.rotation * Vector3::z()),
    };
    BasePose { position: Point2::new(position.x, position.y), yaw: forward.y.atan2(forward.x) }
}

/// One blocking cell's cause: its kind and counts for tools, and the
/// sentence the navigator logs for people (`text`).
fn cause_json(c: &BlockingCause) -> serde_json::Value {
    let mut v = serde_json::to_value(c).unwrap_or_else(|_| json!({}));
    v["text"] = json!(c.to_string());
    v
}

/// The JSON event for a navigator event; frame drops are counted elsewhere.
fn event_message(e: &NavEvent, stamp: f64) -> Option<Outgoing> {
    let value = match e {
        NavEvent::Stuck(r) => json!({
            "event": "stuck", "stamp": r.time,
            "reason": match r.reason { StuckReason::NoPath => "no_path", StuckReason::NoProgress => "no_progress" },
            "blocking_points": r.blocking_points,
            "causes": r.causes.iter().map(cause_json).collect::<Vec<_>>(),
            "touch_points": r.touch_points().collect::<Vec<_>>(),
        }),
        NavEvent::Unstuck { time, path_length } => {
            json!({ "event": "unstuck", "stamp": time, "path_length": path_length })
        }
        NavEvent::Refined(r) => json!({
            "event": "refined", "stamp": stamp, "method": r.report.method.name(),
            "guard": r.report.guard.to_string(), "row": r.report.row,
            "interaction_pixels": r.report.interaction_pixels, "replayed_frames": r.report.replayed_frames,
            "cells_cleared": r.cells_cleared, "path_open": r.path_open,
        }),
        NavEvent::TouchIgnored { reason, .. } => json!({
            "event": "touch_ignored", "stamp": stamp,
            "reason": match reason {
                TouchIgnoredReason::NoHead => "no_head",
                TouchIgnoredReason::NoFrame => "no_frame",
                TouchIgnoredReason::NoHandDepth => "no_hand_depth",
                TouchIgnoredReason::AlreadyPlant => "already_plant",
                TouchIgnoredReason::NotBlocked => "not_blocked",
                TouchIgnoredReason::NothingTouched => "nothing_touched",
                TouchIgnoredReason::KnownStructure => "known_structure",
                TouchIgnoredReason::LooksLikeObject => "looks_like_object",
                TouchIgnoredReason::NoCleanView => "no_clean_view",
            },
        }),
        NavEvent::Contact { stamp, at, cell_was } => {
            json!({ "event": "contact", "stamp": stamp, "at": [at.x, at.y, at.z], "cell_was": cell_was })
        }
        NavEvent::Waiting { time, cells, wait_s } => {
            json!({ "event": "waiting", "stamp": time, "cells": cells, "wait_s": wait_s })
        }
        NavEvent::FrameDropped { .. } => return None,
    };
    Some(event(value))
}

fn event(value: serde_json::Value) -> Outgoing {
    Outgoing::Event(StringMsg { data: value.to_string() })
}
