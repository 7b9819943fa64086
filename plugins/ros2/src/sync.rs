//! Matching colour, depth and pose by stamp. Each stream keeps its last few
//! messages; a frame is the newest colour image with a depth image and a
//! pose within `tolerance_s` of it. Everything at or before an emitted
//! frame is dropped, and a message older than the newest one of its
//! stream (or than the last emitted frame) is rejected as out of order.

use std::collections::VecDeque;

use nalgebra::Isometry3;
use plantnav::camera::DepthImage;
use plantnav::scene_model::RgbImage;
use serde::{Deserialize, Serialize};

use crate::convert::InputError;

/// How frames are matched.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyncConfig {
    /// Largest stamp difference between colour, depth and pose, seconds.
    pub tolerance_s: f64,
    /// Messages kept per stream while waiting for partners.
    pub buffer: usize,
}

impl Default for SyncConfig {
    fn default() -> Self {
        Self { tolerance_s: 0.02, buffer: 8 }
    }
}

impl SyncConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        // Stamps a second apart are not one frame; a longer buffer only
        // holds memory.
        if !(self.tolerance_s.is_finite() && (0.0..=1.0).contains(&self.tolerance_s)) {
            return Err(format!("sync.tolerance_s = {} must be in [0, 1] s", self.tolerance_s));
        }
        if !(1..=1000).contains(&self.buffer) {
            return Err(format!("sync.buffer = {} must be in 1..=1000", self.buffer));
        }
        Ok(())
    }
}

/// One stream's recent messages, oldest first.
#[derive(Debug)]
struct Stream<T> {
    topic: String,
    items: VecDeque<(f64, T)>,
    newest: Option<f64>,
}

impl<T> Stream<T> {
    fn new(topic: &str) -> Self {
        Self { topic: topic.into(), items: VecDeque::new(), newest: None }
    }

    fn push(&mut self, stamp: f64, value: T, floor: Option<f64>, capacity: usize) -> Result<(), InputError> {
        let last = self.newest.into_iter().chain(floor).fold(f64::NEG_INFINITY, f64::max);
        if stamp < last || floor.is_some_and(|f| stamp <= f) {
            return Err(InputError::OutOfOrder { topic: self.topic.clone(), stamp, last });
        }
        self.newest = Some(stamp);
        self.items.push_back((stamp, value));
        while self.items.len() > capacity {
            self.items.pop_front();
        }
        Ok(())
    }

    /// Index of the item nearest `stamp` within `tol`.
    fn nearest(&self, stamp: f64, tol: f64) -> Option<usize> {
        self.items
            .iter()
            .enumerate()
            .filter(|(_, (s, _))| (s - stamp).abs() <= tol)
            .min_by(|a, b| (a.1.0 - stamp).abs().total_cmp(&(b.1.0 - stamp).abs()))
            .map(|(i, _)| i)
    }

    fn drop_through(&mut self, stamp: f64) {
        self.items.retain(|(s, _)| *s > stamp);
    }
}

/// A matched frame.
#[derive(Debug, Clone)]
pub struct SyncedFrame {
    /// The colour image's stamp, seconds.
    pub stamp: f64,
    /// Colour.
    pub rgb: RgbImage,
    /// Registered depth.
    pub depth: DepthImage,
    /// Camera (optical frame) pose in the map frame.
    pub t_map_camera: Isometry3<f64>,
}

/// The three streams.
#[derive(Debug)]
pub struct FrameSync {
    config: SyncConfig,
    colour: Stream<RgbImage>,
    depth: Stream<DepthImage>,
    pose: Stream<Isometry3<f64>>,
    emitted: Option<f64>,
}

impl FrameSync {
    /// Streams named after their topics (for the errors).
    pub fn new(config: SyncConfig, colour: &str, depth: &str, pose: &str) -> Self {
        Self { config, colour: Stream::new(colour), depth: Stream::new(depth), pose: Stream::new(pose), emitted: None }
    }

    /// A colour image.
    pub fn push_colour(&mut self, stamp: f64, rgb: RgbImage) -> Result<(), InputError> {
        self.colour.push(stamp, rgb, self.emitted, self.config.buffer)
    }

    /// A depth image.
    pub fn push_depth(&mut self, stamp: f64, depth: DepthImage) -> Result<(), InputError> {
        self.depth.push(stamp, depth, self.emitted, self.config.buffer)
    }

    /// A camera pose. Poses may come faster than images, so their buffer is
    /// four times as long.
    pub fn push_pose(&mut self, stamp: f64, pose: Isometry3<f64>) -> Result<(), InputError> {
        self.pose.push(stamp, pose, self.emitted, self.config.buffer * 4)
    }

    /// The newest complete frame, if any; older partial ones are dropped.
    pub fn take(&mut self) -> Option<SyncedFrame> {
        let tol = self.config.tolerance_s;
        let (ci, di, pi) = self.colour.items.iter().enumerate().rev().find_map(|(ci, (stamp, _))| {
            let di = self.depth.nearest(*stamp, tol)?;
            let pi = self.pose.nearest(*stamp, tol)?;
            Some((ci, di, pi))
        })?;
        let (stamp, rgb) = self.colour.items.remove(ci)?;
        let (_, depth) = self.depth.items.remove(di)?;
        let t_map_camera = self.pose.items[pi].1;
        self.colour.drop_through(stamp);
        self.depth.drop_through(stamp + tol);
        // A pose may serve the next frame too: keep the ones within reach of it.
        self.pose.drop_through(stamp - tol);
        self.emitted = Some(stamp);
        Some(SyncedFrame { stamp, rgb, depth, t_map_camera })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rgb() -> RgbImage {
        RgbImage::new(8, 8, vec![[0, 0, 0]; 64]).unwrap()
    }
    fn depth() -> DepthImage {
        DepthImage::new(8, 8, vec![1.0; 64]).unwrap()
    }

    #[test]
    fn frames_match_within_the_tolerance() {
        let mut s = FrameSync::new(SyncConfig::default(), "c", "d", "p");
        s.push_colour(1.0, rgb()).unwrap();
        s.push_depth(1.05, depth()).unwrap();
        s.push_pose(1.0, Isometry3::identity()).unwrap();
        assert!(s.take().is_none(), "depth 50 ms off");
        s.push_depth(1.06, depth()).unwrap();
        s.push_colour(1.07, rgb()).unwrap();
        s.push_pose(1.065, Isometry3::translation(1.0, 0.0, 0.0)).unwrap();
        let f = s.take().unwrap();
        assert_eq!(f.stamp, 1.07);
        assert_eq!(f.t_map_camera.translation.x, 1.0);
        assert!(s.take().is_none());
    }

    #[test]
    fn old_messages_are_out_of_order() {
        let mut s = FrameSync::new(SyncConfig::default(), "c", "d", "p");
        s.push_colour(2.0, rgb()).unwrap();
        let e = s.push_colour(1.5, rgb()).unwrap_err();
        assert!(matches!(e, InputError::OutOfOrder { .. }) && e.to_string().contains("c:"), "{e}");
        s.push_depth(2.0, depth()).unwrap();
        s.push_pose(2.0, Isometry3::identity()).unwrap();
        assert!(s.take().is_some());
        // Older than the emitted frame: too late for any frame.
        assert!(s.push_depth(1.99, depth()).is_err());
        assert!(s.push_depth(2.01, depth()).is_ok());
    }

    #[test]
    fn buffers_are_bounded() {
        let mut s = FrameSync::new(SyncConfig { buffer: 3, ..Default::default() }, "c", "d", "p");
        for i in 0..100 {
            s.push_colour(f64::from(i), rgb()).unwrap();
        }
        assert_eq!(s.colour.items.len(), 3);
    }
}
