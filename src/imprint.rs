//! Weight imprinting: a new cosine-head row from (features, mask) pairs, by
//! a forward pass and an average instead of backpropagation.
//!
//! With L2-normalised features `x` and mask weights `M` in [0, 1] (a
//! pixel's coverage by the training mask at feature resolution), over all
//! pixels of all N pairs:
//!
//! - masked average pooling (WI-MAP): `x_MAP = Σ M x / Σ M`;
//! - robust average pooling (WI-RAP): `v = max(0, x · x_MAP)`,
//!   `x_RAP = Σ v M x / Σ M`;
//!
//! and the new row is the pooled vector normalised, `w = x / |x|`. RAP
//! down-weights pixels that point away from the masked mean, such as the
//! pipe behind a leaf that a noisy mask spilled onto.

use serde::{Deserialize, Serialize};

use crate::scene_model::FeatureMap;

/// Which pooling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImprintMethod {
    /// Masked average pooling (WI-MAP), the baseline.
    Map,
    /// Robust average pooling (WI-RAP).
    #[default]
    Rap,
}

impl ImprintMethod {
    /// The paper's name.
    pub fn name(self) -> &'static str {
        match self {
            ImprintMethod::Map => "WI-MAP",
            ImprintMethod::Rap => "WI-RAP",
        }
    }
}

/// Why no row could be imprinted.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ImprintError {
    /// No pairs were given.
    #[error("no (features, mask) pairs to imprint from")]
    NoPairs,
    /// The masks select nothing.
    #[error("the training masks are empty (sum of weights {0})")]
    EmptyMask(f64),
    /// A mask weight is outside [0, 1] or not finite.
    #[error("pair {pair}: mask weight {value} at pixel {pixel} is not in [0, 1]")]
    BadMask {
        /// Which pair.
        pair: usize,
        /// Which pixel.
        pixel: usize,
        /// The value.
        value: f32,
    },
    /// A mask does not have one weight per feature pixel.
    #[error("pair {pair}: mask has {len} weights for {pixels} feature pixels")]
    MaskSize {
        /// Which pair.
        pair: usize,
        /// Its length.
        len: usize,
        /// Feature pixels.
        pixels: usize,
    },
    /// The pairs' feature dimensions differ.
    #[error("pair {pair}: feature dimension {found}, expected {expected}")]
    DimMismatch {
        /// Which pair.
        pair: usize,
        /// Expected D.
        expected: usize,
        /// Its D.
        found: usize,
    },
    /// The pooled vector is zero: no masked pixel agrees with the masked mean.
    #[error("{0}: the pooled vector is zero (every masked feature points away from the mean)")]
    ZeroWeight(&'static str),
}

/// One pair: features and a per-feature-pixel mask weight.
#[derive(Debug, Clone, Copy)]
pub struct ImprintPair<'a> {
    /// L2-normalised features.
    pub features: &'a FeatureMap,
    /// Weight per feature pixel, row-major, in [0, 1].
    pub mask: &'a [f32],
}

fn check(pairs: &[ImprintPair]) -> Result<usize, ImprintError> {
    let first = pairs.first().ok_or(ImprintError::NoPairs)?;
    let dim = first.features.dim();
    for (i, p) in pairs.iter().enumerate() {
        if p.features.dim() != dim {
            return Err(ImprintError::DimMismatch { pair: i, expected: dim, found: p.features.dim() });
        }
        let pixels = (p.features.width() * p.features.height()) as usize;
        if p.mask.len() != pixels {
            return Err(ImprintError::MaskSize { pair: i, len: p.mask.len(), pixels });
        }
        if let Some(j) = p.mask.iter().position(|m| !(m.is_finite() && (0.0..=1.0).contains(m))) {
            return Err(ImprintError::BadMask { pair: i, pixel: j, value: p.mask[j] });
        }
    }
    Ok(dim)
}

/// `Σ weight(x) M x / Σ M` in f64 (sums over ~10^4 pixels).
fn pool(pairs: &[ImprintPair], dim: usize, weight: impl Fn(&[f32]) -> f64) -> Result<Vec<f64>, ImprintError> {
    let mut sum = vec![0.0f64; dim];
    let mut mass = 0.0f64;
    for p in pairs {
        for (x, &m) in p.features.pixels().zip(p.mask) {
            if m == 0.0 {
                continue;
            }
            let w = f64::from(m) * weight(x);
            mass += f64::from(m);
            for (s, v) in sum.iter_mut().zip(x) {
                *s += w * f64::from(*v);
            }
        }
    }
    if mass <= 0.0 {
        return Err(ImprintError::EmptyMask(mass));
    }
    Ok(sum.into_iter().map(|s| s / mass).collect())
}

/// `x_MAP`, not normalised.
pub fn masked_average(pairs: &[ImprintPair]) -> Result<Vec<f64>, ImprintError> {
    let dim = check(pairs)?;
    pool(pairs, dim, |_| 1.0)
}

/// `x_RAP`, not normalised.
pub fn robust_average(pairs: &[ImprintPair]) -> Result<Vec<f64>, ImprintError> {
    let dim = check(pairs)?;
    let mean = pool(pairs, dim, |_| 1.0)?;
    pool(pairs, dim, |x| x.iter().zip(&mean).map(|(a, b)| f64::from(*a) * b).sum::<f64>().max(0.0))
}

/// The new row: the pooled vector of `method`, L2-normalised.
pub fn imprint(method: ImprintMethod, pairs: &[ImprintPair]) -> Result<Vec<f32>, ImprintError> {
    let pooled = match method {
        ImprintMethod::Map => masked_average(pairs)?,
        ImprintMethod::Rap => robust_average(pairs)?,
    };
    let norm = pooled.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm < 1e-12 {
        return Err(ImprintError::ZeroWeight(method.name()));
    }
    Ok(pooled.iter().map(|v| (v / norm) as f32).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fm(vectors: &[[f32; 2]]) -> FeatureMap {
        FeatureMap::new(vectors.len() as u32, 1, 2, vectors.iter().flatten().copied().collect()).unwrap()
    }

    #[test]
    fn map_and_rap_by_hand() {
        // Three masked pixels: two along +x, one along +y; one unmasked along -x.
        let f = fm(&[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]);
        let mask = [1.0, 1.0, 1.0, 0.0];
        let pairs = [ImprintPair { features: &f, mask: &mask }];
        // x_MAP = (2/3, 1/3).
        let m = masked_average(&pairs).unwrap();
        assert!((m[0] - 2.0 / 3.0).abs() < 1e-12 && (m[1] - 1.0 / 3.0).abs() < 1e-12);
        // v = (2/3, 2/3, 1/3); x_RAP = ((2/3 + 2/3), 1/3) / 3 = (4/9, 1/9).
        let r = robust_average(&pairs).unwrap();
        assert!((r[0] - 4.0 / 9.0).abs() < 1e-12 && (r[1] - 1.0 / 9.0).abs() < 1e-12);
        let w = imprint(ImprintMethod::Rap, &pairs).unwrap();
        let n = (16.0f32 + 1.0).sqrt();
        assert!((w[0] - 4.0 / n).abs() < 1e-6 && (w[1] - 1.0 / n).abs() < 1e-6);
        // RAP leans further towards the majority than MAP.
        let wm = imprint(ImprintMethod::Map, &pairs).unwrap();
        assert!(w[0] > wm[0]);
    }

    #[test]
    fn rap_ignores_features_opposite_the_mean_and_weights_partial_coverage() {
        // A spilled pixel opposite the mean gets v = 0 and adds only mass.
        let f = fm(&[[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]);
        let mask = [1.0, 0.5, 0.5];
        let pairs = [ImprintPair { features: &f, mask: &mask }];
        // mass 2; x_MAP = (1 + 0.5 - 0.5) / 2 = 0.5; v = (0.5, 0.5, 0).
        let r = robust_average(&pairs).unwrap();
        assert!((r[0] - (0.5 + 0.25) / 2.0).abs() < 1e-12);
        assert_eq!(r[1], 0.0);
    }

    #[test]
    fn pairs_pool_together() {
        let a = fm(&[[1.0, 0.0]]);
        let b = fm(&[[0.0, 1.0]]);
        let pairs = [ImprintPair { features: &a, mask: &[1.0] }, ImprintPair { features: &b, mask: &[1.0] }];
        let w = imprint(ImprintMethod::Map, &pairs).unwrap();
        assert!((w[0] - w[1]).abs() < 1e-7);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let f = fm(&[[1.0, 0.0], [0.0, 1.0]]);
        assert_eq!(imprint(ImprintMethod::Rap, &[]), Err(ImprintError::NoPairs));
        let empty = [ImprintPair { features: &f, mask: &[0.0, 0.0] }];
        assert!(matches!(imprint(ImprintMethod::Rap, &empty), Err(ImprintError::EmptyMask(_))));
        let short = [ImprintPair { features: &f, mask: &[1.0] }];
        assert!(matches!(imprint(ImprintMethod::Map, &short), Err(ImprintError::MaskSize { .. })));
        let nan = [ImprintPair { features: &f, mask: &[f32::NAN, 1.0] }];
        assert!(matches!(imprint(ImprintMethod::Map, &nan), Err(ImprintError::BadMask { .. })));
        let g = FeatureMap::new(1, 1, 3, vec![1.0, 0.0, 0.0]).unwrap();
        let mixed = [ImprintPair { features: &f, mask: &[1.0, 0.0] }, ImprintPair { features: &g, mask: &[1.0] }];
        assert!(matches!(imprint(ImprintMethod::Map, &mixed), Err(ImprintError::DimMismatch { .. })));
        // Opposite features cancel: the mean is zero, so is every v.
        let o = fm(&[[1.0, 0.0], [-1.0, 0.0]]);
        let cancel = [ImprintPair { features: &o, mask: &[1.0, 1.0] }];
        assert_eq!(imprint(ImprintMethod::Rap, &cancel), Err(ImprintError::ZeroWeight("WI-RAP")));
        assert_eq!(imprint(ImprintMethod::Map, &cancel), Err(ImprintError::ZeroWeight("WI-MAP")));
    }
}
