//! The seed paper's comparison on simulator data (issue 6): Before, WI-MAP
//! and WI-RAP through the library's own path (ONNX Runtime → features →
//! [`CosineHead`] → [`training_mask`] → [`imprint`] → a new head row),
//! against MD, whole-network fine-tuning with distillation
//! (`training/md_baseline.py`, JAX), on the evaluation set of
//! [`plantnav_sim::evaluation`]; plus imprinting's cost against MD's and
//! a sweep over the ArcFace margin of the pre-trained model.
//!
//! [`evaluate`] computes everything and [`write_report`] writes
//! `docs/EVALUATION.md` and its plot from the results alone, so the report
//! holds no hand-edited number. `cargo run --release -p plantnav-eval
//! --example evaluate` runs both.

use plantnav::stats::median;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use plantnav::frame::{NUM_CLASSES, SemanticClass};
use plantnav::head::dot;
use plantnav::head::{CosineHead, HeadRow, RowOrigin};
use plantnav::imprint::{ImprintMethod, ImprintPair, imprint, masked_average};
use plantnav::refine::{MaskMode, RefineConfig, training_mask};
use plantnav::scene_model::{RgbImage, SceneModel, SceneOutput};
use plantnav::touch::coverage;
use plantnav_sim::Part;
use plantnav_sim::evaluation::{EvalSet, EvalSetConfig, TestFrame, mask_plant_share};
use serde::{Deserialize, Serialize};

use plantnav_ort::{OrtConfig, OrtSceneModel, STRIDE};

use crate::metrics::{ClassScores, ConfusionMatrix, upsample_nearest};

pub mod metrics;
mod report;

pub use report::write_report;

/// One pre-trained model of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelEntry {
    /// Its ArcFace margin m.
    pub margin: f64,
    /// The ONNX file.
    pub onnx: PathBuf,
    /// Its head file.
    pub head: PathBuf,
}

impl ModelEntry {
    /// `DIR/plantnav_scene.onnx` and `DIR/plantnav_scene.head.json`.
    pub fn in_dir(margin: f64, dir: &Path) -> Self {
        Self { margin, onnx: dir.join("plantnav_scene.onnx"), head: dir.join("plantnav_scene.head.json") }
    }

    /// The repository's model for `margin`: the shipped one in `models/`
    /// for m = 0.1, the sweep's in `models/sweep/m<m>/` otherwise.
    pub fn for_margin(margin: f64) -> Self {
        let models = repo_dir().join("models");
        if (margin - 0.1).abs() < 1e-9 {
            Self::in_dir(margin, &models)
        } else {
            Self::in_dir(margin, &models.join(format!("sweep/m{margin:.1}")))
        }
    }
}

fn repo_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The Python for MD and the plot: `$PLANTNAV_PYTHON`, else the
/// `target/python` environment `cargo xtask setup` makes, else `python3`.
pub fn default_python() -> PathBuf {
    if let Some(p) = std::env::var_os("PLANTNAV_PYTHON") {
        return p.into();
    }
    let venv = repo_dir().join("target/python/bin/python");
    if venv.is_file() { venv } else { "python3".into() }
}

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// The evaluation set.
    pub set: EvalSetConfig,
    /// The models, one per margin; the one with `main_margin` gives the
    /// tables of methods and the cost.
    pub models: Vec<ModelEntry>,
    /// Margin of the main model (the shipped one, 0.1).
    pub main_margin: f64,
    /// Working folder: the set as PNG files for the Python side, the MD
    /// results, `results.json`.
    pub work_dir: PathBuf,
    /// Python with JAX for MD (`None` skips MD and the cost comparison).
    pub python: Option<PathBuf>,
    /// MD epochs (15 as in the paper).
    pub md_epochs: usize,
    /// Repeats of the timed imprint (the median is reported).
    pub cost_repeats: usize,
    /// ONNX Runtime intra-op threads.
    pub threads: usize,
}

/// Why the evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The set could not be made.
    #[error("evaluation set: {0}")]
    Set(#[from] plantnav_sim::SimError),
    /// A model or head could not be loaded or run.
    #[error("model {path}: {message}")]
    Model {
        /// Which file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// Imprinting or a metric failed.
    #[error("{0}")]
    Method(String),
    /// A file could not be written or read.
    #[error("{path}: {message}")]
    Io {
        /// Which file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The MD baseline failed.
    #[error("MD baseline (training/md_baseline.py): {0}")]
    Md(String),
    /// The options do not make sense.
    #[error("options: {0}")]
    Options(String),
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Io { path: path.display().to_string(), message: e.to_string() }
}

/// Scores of one method under one mask condition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Imprinted {
    /// WI-MAP.
    pub map: ClassScores,
    /// WI-RAP.
    pub rap: ClassScores,
}

/// One model's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelResult {
    /// Its margin.
    pub margin: f64,
    /// The base head.
    pub before: ClassScores,
    /// Imprinted from the noisy masks.
    pub noisy: Imprinted,
    /// Imprinted from the clean masks.
    pub clean: Imprinted,
    /// Training-mask weight (feature pixels) per condition, noisy then clean.
    pub training_weight: [f64; 2],
    /// Share of the pooled weight that lies on pixels ground truth does
    /// not call plant, noisy masks: WI-MAP, then WI-RAP.
    pub spill_weight: [f64; 2],
    /// WI-RAP, noisy masks, with each pixel's class taken from its single
    /// winning row (the paper's rule with one row per class) instead of the
    /// most probable class (the library's rule: each class sums its rows).
    pub rap_by_row: ClassScores,
    /// Which kinds of real obstacle each head calls plant, on the collateral frames.
    pub collateral: Collateral,
}

/// Per kind of real obstacle (`Part::name`), the share of its pixels a
/// head calls plant on the collateral frames.
pub type PartShares = std::collections::BTreeMap<String, f64>;

/// [`PartShares`] of the base head and of the imprinted ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Collateral {
    /// Pixels of each kind over all collateral frames.
    pub pixels: std::collections::BTreeMap<String, u64>,
    /// The base head.
    pub before: PartShares,
    /// Imprinted from the noisy masks: WI-MAP, then WI-RAP.
    pub noisy: [PartShares; 2],
    /// Imprinted from the clean masks: WI-MAP, then WI-RAP.
    pub clean: [PartShares; 2],
}

/// One MD epoch, as `md_baseline.py` reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MdEpoch {
    /// 0 = before fine-tuning.
    pub epoch: usize,
    /// Its scores.
    pub scores: ClassScores,
}

/// MD under one mask condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MdRun {
    /// Every epoch, 0 first.
    pub epochs: Vec<MdEpoch>,
    /// The best epoch by mIoU (≥ 1).
    pub best_epoch: usize,
    /// Fine-tuning wall time of all epochs, seconds (evaluation excluded,
    /// compilation included).
    pub train_s: f64,
    /// The first step, which includes XLA's compilation, seconds.
    pub first_step_s: f64,
    /// Median time of the other steps, seconds.
    pub step_s: f64,
    /// Peak resident memory during fine-tuning minus that before it, MB.
    pub rss_growth_mb: f64,
    /// Peak resident memory of the process, MB.
    pub peak_rss_mb: f64,
}

impl MdRun {
    /// The best epoch's scores.
    pub fn best(&self) -> Option<&ClassScores> {
        self.epochs.iter().find(|e| e.epoch == self.best_epoch).map(|e| &e.scores)
    }
}

/// What `md_baseline.py` writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MdResult {
    /// From the noisy masks.
    pub noisy: MdRun,
    /// From the clean masks.
    pub clean: MdRun,
    /// Library versions and settings, for the report.
    pub settings: serde_json::Value,
}

/// Imprinting's cost on the main model, measured in this process.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImprintCost {
    /// Median wall time from the support images to the new row (forward
    /// passes, training masks, WI-RAP), milliseconds.
    pub with_inference_ms: f64,
    /// Median wall time of WI-RAP alone from cached features, milliseconds.
    pub imprint_ms: f64,
    /// Peak resident memory during the timed runs minus that before, MB
    /// (ONNX Runtime reuses its warm arena, so this can be near 0).
    pub rss_growth_mb: f64,
    /// Bytes the step holds: the support images' features and
    /// traversability, the masks and the new row, MB.
    pub held_mb: f64,
    /// Peak resident memory of the process, MB.
    pub peak_rss_mb: f64,
}

impl ImprintCost {
    /// The memory figure compared with MD's: the larger of the measured
    /// growth and the bytes held, MB.
    pub fn memory_mb(&self) -> f64 {
        self.rss_growth_mb.max(self.held_mb)
    }
}

/// Statistics of the support masks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MaskStats {
    /// Mean pixels per noisy mask.
    pub noisy_pixels: f64,
    /// Share of noisy-mask pixels that are plant.
    pub noisy_plant_share: f64,
    /// Mean pixels per clean mask.
    pub clean_pixels: f64,
}

/// Everything the report is written from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalResults {
    /// The set's configuration.
    pub set: EvalSetConfig,
    /// Its support masks.
    pub masks: MaskStats,
    /// Ground-truth pixels per class over the test frames.
    pub test_pixels: [u64; NUM_CLASSES],
    /// Every model, by margin.
    pub models: Vec<ModelResult>,
    /// The main model's margin.
    pub main_margin: f64,
    /// MD on the main model (when Python ran).
    pub md: Option<MdResult>,
    /// WI-RAP's cost on the main model.
    pub cost: ImprintCost,
    /// Machine and thread count, for the report.
    pub machine: String,
}

impl EvalResults {
    /// The main model's results.
    pub fn main(&self) -> Option<&ModelResult> {
        self.models.iter().find(|m| (m.margin - self.main_margin).abs() < 1e-9)
    }
}

/// Resident memory of this process, bytes (Linux `/proc/self/statm`; 0 elsewhere).
fn rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1).and_then(|p| p.parse::<u64>().ok()))
        .map_or(0, |pages| pages * 4096)
}

/// Peak resident memory of this process so far, bytes (`VmHWM`).
fn peak_rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|kb| kb.parse::<u64>().ok()))
        })
        .map_or(0, |kb| kb * 1024)
}

/// Runs `f` while a thread samples resident memory every millisecond;
/// returns `f`'s value and the peak growth over the resident memory before.
fn with_rss_growth<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = rss_bytes();
    let stop = Arc::new(AtomicBool::new(false));
    let sampler = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut peak = 0u64;
            while !stop.load(Ordering::Relaxed) {
                peak = peak.max(rss_bytes());
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            peak.max(rss_bytes())
        })
    };
    let value = f();
    stop.store(true, Ordering::Relaxed);
    let peak = sampler.join().unwrap_or(before);
    (value, peak.saturating_sub(before))
}

fn rgb_image(set: &EvalSet, rgb: &[[u8; 3]]) -> Result<RgbImage, EvalError> {
    RgbImage::new(set.width, set.height, rgb.to_vec()).map_err(|e| EvalError::Method(e.to_string()))
}

/// The most probable class per feature pixel (what the library fuses).
fn classes(head: &CosineHead, out: &SceneOutput) -> Vec<u8> {
    out.features.pixels().map(|x| head.predict(x).class() as u8).collect()
}

/// The class of each feature pixel's winning row.
fn classes_by_row(head: &CosineHead, out: &SceneOutput) -> Vec<u8> {
    out.features.pixels().map(|x| head.rows()[head.predict(x).row].class as u8).collect()
}

/// Scores of `head` on the test frames (their outputs in `outs`).
fn score(head: &CosineHead, outs: &[SceneOutput], set: &EvalSet) -> Result<ClassScores, EvalError> {
    score_by(head, outs, set, classes)
}

fn score_by(
    head: &CosineHead,
    outs: &[SceneOutput],
    set: &EvalSet,
    rule: fn(&CosineHead, &SceneOutput) -> Vec<u8>,
) -> Result<ClassScores, EvalError> {
    let mut m = ConfusionMatrix::default();
    for (out, frame) in outs.iter().zip(&set.test) {
        let full = upsample_nearest(&rule(head, out), out.features.width(), STRIDE, set.width, set.height);
        m.add(&frame.labels, &full).map_err(|e| EvalError::Method(e.to_string()))?;
    }
    Ok(m.scores())
}

/// The artificial parts.
fn obstacle_parts() -> impl Iterator<Item = Part> {
    Part::ALL.into_iter().filter(|p| p.class() == SemanticClass::ArtificialObject)
}

/// Per kind of real obstacle, the share of its pixels (full resolution,
/// the 1/4 map read by nearest) that `head` calls plant.
fn part_shares(head: &CosineHead, outs: &[SceneOutput], frames: &[TestFrame], set: &EvalSet) -> PartShares {
    let (mut plant, mut total) = ([0u64; Part::ALL.len()], [0u64; Part::ALL.len()]);
    for (out, frame) in outs.iter().zip(frames) {
        let full = upsample_nearest(&classes(head, out), out.features.width(), STRIDE, set.width, set.height);
        for (&part, &class) in frame.part.iter().zip(&full) {
            if let Some(j) = Some(part as usize).filter(|&j| j < Part::ALL.len()) {
                total[j] += 1;
                plant[j] += u64::from(class == SemanticClass::Plant as u8);
            }
        }
    }
    obstacle_parts()
        .filter(|p| total[p.index() as usize] > 0)
        .map(|p| (p.name().to_string(), plant[p.index() as usize] as f64 / total[p.index() as usize] as f64))
        .collect()
}

/// `head` with one row imprinted by `method` from the support outputs and
/// their interaction masks, as [`plantnav::refine::Refiner`] adds it (no
/// guard: the paper's comparison has none).
fn imprinted_head(
    head: &CosineHead,
    method: ImprintMethod,
    outs: &[SceneOutput],
    masks: &[Vec<f32>],
) -> Result<CosineHead, EvalError> {
    let pairs: Vec<ImprintPair> =
        outs.iter().zip(masks).map(|(o, m)| ImprintPair { features: &o.features, mask: m }).collect();
    let weight = imprint(method, &pairs).map_err(|e| EvalError::Method(format!("{}: {e}", method.name())))?;
    let mut out = head.clone();
    out.push_row(HeadRow {
        traversability: Some(RefineConfig::default().touched_traversability),
        note: format!("{} from {} support pairs", method.name(), pairs.len()),
        ..HeadRow::new(SemanticClass::Plant, RowOrigin::Imprinted, weight)
    })
    .map_err(|e| EvalError::Method(e.to_string()))?;
    Ok(out)
}

fn training_masks(head: &CosineHead, outs: &[SceneOutput], masks: &[&Vec<bool>], set: &EvalSet) -> Vec<Vec<f32>> {
    outs.iter()
        .zip(masks)
        .map(|(o, m)| training_mask(head, &o.features, None, m, (set.width, set.height), MaskMode::FalseNegatives))
        .collect()
}

/// Share of the pooled weight on ground-truth non-plant pixels, WI-MAP
/// (weight `M`) then WI-RAP (weight `max(0, x · x_MAP) M`): how much of the
/// spill each lets into the new row.
fn spill_shares(outs: &[SceneOutput], masks: &[Vec<f32>], set: &EvalSet) -> Result<[f64; 2], EvalError> {
    let pairs: Vec<ImprintPair> =
        outs.iter().zip(masks).map(|(o, m)| ImprintPair { features: &o.features, mask: m }).collect();
    let mean: Vec<f32> =
        masked_average(&pairs).map_err(|e| EvalError::Method(e.to_string()))?.iter().map(|v| *v as f32).collect();
    let (mut map, mut rap) = ([0.0f64; 2], [0.0f64; 2]);
    for (pair, support) in pairs.iter().zip(&set.support) {
        let plant: Vec<bool> = support.labels.iter().map(|l| *l == SemanticClass::Plant as u8).collect();
        let plant = coverage(&plant, set.width, set.height, STRIDE);
        for ((x, m), p) in pair.features.pixels().zip(pair.mask).zip(&plant) {
            let (m, off) = (f64::from(*m), 1.0 - f64::from(*p));
            let v = f64::from(dot(x, &mean).max(0.0));
            map = [map[0] + m * off, map[1] + m];
            rap = [rap[0] + v * m * off, rap[1] + v * m];
        }
    }
    let share = |a: [f64; 2]| if a[1] > 0.0 { a[0] / a[1] } else { 0.0 };
    Ok([share(map), share(rap)])
}

struct Loaded {
    model: OrtSceneModel,
    head: CosineHead,
}

fn load(entry: &ModelEntry, threads: usize) -> Result<Loaded, EvalError> {
    let model_err = |p: &Path, e: &dyn std::fmt::Display| EvalError::Model {
        path: p.display().to_string(),
        message: e.to_string(),
    };
    let model = OrtSceneModel::load(&OrtConfig { threads, ..OrtConfig::new(&entry.onnx) })
        .map_err(|e| model_err(&entry.onnx, &e))?;
    let head = CosineHead::load(&entry.head).map_err(|e| model_err(&entry.head, &e))?;
    model.check_head(&head).map_err(|e| model_err(&entry.head, &e))?;
    Ok(Loaded { model, head })
}

fn infer_all(model: &mut OrtSceneModel, set: &EvalSet, rgbs: &[&[[u8; 3]]]) -> Result<Vec<SceneOutput>, EvalError> {
    rgbs.iter().map(|rgb| model.infer(&rgb_image(set, rgb)?).map_err(|e| EvalError::Method(e.to_string()))).collect()
}

fn evaluate_model(entry: &ModelEntry, set: &EvalSet, threads: usize) -> Result<ModelResult, EvalError> {
    let Loaded { mut model, head } = load(entry, threads)?;
    let tests: Vec<&[[u8; 3]]> = set.test.iter().map(|t| t.rgb.as_slice()).collect();
    let supports: Vec<&[[u8; 3]]> = set.support.iter().map(|s| s.rgb.as_slice()).collect();
    let collaterals: Vec<&[[u8; 3]]> = set.collateral.iter().map(|t| t.rgb.as_slice()).collect();
    let test_outs = infer_all(&mut model, set, &tests)?;
    let support_outs = infer_all(&mut model, set, &supports)?;
    let collateral_outs = infer_all(&mut model, set, &collaterals)?;
    let shares = |h: &CosineHead| part_shares(h, &collateral_outs, &set.collateral, set);
    let mut collateral = Collateral { before: shares(&head), ..Default::default() };
    for frame in &set.collateral {
        for p in obstacle_parts() {
            let n = frame.part.iter().filter(|&&x| x == p.index()).count() as u64;
            *collateral.pixels.entry(p.name().to_string()).or_default() += n;
        }
    }
    let before = score(&head, &test_outs, set)?;
    let mut conditions = Vec::new();
    let mut weights = [0.0; 2];
    let mut spill_weight = [0.0; 2];
    let mut rap_by_row = before;
    for (i, clean) in [false, true].into_iter().enumerate() {
        let masks: Vec<&Vec<bool>> =
            set.support.iter().map(|s| if clean { &s.clean_mask } else { &s.noisy_mask }).collect();
        let masks = training_masks(&head, &support_outs, &masks, set);
        weights[i] = masks.iter().flatten().map(|w| f64::from(*w)).sum();
        if !clean {
            spill_weight = spill_shares(&support_outs, &masks, set)?;
        }
        let map_head = imprinted_head(&head, ImprintMethod::Map, &support_outs, &masks)?;
        let map = score(&map_head, &test_outs, set)?;
        let rap_head = imprinted_head(&head, ImprintMethod::Rap, &support_outs, &masks)?;
        let rap = score(&rap_head, &test_outs, set)?;
        let by_part = [shares(&map_head), shares(&rap_head)];
        if clean {
            collateral.clean = by_part;
        } else {
            collateral.noisy = by_part;
        }
        if !clean {
            rap_by_row = score_by(&rap_head, &test_outs, set, classes_by_row)?;
        }
        conditions.push(Imprinted { map, rap });
    }
    Ok(ModelResult {
        margin: entry.margin,
        before,
        noisy: conditions[0],
        clean: conditions[1],
        training_weight: weights,
        spill_weight,
        rap_by_row,
        collateral,
    })
}

fn measure_cost(entry: &ModelEntry, set: &EvalSet, options: &EvalOptions) -> Result<ImprintCost, EvalError> {
    let Loaded { mut model, head } = load(entry, options.threads)?;
    let supports: Vec<&[[u8; 3]]> = set.support.iter().map(|s| s.rgb.as_slice()).collect();
    let masks: Vec<&Vec<bool>> = set.support.iter().map(|s| &s.noisy_mask).collect();
    // One untimed run warms ONNX Runtime's arena, as a running robot's is.
    let outs = infer_all(&mut model, set, &supports)?;
    let cached = training_masks(&head, &outs, &masks, set);
    let mut with_inference = Vec::new();
    let (result, growth) = with_rss_growth(|| -> Result<(), EvalError> {
        for _ in 0..options.cost_repeats.max(1) {
            let clock = Instant::now();
            let outs = infer_all(&mut model, set, &supports)?;
            let m = training_masks(&head, &outs, &masks, set);
            imprinted_head(&head, ImprintMethod::Rap, &outs, &m)?;
            with_inference.push(clock.elapsed().as_secs_f64() * 1e3);
        }
        Ok(())
    });
    result?;
    let mut alone = Vec::new();
    for _ in 0..(options.cost_repeats.max(1) * 20) {
        let clock = Instant::now();
        imprinted_head(&head, ImprintMethod::Rap, &outs, &cached)?;
        alone.push(clock.elapsed().as_secs_f64() * 1e3);
    }
    let held = outs.iter().map(|o| o.features.heap_bytes() + o.traversability.len() * 4).sum::<usize>()
        + cached.iter().map(|m| m.len() * 4).sum::<usize>()
        + masks.iter().map(|m| m.len()).sum::<usize>()
        + head.dim() * 4;
    Ok(ImprintCost {
        with_inference_ms: median(with_inference),
        imprint_ms: median(alone),
        rss_growth_mb: growth as f64 / 1e6,
        held_mb: held as f64 / 1e6,
        peak_rss_mb: peak_rss_bytes() as f64 / 1e6,
    })
}

fn save_png(path: &Path, img: image::DynamicImage) -> Result<(), EvalError> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).map_err(|e| io_err(path, e))?;
    plantnav::atomic_file::write_atomically(path, &bytes).map_err(|e| io_err(path, e))
}

/// Writes the set for the Python side: `test_NN_rgb.png`, `test_NN_labels.png`,
/// `support_NN_rgb.png`, `support_NN_noisy.png`, `support_NN_clean.png`
/// (masks 0/255) and `set.json`.
pub fn write_set(set: &EvalSet, dir: &Path) -> Result<(), EvalError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let (w, h) = (set.width, set.height);
    let rgb = |px: &[[u8; 3]]| {
        image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(w, h, |x, y| image::Rgb(px[(y * w + x) as usize])))
    };
    let gray = |v: Vec<u8>| {
        image::GrayImage::from_raw(w, h, v).map(image::DynamicImage::ImageLuma8).ok_or_else(|| io_err(dir, "size"))
    };
    let mask = |m: &[bool]| gray(m.iter().map(|b| if *b { 255 } else { 0 }).collect());
    for (i, t) in set.test.iter().enumerate() {
        save_png(&dir.join(format!("test_{i:02}_rgb.png")), rgb(&t.rgb))?;
        save_png(&dir.join(format!("test_{i:02}_labels.png")), gray(t.labels.clone())?)?;
    }
    for (i, s) in set.support.iter().enumerate() {
        save_png(&dir.join(format!("support_{i:02}_rgb.png")), rgb(&s.rgb))?;
        save_png(&dir.join(format!("support_{i:02}_noisy.png")), mask(&s.noisy_mask)?)?;
        save_png(&dir.join(format!("support_{i:02}_clean.png")), mask(&s.clean_mask)?)?;
    }
    let manifest = serde_json::json!({
        "width": w, "height": h, "test": set.test.len(), "support": set.support.len(), "stride": STRIDE,
    });
    let path = dir.join("set.json");
    plantnav::atomic_file::write_atomically(&path, manifest.to_string().as_bytes()).map_err(|e| io_err(&path, e))
}

/// The repository's `training/` folder (MD and the plot live there).
pub fn training_dir() -> PathBuf {
    repo_dir().join("training")
}

fn run_python(python: &Path, script: &str, args: &[&std::ffi::OsStr]) -> Result<(), EvalError> {
    let script = training_dir().join(script);
    let out = Command::new(python)
        .arg(&script)
        .args(args)
        .output()
        .map_err(|e| EvalError::Md(format!("cannot start {}: {e}", python.display())))?;
    if !out.status.success() {
        let tail: String = String::from_utf8_lossy(&out.stderr).lines().rev().take(15).collect::<Vec<_>>().join("\n");
        return Err(EvalError::Md(format!(
            "{} {} failed ({}):\n{tail}",
            python.display(),
            script.display(),
            out.status
        )));
    }
    Ok(())
}

fn run_md(options: &EvalOptions, main: &ModelEntry, python: &Path) -> Result<MdResult, EvalError> {
    let set_dir = options.work_dir.join("set");
    let out = options.work_dir.join("md.json");
    let epochs = options.md_epochs.to_string();
    run_python(
        python,
        "md_baseline.py",
        &[
            "--set".as_ref(),
            set_dir.as_os_str(),
            "--model".as_ref(),
            main.onnx.as_os_str(),
            "--head".as_ref(),
            main.head.as_os_str(),
            "--epochs".as_ref(),
            epochs.as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ],
    )?;
    let text = std::fs::read_to_string(&out).map_err(|e| io_err(&out, e))?;
    serde_json::from_str(&text).map_err(|e| EvalError::Md(format!("{}: {e}", out.display())))
}

/// Runs the whole evaluation; `progress` hears each step by name.
pub fn evaluate(options: &EvalOptions, progress: &mut dyn FnMut(&str)) -> Result<EvalResults, EvalError> {
    let main = options
        .models
        .iter()
        .find(|m| (m.margin - options.main_margin).abs() < 1e-9)
        .cloned()
        .ok_or_else(|| EvalError::Options(format!("no model with the main margin {}", options.main_margin)))?;
    for m in &options.models {
        for p in [&m.onnx, &m.head] {
            if !p.is_file() {
                return Err(EvalError::Model {
                    path: p.display().to_string(),
                    message: "not found (python training/sweep.py trains the sweep models)".into(),
                });
            }
        }
    }
    let set = options.set.generate(|| progress("render"))?;
    write_set(&set, &options.work_dir.join("set"))?;
    let (mut noisy, mut noisy_plant, mut clean) = (0.0, 0.0, 0.0);
    for s in &set.support {
        let (share, count) = mask_plant_share(&s.noisy_mask, &s.labels);
        noisy += count as f64;
        noisy_plant += share * count as f64;
        clean += s.clean_mask.iter().filter(|m| **m).count() as f64;
    }
    let n = set.support.len() as f64;
    let masks = MaskStats {
        noisy_pixels: noisy / n,
        noisy_plant_share: if noisy > 0.0 { noisy_plant / noisy } else { 0.0 },
        clean_pixels: clean / n,
    };
    let mut test_pixels = [0u64; NUM_CLASSES];
    for t in &set.test {
        for l in &t.labels {
            if let Some(c) = test_pixels.get_mut(usize::from(*l)) {
                *c += 1;
            }
        }
    }
    let mut models = Vec::new();
    for entry in &options.models {
        models.push(evaluate_model(entry, &set, options.threads)?);
        progress("model");
    }
    let md = match &options.python {
        Some(python) => {
            let md = run_md(options, &main, python)?;
            progress("md");
            Some(md)
        }
        None => None,
    };
    let cost = measure_cost(&main, &set, options)?;
    progress("cost");
    let machine = format!(
        "{} CPU cores, ONNX Runtime {} with {} intra-op threads",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        plantnav_ort::ORT_VERSION,
        options.threads
    );
    let results = EvalResults {
        set: options.set,
        masks,
        test_pixels,
        models,
        main_margin: options.main_margin,
        md,
        cost,
        machine,
    };
    let path = options.work_dir.join("results.json");
    let text = serde_json::to_string_pretty(&results).map_err(|e| io_err(&path, e))?;
    plantnav::atomic_file::write_atomically(&path, text.as_bytes()).map_err(|e| io_err(&path, e))?;
    Ok(results)
}

/// The number of steps [`evaluate`] reports to `progress`.
pub fn progress_steps(options: &EvalOptions) -> u64 {
    (options.set.test_frames + options.set.support_pairs + options.set.collateral_frames + options.models.len() + 1)
        as u64
        + u64::from(options.python.is_some())
}
