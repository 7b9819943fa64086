//! The keyframe cache: what the last K frames looked like to the scene
//! model, so that a refined head can be replayed over them at once.
//!
//! Memory per keyframe: features `D · (W/s) · (H/s)` f32, traversability
//! `(W/s) · (H/s)` f32 and depth `W · H` f32. At 320×240, D = 32, s = 4:
//! 614 400 + 19 200 + 307 200 bytes ≈ 0.94 MB, so the default K = 10 holds
//! about 9.4 MB ([`KeyframeCache::heap_bytes`] reports the exact figure).

use std::collections::VecDeque;

use nalgebra::Isometry3;

use crate::camera::{DepthImage, PinholeIntrinsics};
use crate::scene_model::SceneOutput;

/// One cached frame.
#[derive(Debug, Clone)]
pub struct Keyframe {
    /// The scene model's output (features, traversability).
    pub output: SceneOutput,
    /// Registered depth.
    pub depth: DepthImage,
    /// Intrinsics of the depth image.
    pub intrinsics: PinholeIntrinsics,
    /// Camera pose.
    pub t_map_camera: Isometry3<f64>,
    /// Capture time, seconds.
    pub stamp: f64,
    /// Per depth pixel, whether a person detector sees a person there;
    /// `None` where no detector runs. People are never plant: their pixels
    /// are fused as artificial objects and left out of training masks.
    pub people: Option<Vec<bool>>,
}

impl Keyframe {
    /// Bytes held on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.output.features.heap_bytes()
            + self.output.traversability.len() * 4
            + self.depth.data().len() * 4
            + self.people.as_ref().map_or(0, Vec::len)
    }
}

/// The last `capacity` keyframes, oldest first.
#[derive(Debug, Clone)]
pub struct KeyframeCache {
    capacity: usize,
    frames: VecDeque<Keyframe>,
    /// One frame kept beyond the capacity: the view when the robot got
    /// stuck, before a person walked in front of what blocks it. Replays
    /// relabel everything it saw, not only what the latest frames show.
    pinned: Option<Keyframe>,
}

impl KeyframeCache {
    /// An empty cache of at most `capacity` frames (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self { capacity, frames: VecDeque::with_capacity(capacity), pinned: None }
    }

    /// Adds a frame, dropping the oldest when full.
    pub fn push(&mut self, frame: Keyframe) {
        if self.frames.len() == self.capacity {
            self.frames.pop_front();
        }
        self.frames.push_back(frame);
    }

    /// The frames, oldest first.
    pub fn frames(&self) -> impl DoubleEndedIterator<Item = &Keyframe> {
        self.pinned.iter().chain(&self.frames)
    }

    /// The pinned frame, if any.
    pub fn pinned(&self) -> Option<&Keyframe> {
        self.pinned.as_ref()
    }

    /// Keeps the latest frame beyond the capacity (replacing one pinned before).
    pub fn pin_latest(&mut self) {
        self.pinned = self.frames.back().cloned();
    }

    /// The newest frame.
    pub fn latest(&self) -> Option<&Keyframe> {
        self.frames.back()
    }

    /// Number of frames held.
    pub fn len(&self) -> usize {
        self.frames.len() + usize::from(self.pinned.is_some())
    }

    /// Whether no frame is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Bytes held by all frames.
    pub fn heap_bytes(&self) -> usize {
        self.frames().map(Keyframe::heap_bytes).sum()
    }
}
