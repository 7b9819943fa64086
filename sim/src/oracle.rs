//! An oracle scene model: ground truth turned into class probabilities,
//! with a configurable confusion (e.g. a variety misread as
//! artificial_object) so scenarios can reproduce a model's failure.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::appearance::Variety;
use crate::render::{NO_LABEL, RenderedFrame};
use plantnav::frame::{FrameError, NUM_CLASSES, SemanticClass, SemanticImage};

/// One confusion rule: pixels of `variety` are predicted as `predict_as`
/// with probability `probability`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Confusion {
    /// The variety the model misreads.
    pub variety: Variety,
    /// What it predicts instead.
    pub predict_as: SemanticClass,
    /// How often, per pixel.
    #[serde(default = "one")]
    pub probability: f64,
}

fn one() -> f64 {
    1.0
}

/// Oracle settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OracleModel {
    /// Probability given to the predicted class.
    #[serde(default = "default_confidence")]
    pub confidence: f32,
    /// Output resolution is 1/stride of the image.
    #[serde(default = "default_stride")]
    pub stride: u32,
    /// Confusion rules, applied in order.
    #[serde(default)]
    pub confusion: Vec<Confusion>,
}

fn default_confidence() -> f32 {
    0.9
}
fn default_stride() -> u32 {
    4
}

impl Default for OracleModel {
    fn default() -> Self {
        Self { confidence: default_confidence(), stride: default_stride(), confusion: Vec::new() }
    }
}

impl OracleModel {
    /// Checks the settings; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        if !(self.confidence > 1.0 / 3.0 && self.confidence <= 1.0) {
            return Err(SimError::Invalid {
                field: "model.confidence".into(),
                message: format!("{} must be in (1/3, 1]", self.confidence),
            });
        }
        if self.stride == 0 {
            return Err(SimError::Invalid { field: "model.stride".into(), message: "must be >= 1".into() });
        }
        for (i, c) in self.confusion.iter().enumerate() {
            if !(0.0..=1.0).contains(&c.probability) {
                return Err(SimError::Invalid {
                    field: format!("model.confusion[{i}].probability"),
                    message: format!("{} must be in [0, 1]", c.probability),
                });
            }
        }
        Ok(())
    }

    /// The model's output for a rendered frame. Each output pixel averages
    /// the ground truth over its `stride × stride` block, as a network's
    /// coarse output blurs class boundaries: `confidence` is shared by the
    /// block's classes in proportion to their area, `1 − confidence` spread
    /// evenly over all classes, and
    /// traversability is the block's traversable fraction mapped to
    /// 0.1..0.9. Confusion rules then move a variety's share to another class.
    pub fn predict(&self, frame: &RenderedFrame, index: u64) -> Result<SemanticImage, FrameError> {
        let s = self.stride;
        let (w, h) = (frame.width / s, frame.height / s);
        let mut rng = ChaCha8Rng::seed_from_u64(0x0ac1e ^ index);
        let mut out = SemanticImage::uniform(w, h, SemanticClass::Ground, self.confidence, 0.5)?;
        let rest = (1.0 - self.confidence) / NUM_CLASSES as f32;
        for row in 0..h {
            for col in 0..w {
                let mut area = [0.0f32; NUM_CLASSES];
                let (mut trav, mut seen) = (0.0f32, 0.0f32);
                for dy in 0..s {
                    for dx in 0..s {
                        let i = ((row * s + dy) * frame.width + col * s + dx) as usize;
                        let label = frame.labels[i];
                        if label == NO_LABEL {
                            continue;
                        }
                        let mut class = SemanticClass::from_index(label as usize).unwrap_or(SemanticClass::Ground);
                        let mut t = frame.traversable[i] == 1;
                        if let Some(v) = Variety::ALL.get(frame.variety[i] as usize) {
                            for c in &self.confusion {
                                if c.variety == *v
                                    && class == SemanticClass::Plant
                                    && rng.random::<f64>() < c.probability
                                {
                                    class = c.predict_as;
                                    t = false;
                                }
                            }
                        }
                        area[class as usize] += 1.0;
                        trav += f32::from(u8::from(t));
                        seen += 1.0;
                    }
                }
                if seen == 0.0 {
                    continue;
                }
                // Sums to 1: confidence · Σ fractions + C · rest.
                let probs = area.map(|a| self.confidence * a / seen + rest);
                out.set(col, row, probs, 0.1 + 0.8 * trav / seen);
            }
        }
        Ok(out)
    }
}
