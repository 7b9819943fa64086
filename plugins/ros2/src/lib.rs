//! # plantnav-ros2
//!
//! plantnav as a ROS 2 node in pure Rust (`ros2-client` over RustDDS, the
//! message types of `ros2-interfaces-jazzy-serde`), so that nav2 and any
//! ROS 2 system can use it: colour, registered depth, camera info, the
//! camera pose (or odometry and a mount), a hand keypoint, contacts and a
//! goal in; the costmap (`nav_msgs/OccupancyGrid`, reliable +
//! transient_local), voxel markers and JSON events out. The binary is `plantnav_node`.
//!
//! - [`convert`]: messages to plantnav types and back, with errors that
//!   name the field;
//! - [`sync`]: colour, depth and pose matched by stamp;
//! - [`tf`]: a small TF buffer (the TF pose source);
//! - [`core`]: one message in, messages to publish out (tests drive it):
//!   conversion around plantnav's `Navigator`, which does the work;
//! - [`node`]: the DDS readers and writers around it;
//! - [`config`]: the TOML file and `ROS_DOMAIN_ID`;

#![warn(missing_docs)]

pub mod config;
pub mod convert;
pub mod core;
pub mod node;
pub mod sync;
pub mod tf;
