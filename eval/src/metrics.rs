//! Segmentation metrics: a confusion matrix over the three classes and the
//! per-class IoU, recall and precision read from it (the figures of the
//! seed paper's tables).

use serde::{Deserialize, Serialize};

use plantnav::frame::NUM_CLASSES;

/// Pixel counts `counts[truth][predicted]`; ground-truth labels outside
/// `0..NUM_CLASSES` (nothing seen) are not counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ConfusionMatrix {
    /// `counts[truth][predicted]`.
    pub counts: [[u64; NUM_CLASSES]; NUM_CLASSES],
}

/// Per-class IoU, recall and precision, and the mean IoU, all in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClassScores {
    /// Intersection over union per class.
    pub iou: [f64; NUM_CLASSES],
    /// True positives over ground-truth pixels per class.
    pub recall: [f64; NUM_CLASSES],
    /// True positives over predicted pixels per class.
    pub precision: [f64; NUM_CLASSES],
    /// Mean of `iou`.
    pub miou: f64,
}

/// Why pixels could not be compared.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MetricsError {
    /// Ground truth and prediction differ in size.
    #[error("{truth} ground-truth pixels against {predicted} predicted")]
    SizeMismatch {
        /// Ground-truth length.
        truth: usize,
        /// Prediction length.
        predicted: usize,
    },
    /// A predicted class index is not a class.
    #[error("predicted class {0} is not one of the {NUM_CLASSES} classes")]
    BadClass(u8),
}

impl ConfusionMatrix {
    /// Counts one image: `truth` per pixel (values ≥ NUM_CLASSES are
    /// ignored), `predicted` per pixel.
    pub fn add(&mut self, truth: &[u8], predicted: &[u8]) -> Result<(), MetricsError> {
        if truth.len() != predicted.len() {
            return Err(MetricsError::SizeMismatch { truth: truth.len(), predicted: predicted.len() });
        }
        for (t, p) in truth.iter().zip(predicted) {
            if usize::from(*p) >= NUM_CLASSES {
                return Err(MetricsError::BadClass(*p));
            }
            if usize::from(*t) < NUM_CLASSES {
                self.counts[usize::from(*t)][usize::from(*p)] += 1;
            }
        }
        Ok(())
    }

    /// Adds another matrix's counts.
    pub fn merge(&mut self, other: &ConfusionMatrix) {
        for (a, b) in self.counts.iter_mut().flatten().zip(other.counts.iter().flatten()) {
            *a += b;
        }
    }

    /// The scores; a class with no pixels in truth or prediction scores 0
    /// (not NaN), as an empty class means nothing was learnt about it.
    pub fn scores(&self) -> ClassScores {
        let ratio = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        let mut s = ClassScores {
            iou: [0.0; NUM_CLASSES],
            recall: [0.0; NUM_CLASSES],
            precision: [0.0; NUM_CLASSES],
            miou: 0.0,
        };
        for c in 0..NUM_CLASSES {
            let tp = self.counts[c][c];
            let truth: u64 = self.counts[c].iter().sum();
            let predicted: u64 = self.counts.iter().map(|row| row[c]).sum();
            s.iou[c] = ratio(tp, truth + predicted - tp);
            s.recall[c] = ratio(tp, truth);
            s.precision[c] = ratio(tp, predicted);
        }
        s.miou = s.iou.iter().sum::<f64>() / NUM_CLASSES as f64;
        s
    }
}

/// A class map at `stride`-coarser resolution brought to `width × height`
/// by nearest neighbour (what a network's 1/4 output means per pixel);
/// pixels beyond the coarse map's last block take its edge value.
pub fn upsample_nearest(coarse: &[u8], coarse_width: u32, stride: u32, width: u32, height: u32) -> Vec<u8> {
    let coarse_height = (coarse.len() as u32).checked_div(coarse_width).unwrap_or(0);
    let mut out = Vec::with_capacity((width * height) as usize);
    if coarse_width == 0 || coarse_height == 0 {
        return out;
    }
    for row in 0..height {
        let r = (row / stride).min(coarse_height - 1);
        for col in 0..width {
            let c = (col / stride).min(coarse_width - 1);
            out.push(coarse[(r * coarse_width + c) as usize]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_by_hand() {
        // truth: 0 0 1 2 255; predicted: 0 1 1 2 0.
        let mut m = ConfusionMatrix::default();
        m.add(&[0, 0, 1, 2, 255], &[0, 1, 1, 2, 0]).unwrap();
        let s = m.scores();
        // plant: tp 1, truth 2, predicted 1 -> IoU 1/2, recall 1/2, precision 1.
        assert_eq!(s.iou[0], 0.5);
        assert_eq!(s.recall[0], 0.5);
        assert_eq!(s.precision[0], 1.0);
        // artificial: tp 1, truth 1, predicted 2 -> IoU 1/2, precision 1/2.
        assert_eq!(s.iou[1], 0.5);
        assert_eq!(s.precision[1], 0.5);
        assert_eq!(s.iou[2], 1.0);
        assert!((s.miou - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn empty_classes_score_zero_not_nan() {
        let s = ConfusionMatrix::default().scores();
        assert!(s.iou.iter().chain(&s.recall).chain(&s.precision).all(|v| *v == 0.0));
        assert_eq!(s.miou, 0.0);
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut m = ConfusionMatrix::default();
        assert_eq!(m.add(&[0, 1], &[0]), Err(MetricsError::SizeMismatch { truth: 2, predicted: 1 }));
        assert_eq!(m.add(&[0], &[3]), Err(MetricsError::BadClass(3)));
    }

    #[test]
    fn merge_adds_counts() {
        let mut a = ConfusionMatrix::default();
        a.add(&[0, 1], &[0, 0]).unwrap();
        let mut b = a;
        b.merge(&a);
        assert_eq!(b.counts[1][0], 2);
        assert_eq!(b.counts[0][0], 2);
    }

    #[test]
    fn nearest_upsampling_repeats_blocks() {
        // 2x1 coarse, stride 2 -> 5x2 (the last column takes the edge).
        assert_eq!(upsample_nearest(&[1, 2], 2, 2, 5, 2), vec![1, 1, 2, 2, 2, 1, 1, 2, 2, 2]);
    }
}
