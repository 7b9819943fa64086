//! The ROS 2 side: topics, QoS, the receive loop and the publications.
//!
//! Subscriptions take best-effort QoS (a best-effort reader matches both
//! best-effort and reliable writers, and cameras publish best effort).
//! The costmap is published reliable + transient_local with depth 1, as
//! nav2 expects of a map, so a late subscriber gets the latest one. Every
//! message that cannot be used is logged with its reason and dropped; the
//! node keeps running.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
    qos::{Durability, History, WhenFull},
};
use ros2_interfaces_jazzy_serde::geometry_msgs::msg::{PointStamped, PoseStamped, Twist};
use ros2_interfaces_jazzy_serde::nav_msgs::msg::{OccupancyGrid, Odometry};
use ros2_interfaces_jazzy_serde::sensor_msgs::msg::{CameraInfo, Image};
use ros2_interfaces_jazzy_serde::std_msgs::msg::String as StringMsg;
use ros2_interfaces_jazzy_serde::tf2_msgs::msg::TFMessage;
use ros2_interfaces_jazzy_serde::visualization_msgs::msg::MarkerArray;
use serde::Serialize;
use serde::de::DeserializeOwned;
use tracing::{info, warn};

use crate::config::{NodeConfig, NodeError, PoseSource, domain_id, ros};
use crate::core::{Incoming, NodeCore, NodeStats, Outgoing};

/// What a `/tf_static` reader needs to get the latched transforms.
fn static_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 100 })
}

fn sensor_qos() -> QosProfile {
    QosProfile::subscription_default().reliability_best_effort().history(History::KeepLast { depth: 10 })
}

/// A contact must not be lost: a reliable reader (it matches publishers
/// with ROS 2's default, reliable QoS; a best-effort bumper publisher
/// would not match, and RustDDS logs the incompatibility).
fn contact_qos() -> QosProfile {
    QosProfile::subscription_default().reliability_reliable(WhenFull::DEFAULT).history(History::KeepLast { depth: 50 })
}

fn map_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

fn event_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 50 })
}

fn subscribe<M: 'static + DeserializeOwned>(
    node: &mut Node,
    topic: &str,
    package: &str,
    type_name: &str,
) -> Result<Subscription<M>, NodeError> {
    subscribe_qos(node, topic, package, type_name, sensor_qos())
}

fn subscribe_qos<M: 'static + DeserializeOwned>(
    node: &mut Node,
    topic: &str,
    package: &str,
    type_name: &str,
    qos: QosProfile,
) -> Result<Subscription<M>, NodeError> {
    let name = Name::parse(topic).map_err(|e| ros(format!("topic {topic:?}: {e:?}")))?;
    let t = node.create_topic(&name, MessageTypeName::new(package, type_name), &qos).map_err(ros)?;
    node.create_subscription::<M>(&t, None).map_err(ros)
}

fn advertise<M: Serialize>(
    node: &mut Node,
    topic: &str,
    package: &str,
    type_name: &str,
    qos: QosProfile,
) -> Result<Publisher<M>, NodeError> {
    let name = Name::parse(topic).map_err(|e| ros(format!("topic {topic:?}: {e:?}")))?;
    let t = node.create_topic(&name, MessageTypeName::new(package, type_name), &qos).map_err(ros)?;
    node.create_publisher::<M>(&t, None).map_err(ros)
}

/// Every message waiting on `sub` (a receive error counts as a drop).
fn drain<M: 'static + DeserializeOwned>(sub: &Subscription<M>, topic: &str, dropped: &mut u64) -> Vec<M> {
    let mut out = Vec::new();
    loop {
        match sub.take() {
            Ok(Some((m, _))) => out.push(m),
            Ok(None) => break,
            Err(e) => {
                warn!(topic, error = ?e, "dropped: cannot deserialise");
                *dropped += 1;
            }
        }
        if out.len() >= 256 {
            break;
        }
    }
    out
}

struct Io {
    colour: Subscription<Image>,
    depth: Subscription<Image>,
    info: Subscription<CameraInfo>,
    pose: Option<Subscription<PoseStamped>>,
    odom: Option<Subscription<Odometry>>,
    hand: Subscription<PointStamped>,
    contact: Subscription<PointStamped>,
    goal: Subscription<PoseStamped>,
    cmd_vel: Subscription<Twist>,
    tf: Option<(Subscription<TFMessage>, Subscription<TFMessage>)>,
    costmap: Publisher<OccupancyGrid>,
    voxels: Publisher<MarkerArray>,
    events: Publisher<StringMsg>,
}

/// The running node: the [`NodeCore`] behind the DDS readers and writers.
pub struct PlantnavNode {
    core: NodeCore,
    // Fields drop in order: the readers and writers before their node,
    // the node before its context.
    io: Io,
    _node: Node,
    _context: Context,
    /// The Rerun recording the core's sink writes to, flushed when the node stops.
    recording: Option<plantnav_rerun::rerun::RecordingStream>,
}

impl PlantnavNode {
    /// Loads the model, joins the ROS 2 domain of `ROS_DOMAIN_ID`, creates
    /// the topics.
    pub fn start(config: NodeConfig) -> Result<Self, NodeError> {
        let mut core = NodeCore::new(config)?;
        let recording = match &core.config().rerun {
            Some(target) => {
                let sink = if target.starts_with("rerun+") {
                    plantnav_rerun::RerunSink::connect(target)
                } else {
                    plantnav_rerun::RerunSink::save(Path::new(target))
                }
                .map_err(|e| NodeError::Config { path: target.clone(), message: e.to_string() })?;
                let stream = sink.stream().clone();
                core.set_sink(sink);
                Some(stream)
            }
            None => None,
        };
        let config = core.config();
        let domain = domain_id()?;
        let participant = DomainParticipantBuilder::new(domain).build().map_err(ros)?;
        let context = Context::from_domain_participant(participant).map_err(ros)?;
        let mut node = context
            .new_node(
                NodeName::new(&config.namespace, &config.name).map_err(|e| ros(format!("{e:?}")))?,
                NodeOptions::new().enable_rosout(false),
            )
            .map_err(ros)?;
        let t = &config.topics;
        let odometry = matches!(config.pose, PoseSource::Odometry { .. });
        let tf = matches!(config.pose, PoseSource::Tf { .. });
        let io = Io {
            colour: subscribe(&mut node, &t.colour, "sensor_msgs", "Image")?,
            depth: subscribe(&mut node, &t.depth, "sensor_msgs", "Image")?,
            info: subscribe(&mut node, &t.camera_info, "sensor_msgs", "CameraInfo")?,
            pose: if odometry {
                None
            } else {
                Some(subscribe(&mut node, &t.camera_pose, "geometry_msgs", "PoseStamped")?)
            },
            odom: if odometry { Some(subscribe(&mut node, &t.odometry, "nav_msgs", "Odometry")?) } else { None },
            hand: subscribe(&mut node, &t.hand, "geometry_msgs", "PointStamped")?,
            contact: subscribe_qos(&mut node, &t.contact, "geometry_msgs", "PointStamped", contact_qos())?,
            goal: subscribe(&mut node, &t.goal, "geometry_msgs", "PoseStamped")?,
            cmd_vel: subscribe(&mut node, &t.cmd_vel, "geometry_msgs", "Twist")?,
            tf: if tf {
                Some((
                    subscribe(&mut node, &t.tf, "tf2_msgs", "TFMessage")?,
                    subscribe_qos(&mut node, &t.tf_static, "tf2_msgs", "TFMessage", static_qos())?,
                ))
            } else {
                None
            },
            costmap: advertise(&mut node, &t.costmap, "nav_msgs", "OccupancyGrid", map_qos())?,
            voxels: advertise(&mut node, &t.voxels, "visualization_msgs", "MarkerArray", event_qos())?,
            events: advertise(&mut node, &t.events, "std_msgs", "String", event_qos())?,
        };
        info!(domain, name = %config.name, "plantnav node up");
        Ok(Self { core, io, _node: node, _context: context, recording })
    }

    /// Counts so far.
    pub fn stats(&self) -> NodeStats {
        self.core.stats()
    }

    /// Takes what has arrived, hands it to the core, publishes what it
    /// returns. Returns whether anything arrived.
    pub fn spin_once(&mut self) -> bool {
        let t = self.core.config().topics.clone();
        let mut dropped = 0;
        let mut inbox: Vec<Incoming> = Vec::new();
        inbox.extend(
            drain(&self.io.info, &t.camera_info, &mut dropped).into_iter().map(|m| Incoming::CameraInfo(Box::new(m))),
        );
        inbox.extend(drain(&self.io.goal, &t.goal, &mut dropped).into_iter().map(Incoming::Goal));
        inbox.extend(drain(&self.io.cmd_vel, &t.cmd_vel, &mut dropped).into_iter().map(Incoming::CmdVel));
        if let Some((tf, tf_static)) = &self.io.tf {
            inbox.extend(drain(tf_static, &t.tf_static, &mut dropped).into_iter().map(Incoming::TfStatic));
            inbox.extend(drain(tf, &t.tf, &mut dropped).into_iter().map(Incoming::Tf));
        }
        inbox
            .extend(drain(&self.io.colour, &t.colour, &mut dropped).into_iter().map(|m| Incoming::Colour(Box::new(m))));
        inbox.extend(drain(&self.io.depth, &t.depth, &mut dropped).into_iter().map(|m| Incoming::Depth(Box::new(m))));
        if let Some(sub) = &self.io.pose {
            inbox.extend(drain(sub, &t.camera_pose, &mut dropped).into_iter().map(Incoming::CameraPose));
        }
        if let Some(sub) = &self.io.odom {
            inbox.extend(drain(sub, &t.odometry, &mut dropped).into_iter().map(|m| Incoming::Odometry(Box::new(m))));
        }
        inbox.extend(drain(&self.io.hand, &t.hand, &mut dropped).into_iter().map(Incoming::Hand));
        inbox.extend(drain(&self.io.contact, &t.contact, &mut dropped).into_iter().map(Incoming::Contact));
        self.core.count_dropped(dropped);
        let arrived = !inbox.is_empty();
        for message in inbox {
            for out in self.core.handle(message) {
                let sent = match out {
                    Outgoing::Costmap(m) => self.io.costmap.publish(m).map_err(|e| format!("{e:?}")),
                    Outgoing::Voxels(m) => self.io.voxels.publish(m).map_err(|e| format!("{e:?}")),
                    Outgoing::Event(m) => self.io.events.publish(m).map_err(|e| format!("{e:?}")),
                };
                if let Err(e) = sent {
                    warn!(error = %e, "cannot publish");
                }
            }
        }
        arrived
    }

    /// Saves the voxel map where the config says, logging the outcome (a
    /// failed save keeps the last good file).
    fn save_map(&self) {
        match self.core.save_map() {
            Ok(Some(path)) => info!(path = %path.display(), "voxel map saved"),
            Ok(None) => {}
            Err(e) => warn!(error = %e, "voxel map not saved"),
        }
    }

    /// Spins until `stop` is set, sleeping briefly when nothing arrived; then saves the voxel map.
    pub fn run(&mut self, stop: &Arc<AtomicBool>) -> NodeStats {
        let (mut report, mut saved) = (Instant::now(), Instant::now());
        while !stop.load(Ordering::Relaxed) {
            if !self.spin_once() {
                std::thread::sleep(Duration::from_millis(2));
            }
            if report.elapsed() > Duration::from_secs(10) {
                info!(stats = ?self.stats(), "running");
                report = Instant::now();
            }
            if self.core.map_save_interval().is_some_and(|every| saved.elapsed() >= every) {
                self.save_map();
                saved = Instant::now();
            }
        }
        self.save_map();
        if let Some(r) = &self.recording
            && let Err(e) = r.flush_blocking()
        {
            tracing::warn!(error = %e, "rerun: flush failed");
        }
        self.stats()
    }
}
