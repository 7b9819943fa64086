//! The keyframe cache: what the last K frames looked like to the scene
//! model, so that a refined head can be replayed over them at once, and
//! up to V older views from other poses.
//!
//! The views are there because a robot that stops in front of a blockage
//! fills the last K frames with one view: the voxels behind the first
//! leaves, seen only on the way in, would keep the old head's verdict
//! after a refinement however well the new row reads them. A frame that
//! leaves the last K becomes a view when its camera stands at least
//! [`VIEW_SPACING_M`] or [`VIEW_SPACING_RAD`] from every view kept.
//!
//! Memory per keyframe: features `D · (W/s) · (H/s)` f32, traversability
//! `(W/s) · (H/s)` f32 and depth `W · H` f32. At 320×240, D = 32, s = 4:
//! 614 400 + 19 200 + 307 200 bytes ≈ 0.94 MB, so the default K = 10
//! holds about 9.4 MB, one pinned frame and V = 20 views about 29 MB
//! ([`KeyframeCache::heap_bytes`] reports the exact figure).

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

/// Pixels around a detected person that count as the person too: colour
/// and depth are registered only to a few pixels, and a detector's mask
/// misses the edges.
pub const PERSON_MARGIN_PX: u32 = 3;

impl Keyframe {
    /// Whether the person detector's mask holds a person within
    /// [`PERSON_MARGIN_PX`] of depth pixel `(col, row)`; `None` without a
    /// mask or outside the image.
    pub fn person_near(&self, col: u32, row: u32) -> Option<bool> {
        let people = self.people.as_ref()?;
        let (w, h) = (self.depth.width(), self.depth.height());
        if col >= w || row >= h {
            return None;
        }
        let m = PERSON_MARGIN_PX;
        let rows = row.saturating_sub(m)..=(row + m).min(h - 1);
        Some(
            rows.into_iter()
                .any(|r| (col.saturating_sub(m)..=(col + m).min(w - 1)).any(|c| people[(r * w + c) as usize])),
        )
    }

    /// Bytes held on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.output.features.heap_bytes()
            + self.output.traversability.len() * 4
            + self.depth.data().len() * 4
            + self.people.as_ref().map_or(0, Vec::len)
    }
}

/// A frame leaving the latest ones becomes a view when its camera stands at
/// least this far from every view's, metres.
pub const VIEW_SPACING_M: f64 = 0.25;

/// … or turned at least this much, radians (15°).
pub const VIEW_SPACING_RAD: f64 = 0.2618;

/// The last `capacity` keyframes and up to `views` older ones from other
/// poses, oldest first.
#[derive(Debug, Clone)]
pub struct KeyframeCache {
    capacity: usize,
    frames: VecDeque<Keyframe>,
    view_capacity: usize,
    views: VecDeque<Keyframe>,
    /// One frame kept beyond the capacity: the view when the robot got
    /// stuck, before a person walked in front of what blocks it. Replays
    /// relabel everything it saw, not only what the latest frames show.
    pinned: Option<Keyframe>,
}

impl KeyframeCache {
    /// An empty cache of at most `capacity` latest frames (at least 1) and
    /// no views.
    pub fn new(capacity: usize) -> Self {
        Self::with_views(capacity, 0)
    }

    /// An empty cache of at most `capacity` latest frames (at least 1) and
    /// `views` older views from other poses.
    pub fn with_views(capacity: usize, views: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            capacity,
            frames: VecDeque::with_capacity(capacity),
            view_capacity: views,
            views: VecDeque::with_capacity(views),
            pinned: None,
        }
    }

    /// Adds a frame, dropping the oldest when full; the dropped one stays
    /// as a view when it was taken from another pose than every view.
    pub fn push(&mut self, frame: Keyframe) {
        if self.frames.len() == self.capacity
            && let Some(old) = self.frames.pop_front()
        {
            self.keep_as_view(old);
        }
        self.frames.push_back(frame);
    }

    /// Keeps a frame leaving the latest ones as a view when its pose is new
    /// (not the pinned frame's copy either); when the views are full, the
    /// one nearest another goes, so a robot that turns on the spot or rocks
    /// between two poses does not push out the views of its way in.
    fn keep_as_view(&mut self, k: Keyframe) {
        let pinned = self.pinned.as_ref().is_some_and(|p| p.stamp == k.stamp);
        if self.view_capacity == 0 || pinned || self.views.iter().any(|v| !apart(&v.t_map_camera, &k.t_map_camera)) {
            return;
        }
        self.views.push_back(k);
        if self.views.len() > self.view_capacity {
            let nearest = |i: usize| {
                let a = &self.views[i].t_map_camera;
                (0..self.views.len())
                    .filter(|&j| j != i)
                    .map(|j| gap(a, &self.views[j].t_map_camera))
                    .fold(f64::INFINITY, f64::min)
            };
            // Ties go to the oldest.
            let drop = (0..self.views.len()).min_by(|&i, &j| nearest(i).total_cmp(&nearest(j))).unwrap_or(0);
            self.views.remove(drop);
        }
    }

    /// Every frame held (views, the pinned one, the latest), oldest first.
    pub fn frames(&self) -> impl DoubleEndedIterator<Item = &Keyframe> {
        let pinned = self.pinned.as_ref().map(|p| p.stamp);
        let before = self.views.iter().filter(move |v| pinned.is_none_or(|s| v.stamp < s));
        let after = self.views.iter().filter(move |v| pinned.is_some_and(|s| v.stamp > s));
        before.chain(&self.pinned).chain(after).chain(&self.frames)
    }

    /// The views from other poses, oldest first.
    pub fn views(&self) -> impl DoubleEndedIterator<Item = &Keyframe> {
        self.views.iter()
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

    /// Number of frames held (views and pinned included).
    pub fn len(&self) -> usize {
        self.views.len() + self.frames.len() + usize::from(self.pinned.is_some())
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

/// How far apart two camera poses are, in view spacings (translation over
/// [`VIEW_SPACING_M`] or rotation over [`VIEW_SPACING_RAD`], the larger).
fn gap(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    let moved = (a.translation.vector - b.translation.vector).norm() / VIEW_SPACING_M;
    moved.max(a.rotation.angle_to(&b.rotation) / VIEW_SPACING_RAD)
}

/// Whether two camera poses are at least a view's spacing apart.
fn apart(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
    gap(a, b) >= 1.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::optical_pose;
    use crate::scene_model::FeatureMap;
    use nalgebra::Point3;

    /// A 2 × 2 keyframe taken at `x` along the aisle, heading `yaw`.
    fn at(x: f64, yaw: f64, stamp: f64) -> Keyframe {
        let features = FeatureMap::new(2, 2, 1, vec![1.0; 4]).unwrap();
        Keyframe {
            output: SceneOutput::new(features, vec![0.5; 4]).unwrap(),
            depth: DepthImage::new(2, 2, vec![1.0; 4]).unwrap(),
            intrinsics: PinholeIntrinsics::new(2.0, 2.0, 1.0, 1.0, 2, 2).unwrap(),
            t_map_camera: optical_pose(Point3::new(x, 0.0, 0.5), yaw, 0.0),
            stamp,
            people: None,
        }
    }

    fn stamps<'a>(it: impl Iterator<Item = &'a Keyframe>) -> Vec<f64> {
        it.map(|k| k.stamp).collect()
    }

    #[test]
    fn frames_leaving_the_latest_stay_as_views_from_other_poses_only() {
        let mut cache = KeyframeCache::with_views(3, 2);
        // Driving 0.1 m a frame: every third frame that leaves is 0.3 m on.
        for i in 0..8 {
            cache.push(at(0.1 * f64::from(i), 0.0, f64::from(i)));
        }
        assert_eq!(stamps(cache.views()), vec![0.0, 3.0], "views at least 0.25 m apart");
        assert_eq!(stamps(cache.frames()), vec![0.0, 3.0, 5.0, 6.0, 7.0], "views, then the latest, oldest first");
        // Standing still adds no view however long it lasts; turning does.
        for i in 8..20 {
            cache.push(at(0.7, 0.0, f64::from(i)));
        }
        assert_eq!(
            stamps(cache.views()),
            vec![3.0, 6.0],
            "the 0.6 m view replaced the oldest; standing at 0.7 m adds none"
        );
        for i in 20..24 {
            cache.push(at(0.7, 0.3, f64::from(i)));
        }
        // A 17 degree turn is another view; the full views lose the one
        // nearest another (0.6 m: 1.15 spacings from the turned one).
        assert_eq!(stamps(cache.views()), vec![3.0, 20.0]);
        assert_eq!(cache.len(), 5);
        // Without views the cache holds the latest frames only.
        let mut plain = KeyframeCache::new(3);
        for i in 0..8 {
            plain.push(at(0.1 * f64::from(i), 0.0, f64::from(i)));
        }
        assert_eq!(stamps(plain.frames()), vec![5.0, 6.0, 7.0]);
    }

    #[test]
    fn rocking_between_two_poses_keeps_one_view_of_each_and_the_pinned_frame_once() {
        let mut cache = KeyframeCache::with_views(1, 5);
        for i in 0..20 {
            cache.push(at(0.0, if i % 2 == 0 { 0.0 } else { 0.3 }, f64::from(i)));
        }
        assert_eq!(stamps(cache.views()), vec![0.0, 1.0]);
        // The pinned frame is not kept again as a view, and the frames come
        // oldest first around it.
        cache.push(at(1.0, 0.0, 20.0));
        cache.pin_latest();
        cache.push(at(2.0, 0.0, 21.0));
        cache.push(at(3.0, 0.0, 22.0));
        assert_eq!(stamps(cache.views()), vec![0.0, 1.0, 21.0]);
        assert_eq!(stamps(cache.frames()), vec![0.0, 1.0, 20.0, 21.0, 22.0]);
        assert_eq!(stamps(cache.frames().rev()), vec![22.0, 21.0, 20.0, 1.0, 0.0]);
    }
}
