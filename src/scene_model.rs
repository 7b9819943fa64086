//! The scene model boundary: what a perception network must deliver.
//!
//! A [`SceneModel`] maps an RGB image to an L2-normalised feature map at
//! `1 / stride` resolution plus a traversability probability per feature
//! pixel. Class scores are *not* part of the model: the
//! [`CosineHead`](crate::head::CosineHead) turns features into classes, so
//! that imprinting can add rows without touching the network.
//! `plantnav-ort` implements this trait with ONNX Runtime.

/// What is wrong with a model input or output.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SceneModelError {
    /// A buffer length does not match the stated size.
    #[error("{what}: {len} values for a {width}x{height}x{channels} image (expected {expected})")]
    BufferSize {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        len: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Values per pixel.
        channels: usize,
        /// The length it should have.
        expected: usize,
    },
    /// The image is empty.
    #[error("{what} is empty ({width}x{height})")]
    Empty {
        /// Which image.
        what: &'static str,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// The image size is not a multiple of what the network needs.
    #[error("image {width}x{height}: both sides must be multiples of {multiple}")]
    SizeNotMultiple {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Required multiple.
        multiple: u32,
    },
    /// A value the model produced is NaN or infinite.
    #[error("{what} has a non-finite value at pixel ({col}, {row})")]
    NonFinite {
        /// Which output.
        what: &'static str,
        /// Column.
        col: u32,
        /// Row.
        row: u32,
    },
    /// The model does not have the inputs or outputs it must have.
    #[error("model {what}: {message}")]
    BadModel {
        /// Which part (input, output, file).
        what: String,
        /// What is wrong.
        message: String,
    },
    /// The runtime failed.
    #[error("inference runtime: {0}")]
    Runtime(String),
}

/// An sRGB colour image, row-major, 8 bits per channel.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    width: u32,
    height: u32,
    data: Vec<[u8; 3]>,
}

impl RgbImage {
    /// Checked constructor.
    pub fn new(width: u32, height: u32, data: Vec<[u8; 3]>) -> Result<Self, SceneModelError> {
        if width == 0 || height == 0 {
            return Err(SceneModelError::Empty { what: "rgb image", width, height });
        }
        let expected = width as usize * height as usize;
        if data.len() != expected {
            return Err(SceneModelError::BufferSize {
                what: "rgb image",
                len: data.len() * 3,
                width,
                height,
                channels: 3,
                expected: expected * 3,
            });
        }
        Ok(Self { width, height, data })
    }

    /// From interleaved bytes (`rgb8`: R, G, B per pixel).
    pub fn from_interleaved(width: u32, height: u32, bytes: &[u8]) -> Result<Self, SceneModelError> {
        let expected = width as usize * height as usize * 3;
        if bytes.len() != expected {
            return Err(SceneModelError::BufferSize {
                what: "rgb image",
                len: bytes.len(),
                width,
                height,
                channels: 3,
                expected,
            });
        }
        Self::new(width, height, bytes.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect())
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The pixels, row-major.
    pub fn pixels(&self) -> &[[u8; 3]] {
        &self.data
    }

    /// Channels-first floats in [0, 1] (3 × H × W), as networks take them.
    pub fn to_planar_unit(&self) -> Vec<f32> {
        let n = self.data.len();
        let mut out = vec![0.0; 3 * n];
        for (i, p) in self.data.iter().enumerate() {
            for c in 0..3 {
                out[c * n + i] = f32::from(p[c]) / 255.0;
            }
        }
        out
    }
}

/// A per-pixel feature map, channels last: pixel `(col, row)` owns
/// `data[(row * width + col) * dim ..][..dim]`, an L2-normalised vector.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMap {
    width: u32,
    height: u32,
    dim: usize,
    data: Vec<f32>,
}

impl FeatureMap {
    /// Checked constructor: sizes agree and every value is finite; each
    /// pixel's vector is L2-normalised here.
    pub fn new(width: u32, height: u32, dim: usize, data: Vec<f32>) -> Result<Self, SceneModelError> {
        if width == 0 || height == 0 || dim == 0 {
            return Err(SceneModelError::Empty { what: "feature map", width, height });
        }
        let expected = width as usize * height as usize * dim;
        if data.len() != expected {
            return Err(SceneModelError::BufferSize {
                what: "feature map",
                len: data.len(),
                width,
                height,
                channels: dim,
                expected,
            });
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            let p = i / dim;
            return Err(SceneModelError::NonFinite {
                what: "features",
                col: (p % width as usize) as u32,
                row: (p / width as usize) as u32,
            });
        }
        let mut data = data;
        // The head's scores are cosines: a model that does not normalise
        // (or gives huge finite values, whose squares overflow f32) would
        // otherwise make them NaN. Norms in f64; a zero vector stays zero.
        for v in data.chunks_exact_mut(dim) {
            let norm = v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
            if norm > 0.0 {
                v.iter_mut().for_each(|x| *x = (f64::from(*x) / norm) as f32);
            }
        }
        Ok(Self { width, height, dim, data })
    }

    /// From channels-first data (D × H × W), as networks emit it.
    pub fn from_planar(width: u32, height: u32, dim: usize, planar: &[f32]) -> Result<Self, SceneModelError> {
        let n = width as usize * height as usize;
        if planar.len() != n * dim {
            return Err(SceneModelError::BufferSize {
                what: "planar feature map",
                len: planar.len(),
                width,
                height,
                channels: dim,
                expected: n * dim,
            });
        }
        let mut data = vec![0.0; n * dim];
        for d in 0..dim {
            for (i, v) in planar[d * n..(d + 1) * n].iter().enumerate() {
                data[i * dim + d] = *v;
            }
        }
        Self::new(width, height, dim, data)
    }

    /// Width in feature pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in feature pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The feature vector of pixel `i` (row-major index).
    pub fn pixel(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// All feature vectors, pixel after pixel.
    pub fn pixels(&self) -> std::slice::ChunksExact<'_, f32> {
        self.data.chunks_exact(self.dim)
    }

    /// Bytes held by the values (for memory accounting).
    pub fn heap_bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>()
    }
}

/// What the scene model says about one image.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOutput {
    /// L2-normalised features at `1 / stride` resolution.
    pub features: FeatureMap,
    /// Traversability probability per feature pixel, row-major.
    pub traversability: Vec<f32>,
}

impl SceneOutput {
    /// Checked constructor: one traversability in [0, 1] per feature pixel.
    pub fn new(features: FeatureMap, traversability: Vec<f32>) -> Result<Self, SceneModelError> {
        let (w, h) = (features.width(), features.height());
        let n = w as usize * h as usize;
        if traversability.len() != n {
            return Err(SceneModelError::BufferSize {
                what: "traversability",
                len: traversability.len(),
                width: w,
                height: h,
                channels: 1,
                expected: n,
            });
        }
        if let Some(i) = traversability.iter().position(|t| !(t.is_finite() && (0.0..=1.0).contains(t))) {
            return Err(SceneModelError::NonFinite {
                what: "traversability",
                col: (i % w as usize) as u32,
                row: (i / w as usize) as u32,
            });
        }
        Ok(Self { features, traversability })
    }
}

/// A perception network: RGB in, features and traversability out.
pub trait SceneModel {
    /// Feature dimension D of the output.
    fn feature_dim(&self) -> usize;

    /// Ratio of image to feature resolution (4 for the shipped model).
    fn stride(&self) -> u32;

    /// Runs the network on one image.
    fn infer(&mut self, rgb: &RgbImage) -> Result<SceneOutput, SceneModelError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_features_become_channels_last() {
        // 2x1 image, D = 2: planar [d0p0, d0p1, d1p0, d1p1].
        let f = FeatureMap::from_planar(2, 1, 2, &[1.0, 0.0, 0.0, 1.0]).unwrap();
        assert_eq!(f.pixel(0), &[1.0, 0.0]);
        assert_eq!(f.pixel(1), &[0.0, 1.0]);
    }

    #[test]
    fn features_are_normalised_even_when_their_squares_overflow() {
        // Found by the head_json fuzz target: f32::MAX features made every
        // class probability NaN.
        let f = FeatureMap::new(2, 1, 2, vec![f32::MAX, -f32::MAX, 0.0, 0.0]).unwrap();
        let s = std::f32::consts::FRAC_1_SQRT_2;
        assert_eq!(f.pixel(0), &[s, -s]);
        assert_eq!(f.pixel(1), &[0.0, 0.0], "a zero vector stays zero");
        let p = crate::synthetic::toy_head().predict(&[1e-30, 0.0, 0.0, 0.0]);
        assert!(p.probs.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn bad_buffers_are_errors() {
        assert!(matches!(RgbImage::new(2, 2, vec![[0; 3]; 3]), Err(SceneModelError::BufferSize { .. })));
        assert!(matches!(RgbImage::from_interleaved(2, 2, &[0; 11]), Err(SceneModelError::BufferSize { .. })));
        assert!(matches!(RgbImage::new(0, 2, vec![]), Err(SceneModelError::Empty { .. })));
        assert_eq!(
            FeatureMap::new(1, 1, 2, vec![f32::NAN, 0.0]),
            Err(SceneModelError::NonFinite { what: "features", col: 0, row: 0 })
        );
        let f = FeatureMap::new(1, 1, 1, vec![1.0]).unwrap();
        assert!(matches!(SceneOutput::new(f.clone(), vec![]), Err(SceneModelError::BufferSize { .. })));
        assert!(matches!(SceneOutput::new(f, vec![1.5]), Err(SceneModelError::NonFinite { .. })));
    }

    #[test]
    fn planar_rgb_is_unit_range() {
        let im = RgbImage::new(1, 1, vec![[255, 0, 51]]).unwrap();
        assert_eq!(im.to_planar_unit(), vec![1.0, 0.0, 0.2]);
    }
}
