//! The cosine classifier head: class scores `s · w_j · x` over L2-normalised
//! rows `w_j` and features `x`.
//!
//! Each row maps to a base class. Training gives one row per base class;
//! imprinting appends rows that map to `plant`. Class probabilities are the
//! softmax over *rows*, and a class gets the mass of all its rows, so an
//! imprinted row that wins a pixel makes that pixel `plant`.
//!
//! A row may carry a `min_cos`: it only takes part where `w · x` reaches it.
//! The safety guard uses this to narrow an imprinted row that would
//! otherwise claim real obstacles.
//!
//! A row may also carry a `traversability`. A pixel's traversability is the
//! expectation over rows: rows with one contribute `p(row) · t(row)`, the
//! rest `p(row) · t_network`. The network's traversability head has never
//! seen the plants an imprinted row stands for, so without this a touched
//! plant would become "plant, not traversable" and stay lethal.
//!
//! Head files are JSON (`training/export.py` writes the base head):
//! `{"dim": D, "scale": s, "rows": [{"class": "plant", "origin": "base", "weight": [..]}, ..]}`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::frame::{FrameError, NUM_CLASSES, SemanticClass, SemanticImage};
use crate::scene_model::SceneOutput;

/// What is wrong with a head or its file.
#[derive(Debug, thiserror::Error)]
pub enum HeadError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a head file.
    #[error("{path}: not a cosine head file: {message}")]
    Parse {
        /// The file.
        path: String,
        /// What the parser said.
        message: String,
    },
    /// A value is out of range.
    #[error("cosine head: {0}")]
    Invalid(String),
    /// Features and head disagree on D.
    #[error("feature dimension {found} does not match the head's {expected}")]
    DimMismatch {
        /// The head's D.
        expected: usize,
        /// The features' D.
        found: usize,
    },
    /// The semantic image could not be built.
    #[error(transparent)]
    Frame(#[from] FrameError),
}

/// Where a row came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RowOrigin {
    /// Pre-trained.
    Base,
    /// Added by weight imprinting.
    Imprinted,
}

/// One class weight vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadRow {
    /// The base class this row votes for.
    pub class: SemanticClass,
    /// Pre-trained or imprinted.
    pub origin: RowOrigin,
    /// The weight, L2-normalised on construction and load.
    pub weight: Vec<f32>,
    /// The row only takes part where `w · x >= min_cos`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_cos: Option<f32>,
    /// The row only takes part where `w · x` beats every base row of
    /// another class by this much: an imprinted row claims only what looks
    /// more like it than like anything the base head knows to be otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_margin: Option<f32>,
    /// Traversability of what this row stands for (see the module docs).
    /// Imprinted rows carry it: a person touched those plants to show that
    /// the robot may push through them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub traversability: Option<f32>,
    /// Free text: how and when the row was made.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub note: String,
}

impl HeadRow {
    /// A row with no threshold, margin, traversability or note.
    pub fn new(class: SemanticClass, origin: RowOrigin, weight: Vec<f32>) -> Self {
        Self { class, origin, weight, min_cos: None, min_margin: None, traversability: None, note: String::new() }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct HeadFile {
    dim: usize,
    scale: f32,
    rows: Vec<HeadRow>,
}

/// The classifier over normalised features.
#[derive(Debug, Clone, PartialEq)]
pub struct CosineHead {
    dim: usize,
    scale: f32,
    rows: Vec<HeadRow>,
}

/// The head's verdict on one feature vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelPrediction {
    /// Probability per base class.
    pub probs: [f32; NUM_CLASSES],
    /// Index of the winning row.
    pub row: usize,
    /// Probability mass of the rows that carry a traversability.
    pub traversability_mass: f32,
    /// `Σ p(row) · traversability(row)` over those rows.
    pub traversability_sum: f32,
}

/// The most rows a head may have: every pixel of every frame compares its
/// features with each, so a head must stay small.
pub const MAX_ROWS: usize = 4096;

/// The largest feature dimension a head may have.
pub const MAX_DIM: usize = 4096;

fn normalised(weight: &[f32]) -> Result<Vec<f32>, HeadError> {
    if weight.iter().any(|v| !v.is_finite()) {
        return Err(HeadError::Invalid("a row has a non-finite weight".into()));
    }
    // In f64: squares of weights near f32's range overflow f32 to infinity
    // (every row would become zero) or underflow it to zero.
    let norm = weight.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>().sqrt();
    if norm < 1e-30 {
        return Err(HeadError::Invalid("a row has zero weight".into()));
    }
    Ok(weight.iter().map(|&v| (f64::from(v) / norm) as f32).collect())
}

fn best_other_than(best: &[f32; NUM_CLASSES], class: SemanticClass) -> f32 {
    (0..NUM_CLASSES).filter(|&k| k != class as usize).map(|k| best[k]).fold(f32::NEG_INFINITY, f32::max)
}

/// Dot product of two equally long slices.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The cosine of two unit vectors: their dot product, which rounding can
/// push just past ±1, kept in [-1, 1] (a threshold taken from it must be
/// a valid `min_cos`).
pub fn cosine(a: &[f32], b: &[f32]) -> f32 {
    dot(a, b).clamp(-1.0, 1.0)
}

impl PixelPrediction {
    /// The most probable class (ties go to the lower channel).
    pub fn class(&self) -> SemanticClass {
        SemanticClass::most_probable(&self.probs)
    }

    /// Whether plant is the most probable class (ties go to plant).
    pub fn is_plant(&self) -> bool {
        let p = self.probs;
        p[0] >= p[1] && p[0] >= p[2]
    }
}

impl CosineHead {
    /// A head with `scale` and base rows; every base class needs a row.
    pub fn new(dim: usize, scale: f32, rows: Vec<HeadRow>) -> Result<Self, HeadError> {
        if dim == 0 || dim > MAX_DIM {
            return Err(HeadError::Invalid(format!("dim {dim} must be in 1..={MAX_DIM}")));
        }
        if rows.len() > MAX_ROWS {
            return Err(HeadError::Invalid(format!("{} rows: at most {MAX_ROWS}", rows.len())));
        }
        if !(scale.is_finite() && scale > 0.0) {
            return Err(HeadError::Invalid(format!("scale {scale} must be finite and > 0")));
        }
        let mut head = Self { dim, scale, rows: Vec::with_capacity(rows.len()) };
        for row in rows {
            head.push_row(row)?;
        }
        if let Some(c) = SemanticClass::ALL.iter().find(|c| !head.rows.iter().any(|r| r.class == **c)) {
            return Err(HeadError::Invalid(format!("no row for class {}", c.name())));
        }
        Ok(head)
    }

    /// Reads a head file.
    pub fn load(path: &Path) -> Result<Self, HeadError> {
        let p = path.display().to_string();
        let text = crate::input_file::read_text(path).map_err(|source| HeadError::Io { path: p.clone(), source })?;
        let file: HeadFile = serde_json::from_str(&text).map_err(|e| HeadError::Parse {
            path: p.clone(),
            message: crate::input_file::short_message(&e.to_string()),
        })?;
        Self::new(file.dim, file.scale, file.rows).map_err(|e| match e {
            HeadError::Invalid(m) => HeadError::Parse { path: p, message: m },
            e => e,
        })
    }

    /// Writes the head file atomically (a temp file, then a rename).
    pub fn save(&self, path: &Path) -> Result<(), HeadError> {
        let file = HeadFile { dim: self.dim, scale: self.scale, rows: self.rows.clone() };
        let text = serde_json::to_string_pretty(&file).map_err(|e| HeadError::Invalid(e.to_string()))?;
        crate::atomic_file::write_atomically(path, text.as_bytes())
            .map_err(|source| HeadError::Io { path: path.display().to_string(), source })
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The scale s.
    pub fn scale(&self) -> f32 {
        self.scale
    }

    /// All rows, base rows first.
    pub fn rows(&self) -> &[HeadRow] {
        &self.rows
    }

    /// Appends a row (normalising its weight); returns its index.
    pub fn push_row(&mut self, mut row: HeadRow) -> Result<usize, HeadError> {
        if self.rows.len() >= MAX_ROWS {
            return Err(HeadError::Invalid(format!("the head has {MAX_ROWS} rows already: no more fit")));
        }
        if row.weight.len() != self.dim {
            return Err(HeadError::DimMismatch { expected: self.dim, found: row.weight.len() });
        }
        if let Some(t) = row.traversability
            && !(t.is_finite() && (0.0..=1.0).contains(&t))
        {
            return Err(HeadError::Invalid(format!("traversability {t} must lie in [0, 1]")));
        }
        if let Some(m) = row.min_margin {
            if row.origin == RowOrigin::Base {
                return Err(HeadError::Invalid("a base row cannot have min_margin".into()));
            }
            if !(m.is_finite() && (0.0..=2.0).contains(&m)) {
                return Err(HeadError::Invalid(format!("min_margin {m} must lie in [0, 2]")));
            }
        }
        if let Some(t) = row.min_cos {
            // Base rows always take part, so every pixel has a distribution.
            if row.origin == RowOrigin::Base {
                return Err(HeadError::Invalid("a base row cannot have min_cos".into()));
            }
            if !(t.is_finite() && (-1.0..=1.0).contains(&t)) {
                return Err(HeadError::Invalid(format!("min_cos {t} must lie in [-1, 1]")));
            }
        }
        row.weight = normalised(&row.weight)?;
        self.rows.push(row);
        Ok(self.rows.len() - 1)
    }

    /// Removes the last imprinted row (undo); base rows are never removed.
    pub fn pop_imprinted(&mut self) -> Option<HeadRow> {
        if self.rows.last()?.origin == RowOrigin::Imprinted { self.rows.pop() } else { None }
    }

    /// Number of imprinted rows.
    pub fn imprinted_rows(&self) -> usize {
        self.rows.iter().filter(|r| r.origin == RowOrigin::Imprinted).count()
    }

    /// Class probabilities and the winning row for one L2-normalised
    /// feature vector of length D, as a [`FeatureMap`](crate::scene_model::FeatureMap)
    /// holds them (the caller checks D; see [`CosineHead::check_dim`]).
    pub fn predict(&self, x: &[f32]) -> PixelPrediction {
        self.predict_where(x, |_| true)
    }

    /// [`predict`](Self::predict) with only the imprinted rows `speaks`
    /// admits (by row index) taking part; base rows always do, so every
    /// pixel keeps a distribution.
    pub fn predict_where(&self, x: &[f32], speaks: impl Fn(usize) -> bool) -> PixelPrediction {
        // Two passes (max, then sum of exponentials) keep the softmax stable
        // without a buffer; the rows are few and D is small.
        let base_best = if self.rows.iter().any(|r| r.min_margin.is_some()) {
            self.base_best(x)
        } else {
            [f32::NEG_INFINITY; NUM_CLASSES]
        };
        let logit = |i: usize, row: &HeadRow| {
            if row.origin == RowOrigin::Imprinted && !speaks(i) {
                return None;
            }
            let c = dot(&row.weight, x);
            let rival = |m: f32| best_other_than(&base_best, row.class) + m;
            if row.min_cos.is_some_and(|t| c < t) || row.min_margin.is_some_and(|m| c < rival(m)) {
                None
            } else {
                Some(self.scale * c)
            }
        };
        let mut best = (f32::NEG_INFINITY, 0);
        for (i, row) in self.rows.iter().enumerate() {
            if let Some(l) = logit(i, row)
                && l > best.0
            {
                best = (l, i);
            }
        }
        let mut probs = [0.0f32; NUM_CLASSES];
        let (mut total, mut t_mass, mut t_sum) = (0.0, 0.0, 0.0);
        for (i, row) in self.rows.iter().enumerate() {
            if let Some(l) = logit(i, row) {
                let e = (l - best.0).exp();
                probs[row.class as usize] += e;
                total += e;
                if let Some(t) = row.traversability {
                    t_mass += e;
                    t_sum += e * t;
                }
            }
        }
        for p in &mut probs {
            *p /= total;
        }
        PixelPrediction { probs, row: best.1, traversability_mass: t_mass / total, traversability_sum: t_sum / total }
    }

    /// Per class, the highest cosine of its base rows to `x`.
    pub fn base_best(&self, x: &[f32]) -> [f32; NUM_CLASSES] {
        let mut best = [f32::NEG_INFINITY; NUM_CLASSES];
        for row in self.rows.iter().filter(|r| r.origin == RowOrigin::Base) {
            let b = &mut best[row.class as usize];
            *b = b.max(dot(&row.weight, x));
        }
        best
    }

    /// The highest cosine to `x` of a base row of another class than
    /// `class`: what `x` looks like besides it.
    pub fn rival_cos(&self, x: &[f32], class: SemanticClass) -> f32 {
        best_other_than(&self.base_best(x), class)
    }

    /// Errors unless features of dimension `dim` fit this head.
    pub fn check_dim(&self, dim: usize) -> Result<(), HeadError> {
        if dim == self.dim { Ok(()) } else { Err(HeadError::DimMismatch { expected: self.dim, found: dim }) }
    }

    /// The semantic image (at feature resolution) of a model output.
    pub fn semantic_image(&self, out: &SceneOutput) -> Result<SemanticImage, HeadError> {
        self.semantic_image_where(out, |_, _| true)
    }

    /// [`semantic_image`](Self::semantic_image) with imprinted row `r`
    /// taking part at feature pixel `i` only where `speaks(i, r)`.
    pub fn semantic_image_where(
        &self,
        out: &SceneOutput,
        speaks: impl Fn(usize, usize) -> bool,
    ) -> Result<SemanticImage, HeadError> {
        self.check_dim(out.features.dim())?;
        let mut traversability = out.traversability.clone();
        let probs = out
            .features
            .pixels()
            .zip(&mut traversability)
            .enumerate()
            .map(|(i, (x, t))| {
                let p = self.predict_where(x, |r| speaks(i, r));
                *t = (1.0 - p.traversability_mass) * *t + p.traversability_sum;
                p.probs
            })
            .collect();
        Ok(SemanticImage::new(out.features.width(), out.features.height(), probs, traversability)?)
    }

    /// The winning row per feature pixel (imprinted rows have their own index).
    pub fn winning_rows(&self, out: &SceneOutput) -> Result<Vec<u16>, HeadError> {
        self.winning_rows_where(out, |_, _| true)
    }

    /// [`winning_rows`](Self::winning_rows) with imprinted rows taking part
    /// as in [`semantic_image_where`](Self::semantic_image_where).
    pub fn winning_rows_where(
        &self,
        out: &SceneOutput,
        speaks: impl Fn(usize, usize) -> bool,
    ) -> Result<Vec<u16>, HeadError> {
        self.check_dim(out.features.dim())?;
        Ok(out.features.pixels().enumerate().map(|(i, x)| self.predict_where(x, |r| speaks(i, r)).row as u16).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene_model::FeatureMap;

    #[test]
    fn a_unit_vector_with_itself_has_a_cosine_of_at_most_one() {
        // Rounding gives this vector (≈ 0.056, 0.751, 0.652, 0.089) a dot
        // product with its normalised self of 1 + 1 ulp.
        let x = [0x3d66_4dcf_u32, 0x3f40_2b30, 0x3f26_fddc, 0x3db5_566d].map(f32::from_bits);
        let w = normalised(&x).unwrap();
        assert!(dot(&w, &x) > 1.0, "the case this test is for");
        assert_eq!(cosine(&w, &x), 1.0);
        let mut r = HeadRow::new(SemanticClass::Plant, RowOrigin::Imprinted, w.clone());
        r.min_cos = Some(cosine(&w, &x));
        crate::synthetic::toy_head().push_row(r).unwrap();
    }

    fn row(class: SemanticClass, weight: Vec<f32>) -> HeadRow {
        HeadRow::new(class, RowOrigin::Base, weight)
    }

    fn base() -> CosineHead {
        CosineHead::new(
            3,
            10.0,
            vec![
                row(SemanticClass::Plant, vec![2.0, 0.0, 0.0]),
                row(SemanticClass::ArtificialObject, vec![0.0, 1.0, 0.0]),
                row(SemanticClass::Ground, vec![0.0, 0.0, 1.0]),
            ],
        )
        .unwrap()
    }

    #[test]
    fn probabilities_are_the_softmax_of_scaled_cosines() {
        let head = base();
        let p = head.predict(&[0.0, 1.0, 0.0]);
        // logits 0, 10, 0 -> e^10 / (e^10 + 2)
        let e = 10f32.exp();
        assert!((p.probs[1] - e / (e + 2.0)).abs() < 1e-6);
        assert!((p.probs[0] - 1.0 / (e + 2.0)).abs() < 1e-6);
        assert_eq!(p.row, 1);
        assert!((p.probs.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn an_imprinted_row_votes_for_plant() {
        let mut head = base();
        let mut r = row(SemanticClass::Plant, vec![0.0, 1.0, 1.0]);
        r.origin = RowOrigin::Imprinted;
        head.push_row(r).unwrap();
        let x = [0.0, std::f32::consts::FRAC_1_SQRT_2, std::f32::consts::FRAC_1_SQRT_2];
        let p = head.predict(&x);
        assert_eq!(p.row, 3);
        // logits: plant 0, artificial 7.07, ground 7.07, imprinted 10.
        let l = [0.0f32, 10.0 * x[1], 10.0 * x[2], 10.0];
        let total: f32 = l.iter().map(|v| v.exp()).sum();
        assert!((p.probs[0] - (l[0].exp() + l[3].exp()) / total).abs() < 1e-6);
        assert_eq!(head.imprinted_rows(), 1);
        assert!(head.pop_imprinted().is_some());
        assert!(head.pop_imprinted().is_none(), "base rows are never undone");
        assert_eq!(head.rows().len(), 3);
    }

    #[test]
    fn min_cos_keeps_a_row_out_below_its_threshold() {
        let mut head = base();
        let mut r = row(SemanticClass::Plant, vec![0.0, 1.0, 1.0]);
        r.min_cos = Some(0.98);
        assert!(head.push_row(r.clone()).is_err(), "a base row cannot have min_cos");
        r.origin = RowOrigin::Imprinted;
        head.push_row(r).unwrap();
        let x = [0.0, 0.6, 0.8]; // cos with the row = 0.9899, above it
        assert_eq!(head.predict(&x).row, 3);
        let x = [0.0, 1.0, 0.0]; // cos 0.707 < 0.98: the row stays out
        assert_eq!(head.predict(&x).row, 1);
    }

    #[test]
    fn save_and_load_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("head.json");
        let mut head = base();
        let mut r = row(SemanticClass::Plant, vec![0.3, 0.4, 0.0]);
        r.origin = RowOrigin::Imprinted;
        r.min_cos = Some(0.5);
        r.note = "wi-rap".into();
        head.push_row(r).unwrap();
        head.save(&path).unwrap();
        assert_eq!(CosineHead::load(&path).unwrap(), head);
    }

    #[test]
    fn bad_heads_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("head.json");
        for (text, want) in [
            ("not json", "not a cosine head"),
            (r#"{"dim": 2, "scale": 1, "rows": [], "x": 1}"#, "unknown field"),
            (r#"{"dim": 2, "scale": -1, "rows": []}"#, "scale"),
            (r#"{"dim": 2, "scale": 1, "rows": [{"class": "plant", "origin": "base", "weight": [1]}]}"#, "dimension"),
            (r#"{"dim": 1, "scale": 1, "rows": [{"class": "plant", "origin": "base", "weight": [0]}]}"#, "zero"),
            (r#"{"dim": 1, "scale": 1, "rows": [{"class": "plant", "origin": "base", "weight": [1]}]}"#, "no row"),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = CosineHead::load(&path).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
        assert!(matches!(CosineHead::load(&dir.path().join("missing.json")), Err(HeadError::Io { .. })));
    }

    #[test]
    fn semantic_image_checks_the_dimension() {
        let head = base();
        let f = FeatureMap::new(1, 1, 2, vec![1.0, 0.0]).unwrap();
        let out = SceneOutput::new(f, vec![0.5]).unwrap();
        assert!(matches!(head.semantic_image(&out), Err(HeadError::DimMismatch { expected: 3, found: 2 })));
        let f = FeatureMap::new(1, 1, 3, vec![0.0, 0.0, 1.0]).unwrap();
        let img = head.semantic_image(&SceneOutput::new(f, vec![0.5]).unwrap()).unwrap();
        assert!(img.class_probs(0, 0)[2] > 0.99);
    }

    #[test]
    fn a_row_with_a_margin_takes_part_only_where_it_beats_the_other_classes() {
        let imprinted = |min_margin| HeadRow {
            origin: RowOrigin::Imprinted,
            min_margin,
            ..row(SemanticClass::Plant, vec![1.0, 1.0, 0.0])
        };
        let (mut tight, mut loose) = (base(), base());
        tight.push_row(imprinted(Some(0.1))).unwrap();
        loose.push_row(imprinted(None)).unwrap();
        // The row beats the artificial row by 0.056 only: it wins without a margin, not with 0.1.
        let near = [0.45, 0.893, 0.0];
        assert!(loose.predict(&near).is_plant());
        assert!(!tight.predict(&near).is_plant());
        // By 0.39: plant either way.
        let far = [0.8, 0.6, 0.0];
        assert!(tight.predict(&far).is_plant() && tight.predict(&far).row == 3);
        let bad = HeadRow { min_margin: Some(0.1), ..row(SemanticClass::Plant, vec![1.0, 0.0, 0.0]) };
        assert!(CosineHead::new(3, 10.0, vec![bad]).is_err(), "a base row cannot have a margin");
    }
}
