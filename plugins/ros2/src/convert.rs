//! ROS 2 messages to plantnav types and back. Every check a message can
//! fail is an [`InputError`] that names the topic and the field; nothing
//! here panics on what arrives from the network.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use plantnav::camera::{DepthImage, PinholeIntrinsics, check_pose};
use plantnav::costmap::Costmap2D;
use plantnav::frame::SemanticClass;
use plantnav::scene_model::RgbImage;
use plantnav::touch::HandKeypoint;
use plantnav::voxel_map::VoxelMap;
use ros2_interfaces_jazzy_serde::builtin_interfaces::msg::Time;
use ros2_interfaces_jazzy_serde::geometry_msgs::msg::{Point, PointStamped, Pose, PoseStamped, Twist, Vector3};
use ros2_interfaces_jazzy_serde::nav_msgs::msg::{MapMetaData, OccupancyGrid};
use ros2_interfaces_jazzy_serde::sensor_msgs::msg::{CameraInfo, Image};
use ros2_interfaces_jazzy_serde::std_msgs::msg::{ColorRGBA, Header};
use ros2_interfaces_jazzy_serde::visualization_msgs::msg::{Marker, MarkerArray};

/// A message that cannot be used; the node logs it and drops it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// An image encoding this topic does not take.
    #[error("{topic}: encoding {encoding:?} is not one of {expected}")]
    Encoding {
        /// The topic.
        topic: String,
        /// What arrived.
        encoding: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// `data` does not hold `height · step` bytes, or `step` is too short.
    #[error("{topic}: {width}x{height} {encoding} with step {step} needs {needed} bytes, the message has {len}")]
    Length {
        /// The topic.
        topic: String,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Encoding.
        encoding: String,
        /// Row stride in bytes.
        step: u32,
        /// Bytes needed.
        needed: u64,
        /// Bytes present.
        len: usize,
    },
    /// A size is zero, not a multiple of 8, or differs from another stream's.
    #[error("{topic}: {message}")]
    Size {
        /// The topic.
        topic: String,
        /// What is wrong.
        message: String,
    },
    /// A number is NaN or infinite, or out of its range.
    #[error("{topic}: {field} = {value} is not valid ({why})")]
    Value {
        /// The topic.
        topic: String,
        /// Which field.
        field: &'static str,
        /// Its value, printed.
        value: String,
        /// The rule it breaks.
        why: &'static str,
    },
    /// The camera pose cannot be looked up in TF at an image's stamp.
    #[error("{topic}: {message}")]
    Transform {
        /// The TF topic.
        topic: String,
        /// Why.
        message: String,
    },
    /// The stamp is older than the last one taken from this topic.
    #[error("{topic}: stamp {stamp:.6} s is older than the last one ({last:.6} s)")]
    OutOfOrder {
        /// The topic.
        topic: String,
        /// This message's stamp.
        stamp: f64,
        /// The newest stamp seen before.
        last: f64,
    },
}

fn value(topic: &str, field: &'static str, v: impl std::fmt::Display, why: &'static str) -> InputError {
    InputError::Value { topic: topic.into(), field, value: v.to_string(), why }
}

/// A stamp in seconds.
pub fn seconds(t: &Time) -> f64 {
    f64::from(t.sec) + f64::from(t.nanosec) * 1e-9
}

/// A stamp from seconds (negative or non-finite → 0).
pub fn time_of(seconds: f64) -> Time {
    if !(seconds.is_finite() && seconds >= 0.0) {
        return Time { sec: 0, nanosec: 0 };
    }
    let sec = seconds.floor();
    Time { sec: sec.min(f64::from(i32::MAX)) as i32, nanosec: (((seconds - sec) * 1e9) as u32).min(999_999_999) }
}

/// A header's stamp, checked: non-negative nanoseconds below 10⁹.
pub fn stamp_of(topic: &str, h: &Header) -> Result<f64, InputError> {
    if h.stamp.nanosec >= 1_000_000_000 || h.stamp.sec < 0 {
        return Err(value(
            topic,
            "header.stamp",
            format!("{}.{}", h.stamp.sec, h.stamp.nanosec),
            "sec >= 0, nanosec < 1e9",
        ));
    }
    Ok(seconds(&h.stamp))
}

/// Checks `data.len() == height · step` and `step >= width · bytes_per_pixel`.
fn check_layout(topic: &str, msg: &Image, bytes_per_pixel: u32) -> Result<(), InputError> {
    if msg.width == 0 || msg.height == 0 {
        return Err(InputError::Size { topic: topic.into(), message: format!("{}x{} image", msg.width, msg.height) });
    }
    let needed = u64::from(msg.height) * u64::from(msg.step);
    let row = u64::from(msg.width) * u64::from(bytes_per_pixel);
    if u64::from(msg.step) < row || msg.data.len() as u64 != needed {
        return Err(InputError::Length {
            topic: topic.into(),
            width: msg.width,
            height: msg.height,
            encoding: msg.encoding.clone(),
            step: msg.step,
            needed: needed.max(row * u64::from(msg.height)),
            len: msg.data.len(),
        });
    }
    Ok(())
}

/// A colour image from `rgb8` or `bgr8`.
pub fn rgb_image(topic: &str, msg: &Image) -> Result<RgbImage, InputError> {
    let bgr = match msg.encoding.as_str() {
        "rgb8" => false,
        "bgr8" => true,
        _ => {
            return Err(InputError::Encoding {
                topic: topic.into(),
                encoding: msg.encoding.clone(),
                expected: "rgb8, bgr8",
            });
        }
    };
    check_layout(topic, msg, 3)?;
    let (w, step) = (msg.width as usize, msg.step as usize);
    let mut px = Vec::with_capacity(w * msg.height as usize);
    for row in msg.data.chunks_exact(step) {
        for p in row[..w * 3].chunks_exact(3) {
            px.push(if bgr { [p[2], p[1], p[0]] } else { [p[0], p[1], p[2]] });
        }
    }
    RgbImage::new(msg.width, msg.height, px)
        .map_err(|e| InputError::Size { topic: topic.into(), message: e.to_string() })
}

/// A depth image in metres from `16UC1` (millimetres, 0 = no return) or
/// `32FC1` (metres, NaN or 0 = no return); either byte order.
pub fn depth_image(topic: &str, msg: &Image) -> Result<DepthImage, InputError> {
    let big = msg.is_bigendian != 0;
    let bytes = match msg.encoding.as_str() {
        "16UC1" | "mono16" => 2,
        "32FC1" => 4,
        _ => {
            return Err(InputError::Encoding {
                topic: topic.into(),
                encoding: msg.encoding.clone(),
                expected: "16UC1 (mm), 32FC1 (m)",
            });
        }
    };
    check_layout(topic, msg, bytes)?;
    let (w, step) = (msg.width as usize, msg.step as usize);
    let mut depth = Vec::with_capacity(w * msg.height as usize);
    for row in msg.data.chunks_exact(step) {
        for p in row[..w * bytes as usize].chunks_exact(bytes as usize) {
            let z = if bytes == 2 {
                let mm = if big { u16::from_be_bytes([p[0], p[1]]) } else { u16::from_le_bytes([p[0], p[1]]) };
                f32::from(mm) / 1000.0
            } else {
                let b = [p[0], p[1], p[2], p[3]];
                let m = if big { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) };
                if m.is_finite() && m > 0.0 { m } else { 0.0 }
            };
            depth.push(z);
        }
    }
    DepthImage::new(msg.width, msg.height, depth)
        .map_err(|e| InputError::Size { topic: topic.into(), message: e.to_string() })
}

/// Pinhole intrinsics from `k` (fx, fy, cx, cy) and the image size.
pub fn intrinsics(topic: &str, msg: &CameraInfo) -> Result<PinholeIntrinsics, InputError> {
    let k = msg.k;
    for (field, v) in [("k[0] (fx)", k[0]), ("k[4] (fy)", k[4]), ("k[2] (cx)", k[2]), ("k[5] (cy)", k[5])] {
        if !v.is_finite() {
            return Err(value(topic, field, v, "must be finite"));
        }
    }
    PinholeIntrinsics::new(k[0], k[4], k[2], k[5], msg.width, msg.height)
        .map_err(|e| InputError::Size { topic: topic.into(), message: e.to_string() })
}

/// An isometry from a pose: finite, with a quaternion of length near 1
/// (normalised; a zero quaternion is an error, not identity).
pub fn isometry(topic: &str, p: &Pose) -> Result<Isometry3<f64>, InputError> {
    let q = &p.orientation;
    let t = &p.position;
    for (field, v) in [
        ("position.x", t.x),
        ("position.y", t.y),
        ("position.z", t.z),
        ("orientation.x", q.x),
        ("orientation.y", q.y),
        ("orientation.z", q.z),
        ("orientation.w", q.w),
    ] {
        if !v.is_finite() {
            return Err(value(topic, field, v, "must be finite"));
        }
    }
    let quat = Quaternion::new(q.w, q.x, q.y, q.z);
    let n = quat.norm();
    if !(0.5..=1.5).contains(&n) {
        return Err(value(topic, "orientation", format!("|q| = {n}"), "a rotation quaternion has length 1"));
    }
    let iso = Isometry3::from_parts(Translation3::new(t.x, t.y, t.z), UnitQuaternion::from_quaternion(quat));
    check_pose("pose", &iso).map_err(|e| value(topic, "pose", e, "must be finite"))?;
    Ok(iso)
}

/// A pose message from an isometry.
pub fn pose_of(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.coords;
    let mut p = Pose::default();
    (p.position.x, p.position.y, p.position.z) = (t.x, t.y, t.z);
    (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w) = (q.x, q.y, q.z, q.w);
    p
}

/// The hand keypoint: `point.x`, `point.y` the pixel (column, row) in the
/// colour image, `point.z` the detector's confidence in [0, 1].
pub fn hand_keypoint(topic: &str, msg: &PointStamped) -> Result<HandKeypoint, InputError> {
    let Point { x, y, z } = msg.point;
    if !(x.is_finite() && y.is_finite()) {
        return Err(value(topic, "point.x/y", format!("({x}, {y})"), "the hand's pixel must be finite"));
    }
    if !(z.is_finite() && (0.0..=1.0).contains(&z)) {
        return Err(value(topic, "point.z", z, "the confidence must lie in [0, 1]"));
    }
    Ok(HandKeypoint { u: x, v: y, confidence: z as f32 })
}

/// The commanded forward speed (m/s) and turn rate (rad/s) of a `Twist`.
pub fn command(topic: &str, msg: &Twist) -> Result<(f64, f64), InputError> {
    let (v, w) = (msg.linear.x, msg.angular.z);
    if !(v.is_finite() && w.is_finite()) {
        return Err(value(topic, "linear.x/angular.z", format!("({v}, {w})"), "a command must be finite"));
    }
    Ok((v, w))
}

/// A contact point (`point`, metres) in the map frame `map_frame`.
pub fn contact_point(topic: &str, msg: &PointStamped, map_frame: &str) -> Result<Point3<f64>, InputError> {
    if msg.header.frame_id != map_frame {
        return Err(value(topic, "header.frame_id", &msg.header.frame_id, "a contact must be in the map frame"));
    }
    let Point { x, y, z } = msg.point;
    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
        return Err(value(topic, "point", format!("({x}, {y}, {z})"), "a contact point must be finite"));
    }
    Ok(Point3::new(x, y, z))
}

/// The goal's position in the map frame.
pub fn goal(topic: &str, msg: &PoseStamped) -> Result<(f64, f64), InputError> {
    let iso = isometry(topic, &msg.pose)?;
    Ok((iso.translation.x, iso.translation.y))
}

/// `nav_msgs/OccupancyGrid` of a costmap, through nav2's cost translation
/// (0 free, 1..98 costs, 99 inscribed, 100 lethal, −1 unknown).
pub fn occupancy_grid(costmap: &Costmap2D, frame_id: &str, stamp: f64) -> OccupancyGrid {
    let grid = costmap.to_occupancy_grid();
    let g = grid.geometry;
    let mut origin = Pose::default();
    (origin.position.x, origin.position.y) = (g.origin_x, g.origin_y);
    origin.orientation.w = 1.0;
    OccupancyGrid {
        header: Header { stamp: time_of(stamp), frame_id: frame_id.into() },
        info: MapMetaData {
            map_load_time: time_of(stamp),
            resolution: g.resolution as f32,
            width: g.width,
            height: g.height,
            origin,
        },
        data: grid.data,
    }
}

/// Marker colour per class; traversable plant gets its own.
fn class_colour(class: SemanticClass, traversable: bool) -> ColorRGBA {
    let (r, g, b) = match (class, traversable) {
        (SemanticClass::Plant, true) => (0.45, 0.9, 0.35),
        (SemanticClass::Plant, false) => (0.1, 0.5, 0.1),
        (SemanticClass::ArtificialObject, _) => (0.85, 0.3, 0.2),
        (SemanticClass::Ground, _) => (0.6, 0.55, 0.45),
    };
    ColorRGBA { r, g, b, a: 1.0 }
}

/// Marker colour of what the robot's body met (lethal whatever its class).
const CONTACT_COLOUR: ColorRGBA = ColorRGBA { r: 0.9, g: 0.0, b: 0.9, a: 1.0 };

/// The occupied voxels as one `CUBE_LIST` marker per class (namespace
/// `plantnav/<class>`), and what the body met as `plantnav/contact`, after
/// a `DELETEALL` so that stale cubes vanish.
pub fn voxel_markers(map: &VoxelMap, frame_id: &str, stamp: f64, traversable_threshold: f64) -> MarkerArray {
    let header = Header { stamp: time_of(stamp), frame_id: frame_id.into() };
    let occupied = map.config().sensor.occupied_threshold;
    let s = map.voxel_size();
    // A contact voxel the camera never saw has a uniform class, which reads
    // as (traversable) plant: it gets a group of its own.
    let groups: [(Option<(SemanticClass, bool)>, &str); 5] = [
        (Some((SemanticClass::Plant, true)), "plantnav/plant_traversable"),
        (Some((SemanticClass::Plant, false)), "plantnav/plant"),
        (Some((SemanticClass::ArtificialObject, false)), "plantnav/artificial_object"),
        (Some((SemanticClass::Ground, false)), "plantnav/ground"),
        (None, "plantnav/contact"),
    ];
    let mut markers = vec![Marker { header: header.clone(), action: Marker::DELETEALL, ..Marker::default() }];
    for (id, (group, ns)) in groups.iter().enumerate() {
        let points: Vec<Point> = map
            .iter()
            .filter(|(_, v)| {
                v.occupancy() > occupied
                    && match group {
                        None => v.contact(),
                        Some((class, trav)) => {
                            !v.contact()
                                && v.class() == *class
                                && (*class != SemanticClass::Plant
                                    || (v.traversability() >= traversable_threshold) == *trav)
                        }
                    }
            })
            .map(|(k, _)| {
                let c: Point3<f64> = map.centre_of(k);
                Point { x: c.x, y: c.y, z: c.z }
            })
            .collect();
        markers.push(Marker {
            header: header.clone(),
            ns: (*ns).into(),
            id: id as i32,
            type_: Marker::CUBE_LIST,
            action: Marker::ADD,
            pose: pose_of(&Isometry3::identity()),
            scale: Vector3 { x: s, y: s, z: s },
            color: group.map_or(CONTACT_COLOUR, |(class, trav)| class_colour(class, trav)),
            points,
            ..Marker::default()
        });
    }
    MarkerArray { markers }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> Image {
        Image { height: h, width: w, encoding: encoding.into(), step, data, ..Image::default() }
    }

    #[test]
    fn what_the_body_met_has_its_own_markers_never_the_plants() {
        let mut map = VoxelMap::new(plantnav::voxel_map::VoxelMapConfig::default()).unwrap();
        map.add_contact(&Point3::new(1.02, 0.02, 0.32), 0.0).unwrap();
        let markers = voxel_markers(&map, "map", 0.0, 0.5).markers;
        let count = |ns: &str| markers.iter().filter(|m| m.ns == ns).map(|m| m.points.len()).sum::<usize>();
        assert_eq!(count("plantnav/contact"), 1);
        assert_eq!(count("plantnav/plant_traversable") + count("plantnav/plant"), 0);
        let contact = markers.iter().find(|m| m.ns == "plantnav/contact").unwrap();
        assert_eq!(contact.color, CONTACT_COLOUR);
    }

    #[test]
    fn bgr8_is_swapped_and_padding_skipped() {
        // 2x1, step 8 (2 bytes of padding).
        let msg = image("bgr8", 2, 1, 8, vec![1, 2, 3, 4, 5, 6, 0, 0]);
        let rgb = rgb_image("c", &msg).unwrap();
        assert_eq!(rgb.pixels(), &[[3, 2, 1], [6, 5, 4]]);
    }

    #[test]
    fn depth_in_mm_and_m_both_byte_orders() {
        let mm = image("16UC1", 2, 1, 4, [1500u16.to_le_bytes(), 0u16.to_le_bytes()].concat());
        let d = depth_image("d", &mm).unwrap();
        assert_eq!(d.data(), &[1.5, 0.0]);
        let mut be = image("32FC1", 2, 1, 8, [2.25f32.to_be_bytes(), f32::NAN.to_be_bytes()].concat());
        be.is_bigendian = 1;
        let d = depth_image("d", &be).unwrap();
        assert_eq!(d.data(), &[2.25, 0.0]);
    }

    #[test]
    fn bad_images_name_the_problem() {
        let e = rgb_image("/c", &image("mono8", 2, 1, 2, vec![0; 2])).unwrap_err();
        assert!(matches!(e, InputError::Encoding { .. }) && e.to_string().contains("mono8"), "{e}");
        let e = rgb_image("/c", &image("rgb8", 2, 2, 6, vec![0; 11])).unwrap_err();
        assert!(e.to_string().contains("needs 12 bytes") && e.to_string().contains("has 11"), "{e}");
        let e = rgb_image("/c", &image("rgb8", 2, 1, 5, vec![0; 5])).unwrap_err();
        assert!(matches!(e, InputError::Length { .. }), "step shorter than a row: {e}");
        let e = depth_image("/d", &image("16UC1", 0, 1, 0, vec![])).unwrap_err();
        assert!(matches!(e, InputError::Size { .. }), "{e}");
    }

    #[test]
    fn bad_poses_and_keypoints_are_errors() {
        let mut p = Pose::default();
        p.orientation.w = 1.0;
        assert!(isometry("/p", &p).is_ok());
        p.position.x = f64::NAN;
        let e = isometry("/p", &p).unwrap_err();
        assert!(e.to_string().contains("position.x"), "{e}");
        let mut zero = Pose::default();
        zero.orientation.w = 0.0;
        assert!(isometry("/p", &zero).unwrap_err().to_string().contains("orientation"));
        let mut h = PointStamped::default();
        h.point.z = 1.5;
        assert!(hand_keypoint("/h", &h).unwrap_err().to_string().contains("confidence"));
        h.point.z = 0.8;
        h.point.x = f64::INFINITY;
        assert!(hand_keypoint("/h", &h).is_err());
    }

    #[test]
    fn stamps_round_trip_and_bad_ones_are_rejected() {
        let t = time_of(12.25);
        assert_eq!((t.sec, t.nanosec), (12, 250_000_000));
        assert!((seconds(&t) - 12.25).abs() < 1e-9);
        let h = Header { stamp: Time { sec: 1, nanosec: 2_000_000_000 }, frame_id: String::new() };
        assert!(stamp_of("/c", &h).is_err());
    }
}
