//! One perception frame: class probabilities and traversability from the
//! scene model, the registered depth image, the intrinsics and the pose.
//!
//! # How depth pixels sample the probabilities
//!
//! The scene model usually predicts at a lower resolution than the depth
//! image (1/4 is typical). The probability image must cover the same field
//! of view: `W_d / W_p = H_d / H_p = k` with an integer stride `k ≥ 1`.
//! Depth pixel `(col, row)` reads probability pixel `(col / k, row / k)`
//! (integer division), i.e. the low-resolution pixel whose footprint contains
//! the depth pixel's centre. Nearest, not bilinear: blending a plant and a
//! pipe at a boundary would make a class that exists in neither.

use nalgebra::Isometry3;

use crate::camera::{CameraError, DepthImage, PinholeIntrinsics, check_pose};

/// The base classes of the scene model, in channel order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SemanticClass {
    /// Vegetation: leaves, branches, stems.
    Plant = 0,
    /// Anything made by people: pots, pipes, shelves, boxes, people.
    ArtificialObject = 1,
    /// The floor the robot drives on.
    Ground = 2,
}

/// Number of base classes (C).
pub const NUM_CLASSES: usize = 3;

impl SemanticClass {
    /// All classes in channel order.
    pub const ALL: [SemanticClass; NUM_CLASSES] =
        [SemanticClass::Plant, SemanticClass::ArtificialObject, SemanticClass::Ground];

    /// Class of channel `i`, if there is one.
    pub fn from_index(i: usize) -> Option<Self> {
        Self::ALL.get(i).copied()
    }

    /// The class with the largest score (ties go to the lower channel).
    pub fn most_probable(scores: &[f32; NUM_CLASSES]) -> Self {
        let mut best = 0;
        for c in 1..NUM_CLASSES {
            if scores[c] > scores[best] {
                best = c;
            }
        }
        Self::ALL[best]
    }

    /// The class name used in files and logs.
    pub fn name(self) -> &'static str {
        match self {
            SemanticClass::Plant => "plant",
            SemanticClass::ArtificialObject => "artificial_object",
            SemanticClass::Ground => "ground",
        }
    }
}

/// How far a pixel's class probabilities may stray from summing to 1.
pub const PROBABILITY_SUM_TOLERANCE: f32 = 1e-3;

/// What is wrong with a frame.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FrameError {
    /// A camera, depth or pose problem.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// A buffer does not hold the number of values its size implies.
    #[error("{what} buffer holds {len} values, expected {expected}")]
    BufferSize {
        /// Which buffer.
        what: &'static str,
        /// Values found.
        len: usize,
        /// Values expected.
        expected: usize,
    },
    /// The probability image is not an integer down-scaling of the depth image.
    #[error(
        "probabilities are {prob_w}x{prob_h} but depth is {depth_w}x{depth_h}: depth must be an integer multiple k >= 1 of the probability size in both axes"
    )]
    ResolutionMismatch {
        /// Probability width.
        prob_w: u32,
        /// Probability height.
        prob_h: u32,
        /// Depth width.
        depth_w: u32,
        /// Depth height.
        depth_h: u32,
    },
    /// A pixel's class probabilities are negative, not finite, or do not sum to ≈1.
    #[error(
        "class probabilities at pixel ({col}, {row}) are {values:?}: each must be in [0, 1] and they must sum to 1 ± {PROBABILITY_SUM_TOLERANCE}"
    )]
    NotADistribution {
        /// Column.
        col: u32,
        /// Row.
        row: u32,
        /// The offending values.
        values: [f32; NUM_CLASSES],
    },
    /// A traversability probability is outside [0, 1] or not finite.
    #[error("traversability at pixel ({col}, {row}) is {value}: must be in [0, 1]")]
    BadTraversability {
        /// Column.
        col: u32,
        /// Row.
        row: u32,
        /// The offending value.
        value: f32,
    },
}

/// Per-pixel output of the scene model: an H×W×C class distribution
/// (row-major, channels last) and an H×W traversability probability.
#[derive(Debug, Clone, PartialEq)]
pub struct SemanticImage {
    width: u32,
    height: u32,
    class_probs: Vec<[f32; NUM_CLASSES]>,
    traversability: Vec<f32>,
}

impl SemanticImage {
    /// Checked constructor: every pixel's class probabilities must form a
    /// distribution and every traversability lie in [0, 1].
    pub fn new(
        width: u32,
        height: u32,
        class_probs: Vec<[f32; NUM_CLASSES]>,
        traversability: Vec<f32>,
    ) -> Result<Self, FrameError> {
        if width == 0 || height == 0 {
            return Err(CameraError::EmptyImage { width, height }.into());
        }
        let expected = width as usize * height as usize;
        if class_probs.len() != expected {
            return Err(FrameError::BufferSize { what: "class probability", len: class_probs.len(), expected });
        }
        if traversability.len() != expected {
            return Err(FrameError::BufferSize { what: "traversability", len: traversability.len(), expected });
        }
        for (i, (p, &t)) in class_probs.iter().zip(&traversability).enumerate() {
            let (col, row) = ((i % width as usize) as u32, (i / width as usize) as u32);
            let in_range = p.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v));
            if !in_range || (p.iter().sum::<f32>() - 1.0).abs() > PROBABILITY_SUM_TOLERANCE {
                return Err(FrameError::NotADistribution { col, row, values: *p });
            }
            if !(t.is_finite() && (0.0..=1.0).contains(&t)) {
                return Err(FrameError::BadTraversability { col, row, value: t });
            }
        }
        Ok(Self { width, height, class_probs, traversability })
    }

    /// Builds a semantic image from planar (channels-first, C×H×W) class
    /// probabilities as networks emit them.
    pub fn from_planar(width: u32, height: u32, planar: &[f32], traversability: Vec<f32>) -> Result<Self, FrameError> {
        let n = width as usize * height as usize;
        if planar.len() != n * NUM_CLASSES {
            return Err(FrameError::BufferSize {
                what: "planar class probability",
                len: planar.len(),
                expected: n * NUM_CLASSES,
            });
        }
        let probs = (0..n).map(|i| std::array::from_fn(|c| planar[c * n + i])).collect();
        Self::new(width, height, probs, traversability)
    }

    /// Every pixel labelled with one class at `confidence` (the rest spread
    /// evenly), traversability `traversability`. Handy for tests and oracles.
    pub fn uniform(
        width: u32,
        height: u32,
        class: SemanticClass,
        confidence: f32,
        traversability: f32,
    ) -> Result<Self, FrameError> {
        let p = one_hot(class, confidence);
        let n = width as usize * height as usize;
        Self::new(width, height, vec![p; n], vec![traversability; n])
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Class distribution at `(col, row)`; the caller keeps inside the image.
    pub fn class_probs(&self, col: u32, row: u32) -> &[f32; NUM_CLASSES] {
        &self.class_probs[self.index(col, row)]
    }

    /// Traversability probability at `(col, row)`.
    pub fn traversability(&self, col: u32, row: u32) -> f32 {
        self.traversability[self.index(col, row)]
    }

    /// Mutable access for building images pixel by pixel (tests, simulators).
    /// Values written here are not re-validated: keep them distributions.
    pub fn set(&mut self, col: u32, row: u32, probs: [f32; NUM_CLASSES], traversability: f32) {
        let i = self.index(col, row);
        self.class_probs[i] = probs;
        self.traversability[i] = traversability;
    }

    fn index(&self, col: u32, row: u32) -> usize {
        row as usize * self.width as usize + col as usize
    }

    /// The integer stride `k` from a depth image of `depth_w × depth_h` to
    /// this image (see the module docs).
    pub fn stride_from(&self, depth_w: u32, depth_h: u32) -> Result<u32, FrameError> {
        let mismatch = || FrameError::ResolutionMismatch { prob_w: self.width, prob_h: self.height, depth_w, depth_h };
        if !depth_w.is_multiple_of(self.width) || !depth_h.is_multiple_of(self.height) {
            return Err(mismatch());
        }
        let k = depth_w / self.width;
        if k == 0 || depth_h / self.height != k {
            return Err(mismatch());
        }
        Ok(k)
    }
}

/// A distribution with `confidence` on `class` and the rest shared evenly.
pub fn one_hot(class: SemanticClass, confidence: f32) -> [f32; NUM_CLASSES] {
    let rest = (1.0 - confidence) / (NUM_CLASSES as f32 - 1.0);
    std::array::from_fn(|c| if c == class as usize { confidence } else { rest })
}

/// Everything the voxel map needs from one camera frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Registered depth, metres.
    pub depth: DepthImage,
    /// Intrinsics of the depth (= colour) image.
    pub intrinsics: PinholeIntrinsics,
    /// Camera pose in the map frame.
    pub t_map_camera: Isometry3<f64>,
    /// Scene model output, possibly at a lower resolution than depth.
    pub semantics: SemanticImage,
    /// Capture time, seconds (any monotonic clock shared with the robot).
    pub stamp: f64,
    /// Per depth pixel, whether a person detector sees a person there
    /// (`None`: no detector). A person's returns fill the map like any
    /// others but carry no class evidence: their voxels are lethal while
    /// the person is seen there and then revert to what else the map saw.
    pub people: Option<Vec<bool>>,
}

impl Frame {
    /// Checks that the parts agree: sizes, stride, finite pose and stamp.
    /// Returns the stride `k` from depth pixels to semantic pixels.
    pub fn validate(&self) -> Result<u32, FrameError> {
        self.intrinsics.validate()?;
        self.depth.check_matches(&self.intrinsics)?;
        check_pose("t_map_camera", &self.t_map_camera)?;
        if !self.stamp.is_finite() {
            return Err(CameraError::NonFinitePose { name: "stamp" }.into());
        }
        if let Some(p) = &self.people {
            let expected = self.depth.data().len();
            if p.len() != expected {
                return Err(FrameError::BufferSize { what: "people", len: p.len(), expected });
            }
        }
        self.semantics.stride_from(self.depth.width(), self.depth.height())
    }

    /// Whether depth pixel `i` (row-major) shows a detected person.
    pub fn is_person(&self, i: usize) -> bool {
        self.people.as_ref().is_some_and(|p| p[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probabilities_must_sum_to_one() {
        let e = SemanticImage::new(1, 1, vec![[0.5, 0.2, 0.2]], vec![0.5]).unwrap_err();
        assert!(matches!(e, FrameError::NotADistribution { col: 0, row: 0, .. }), "{e}");
        assert!(SemanticImage::new(1, 1, vec![[0.5, 0.3, 0.2]], vec![0.5]).is_ok());
    }

    #[test]
    fn negative_or_nan_probabilities_are_rejected() {
        assert!(SemanticImage::new(1, 1, vec![[1.2, -0.2, 0.0]], vec![0.5]).is_err());
        assert!(SemanticImage::new(1, 1, vec![[f32::NAN, 0.5, 0.5]], vec![0.5]).is_err());
        let e = SemanticImage::new(1, 1, vec![[1.0, 0.0, 0.0]], vec![1.5]).unwrap_err();
        assert!(matches!(e, FrameError::BadTraversability { .. }));
    }

    #[test]
    fn stride_must_be_an_integer_in_both_axes() {
        let s = SemanticImage::uniform(80, 60, SemanticClass::Ground, 0.9, 0.5).unwrap();
        assert_eq!(s.stride_from(320, 240), Ok(4));
        assert_eq!(s.stride_from(80, 60), Ok(1));
        assert!(matches!(s.stride_from(320, 180), Err(FrameError::ResolutionMismatch { .. })));
        assert!(matches!(s.stride_from(330, 240), Err(FrameError::ResolutionMismatch { .. })));
        assert!(matches!(s.stride_from(40, 30), Err(FrameError::ResolutionMismatch { .. })));
    }

    #[test]
    fn planar_layout_is_transposed() {
        let planar = [1.0, 0.0, /* c1 */ 0.0, 1.0, /* c2 */ 0.0, 0.0];
        let s = SemanticImage::from_planar(2, 1, &planar, vec![0.1, 0.2]).unwrap();
        assert_eq!(s.class_probs(0, 0), &[1.0, 0.0, 0.0]);
        assert_eq!(s.class_probs(1, 0), &[0.0, 1.0, 0.0]);
    }
}
