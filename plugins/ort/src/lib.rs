//! # plantnav-ort
//!
//! The plantnav scene model run by ONNX Runtime: an implementation of
//! [`plantnav::scene_model::SceneModel`] over the `ort` crate.
//!
//! ONNX Runtime is loaded at run time (`ort`'s `load-dynamic`), never
//! downloaded: the library comes from the PyPI wheel `onnxruntime==1.31.1`,
//! which `cargo xtask setup` unpacks into `target/onnxruntime/`.
//! `ORT_DYLIB_PATH` overrides where it is looked for.
//!
//! The model is checked on load: one float input `rgb` of rank 4 with 3
//! channels, outputs `features` (rank 4, a fixed D) and `traversability`
//! (rank 4, 1 channel). A model that does not fit is an error, not a panic.
//!
//! ```no_run
//! use plantnav::head::CosineHead;
//! use plantnav::scene_model::{RgbImage, SceneModel};
//! use plantnav_ort::{OrtConfig, OrtSceneModel};
//!
//! let config = OrtConfig::new("models/plantnav_scene.onnx");
//! let mut model = OrtSceneModel::load(&config)?;
//! let head = CosineHead::load("models/plantnav_scene.head.json".as_ref())?;
//! model.check_head(&head)?;
//! let out = model.infer(&RgbImage::new(320, 240, vec![[90, 120, 60]; 320 * 240])?)?;
//! let classes = head.semantic_image(&out)?; // 80x60 class probabilities
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{Tensor, TensorElementType, ValueType};
use plantnav::head::CosineHead;
use plantnav::scene_model::{FeatureMap, RgbImage, SceneModel, SceneModelError, SceneOutput};
use serde::{Deserialize, Serialize};

/// The ONNX Runtime version the shipped model and this crate are built for.
pub const ORT_VERSION: &str = "1.31.1";

/// The library's file name inside the wheel's `onnxruntime/capi/`.
pub const ORT_LIBRARY: &str = "libonnxruntime.so.1.31.1";

/// Ratio of image to feature resolution of the plantnav network.
pub const STRIDE: u32 = 4;

/// Both image sides must be multiples of this (the context branch runs at 1/8).
pub const SIZE_MULTIPLE: u32 = 8;

/// What can go wrong with the runtime or the model.
#[derive(Debug, thiserror::Error)]
pub enum OrtError {
    /// The ONNX Runtime library could not be found or loaded.
    #[error("ONNX Runtime library {path}: {message} (run `cargo xtask setup`, or set ORT_DYLIB_PATH)")]
    Library {
        /// Where it was looked for.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The model file does not fit plantnav.
    #[error(transparent)]
    Model(#[from] SceneModelError),
    /// The head and the model disagree on D.
    #[error("model {model}: features have D = {model_dim}, the head has D = {head_dim}")]
    HeadMismatch {
        /// The model file.
        model: String,
        /// The model's D.
        model_dim: usize,
        /// The head's D.
        head_dim: usize,
    },
    /// A configuration value is out of range.
    #[error("ONNX Runtime config: {0}")]
    Config(String),
    /// An execution provider the configuration requires is unavailable.
    #[error("execution provider {provider}: {message}")]
    Provider {
        /// Which provider.
        provider: String,
        /// What ONNX Runtime said.
        message: String,
    },
}

/// Where inference runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum ExecutionProvider {
    /// ONNX Runtime's CPU provider.
    Cpu,
    /// NVIDIA CUDA (desktop GPUs, Jetson).
    Cuda {
        /// GPU index.
        #[serde(default)]
        device_id: i32,
    },
    /// NVIDIA TensorRT (Jetson), optionally in half precision.
    TensorRt {
        /// GPU index.
        #[serde(default)]
        device_id: i32,
        /// Build FP16 engines.
        #[serde(default)]
        fp16: bool,
    },
}

impl ExecutionProvider {
    fn name(self) -> &'static str {
        match self {
            ExecutionProvider::Cpu => "cpu",
            ExecutionProvider::Cuda { .. } => "cuda",
            ExecutionProvider::TensorRt { .. } => "tensor_rt",
        }
    }
}

/// Graph optimisation level (ONNX Runtime's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Optimization {
    /// No graph rewrites.
    Disable,
    /// Redundant-node removal and constant folding.
    Basic,
    /// Plus node fusions.
    Extended,
    /// Everything, including layout changes.
    #[default]
    All,
}

/// How to load and run the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrtConfig {
    /// The ONNX file.
    pub model: PathBuf,
    /// Execution provider.
    #[serde(default = "default_provider")]
    pub provider: ExecutionProvider,
    /// When the provider is unavailable, run on the CPU instead (logged).
    /// Off by default: a robot configured for its GPU should not silently
    /// run ten times slower.
    #[serde(default)]
    pub allow_cpu_fallback: bool,
    /// Intra-op threads (0 lets ONNX Runtime choose).
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// Graph optimisation level.
    #[serde(default)]
    pub optimization: Optimization,
}

fn default_provider() -> ExecutionProvider {
    ExecutionProvider::Cpu
}

/// The most intra-op threads (100000 crashed ONNX Runtime).
pub const MAX_THREADS: usize = 256;

fn default_threads() -> usize {
    2
}

impl OrtConfig {
    /// CPU, 2 threads, all optimisations.
    pub fn new(model: impl Into<PathBuf>) -> Self {
        Self {
            model: model.into(),
            provider: default_provider(),
            allow_cpu_fallback: false,
            threads: default_threads(),
            optimization: Optimization::default(),
        }
    }

    /// Checks what can be checked before loading: the thread count.
    pub fn validate(&self) -> Result<(), OrtError> {
        if self.threads > MAX_THREADS {
            return Err(OrtError::Config(format!("threads = {}: at most {MAX_THREADS}", self.threads)));
        }
        Ok(())
    }
}

/// The files of a trained scene model as `training/train.py` writes them
/// into one folder: `plantnav_scene.onnx`, its head and its golden file.
///
/// The library bakes in no source-tree path: name the folder, or set
/// [`ModelFiles::ENV`] (the repository's `models/` holds the shipped model).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelFiles {
    /// `plantnav_scene.onnx`.
    pub onnx: PathBuf,
    /// `plantnav_scene.head.json`: the cosine head.
    pub head: PathBuf,
    /// `plantnav_scene.golden.json`: an input and ONNX Runtime's (Python) outputs.
    pub golden: PathBuf,
}

impl ModelFiles {
    /// The environment variable naming the model folder.
    pub const ENV: &str = "PLANTNAV_MODEL_DIR";

    /// The files in `dir`.
    pub fn in_dir(dir: impl AsRef<Path>) -> Self {
        let dir = dir.as_ref();
        Self {
            onnx: dir.join("plantnav_scene.onnx"),
            head: dir.join("plantnav_scene.head.json"),
            golden: dir.join("plantnav_scene.golden.json"),
        }
    }

    /// The files in the folder [`ModelFiles::ENV`] names; `None` when it is unset.
    pub fn from_env() -> Option<Self> {
        std::env::var_os(Self::ENV).filter(|d| !d.is_empty()).map(Self::in_dir)
    }
}

/// Where the ONNX Runtime library is looked for: `ORT_DYLIB_PATH`, else
/// `target/onnxruntime/` of this workspace (where `cargo xtask setup` puts it).
pub fn library_path() -> PathBuf {
    match std::env::var_os("ORT_DYLIB_PATH") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => default_library_path(),
    }
}

/// `target/onnxruntime/libonnxruntime.so.1.31.1` in this workspace.
pub fn default_library_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/onnxruntime").join(ORT_LIBRARY)
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, (String, String)>> = OnceLock::new();

/// Loads ONNX Runtime once per process (ONNX Runtime allows one environment).
fn environment() -> Result<ort::environment::Environment, OrtError> {
    let env = ENVIRONMENT.get_or_init(|| {
        let path = library_path();
        let shown = path.display().to_string();
        if !path.is_file() {
            return Err((shown, "no such file".into()));
        }
        ort::init_from(&path)
            .map_err(|e| e.to_string())
            .and_then(|b| b.with_name("plantnav").with_telemetry(false).build().map_err(|e| e.to_string()))
            .map_err(|m| (shown, m))
    });
    env.clone().map_err(|(path, message)| OrtError::Library { path, message })
}

fn bad_model(model: &Path, what: &str, message: impl Into<String>) -> OrtError {
    OrtError::Model(SceneModelError::BadModel { what: format!("{} {what}", model.display()), message: message.into() })
}

/// The plantnav network in an ONNX Runtime session.
pub struct OrtSceneModel {
    session: Session,
    dim: usize,
    model: PathBuf,
    provider: ExecutionProvider,
}

impl std::fmt::Debug for OrtSceneModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtSceneModel")
            .field("model", &self.model)
            .field("dim", &self.dim)
            .field("provider", &self.provider)
            .finish()
    }
}

fn tensor_shape(t: &ValueType) -> Option<(TensorElementType, Vec<i64>)> {
    Some((t.tensor_type()?, t.tensor_shape()?.iter().copied().collect()))
}

impl OrtSceneModel {
    /// Loads and checks the model.
    pub fn load(config: &OrtConfig) -> Result<Self, OrtError> {
        config.validate()?;
        let env = environment()?;
        let model = config.model.clone();
        if let Err(e) = plantnav::input_file::check_regular(&model) {
            return Err(bad_model(&model, "file", e.to_string()));
        }
        let runtime = |e: ort::Error| OrtError::Model(SceneModelError::Runtime(e.to_string()));
        let level = match config.optimization {
            Optimization::Disable => GraphOptimizationLevel::Disable,
            Optimization::Basic => GraphOptimizationLevel::Level1,
            Optimization::Extended => GraphOptimizationLevel::Level2,
            Optimization::All => GraphOptimizationLevel::All,
        };
        let mut builder = Session::builder(&env)
            .map_err(runtime)?
            .with_optimization_level(level)
            .map_err(|e| runtime(e.into()))?
            .with_intra_threads(config.threads)
            .map_err(|e| runtime(e.into()))?;
        let provider = Self::register_provider(&mut builder, config)?;
        let session = builder.commit_from_file(&model).map_err(|e| bad_model(&model, "file", e.to_string()))?;
        let dim = Self::check_signature(&session, &model)?;
        tracing::info!(model = %model.display(), dim, provider = provider.name(), "scene model loaded");
        Ok(Self { session, dim, model, provider })
    }

    fn register_provider(
        builder: &mut ort::session::builder::SessionBuilder,
        config: &OrtConfig,
    ) -> Result<ExecutionProvider, OrtError> {
        use ort::ep::ExecutionProvider as _;
        let result = match config.provider {
            ExecutionProvider::Cpu => return Ok(ExecutionProvider::Cpu),
            ExecutionProvider::Cuda { device_id } => {
                ort::ep::CUDA::default().with_device_id(device_id).register(builder)
            }
            ExecutionProvider::TensorRt { device_id, fp16 } => {
                ort::ep::TensorRT::default().with_device_id(device_id).with_fp16(fp16).register(builder)
            }
        };
        match result {
            Ok(()) => Ok(config.provider),
            Err(e) if config.allow_cpu_fallback => {
                tracing::warn!(provider = config.provider.name(), error = %e, "provider unavailable; running on the CPU as configured");
                Ok(ExecutionProvider::Cpu)
            }
            Err(e) => Err(OrtError::Provider { provider: config.provider.name().into(), message: e.to_string() }),
        }
    }

    /// Checks names, element types and ranks; returns D.
    fn check_signature(session: &Session, model: &Path) -> Result<usize, OrtError> {
        let inputs = session.inputs();
        if inputs.len() != 1 || inputs[0].name() != "rgb" {
            let names: Vec<_> = inputs.iter().map(|i| i.name().to_string()).collect();
            return Err(bad_model(model, "inputs", format!("expected one input `rgb`, found {names:?}")));
        }
        match tensor_shape(inputs[0].dtype()) {
            Some((TensorElementType::Float32, s)) if s.len() == 4 && (s[1] == 3 || s[1] < 0) => {}
            other => {
                return Err(bad_model(model, "input `rgb`", format!("expected float [N, 3, H, W], found {other:?}")));
            }
        }
        let output = |name: &str| {
            let o = session.outputs().iter().find(|o| o.name() == name);
            let o = o.ok_or_else(|| bad_model(model, "outputs", format!("no output `{name}`")))?;
            match tensor_shape(o.dtype()) {
                Some((TensorElementType::Float32, s)) if s.len() == 4 => Ok(s),
                other => Err(bad_model(
                    model,
                    &format!("output `{name}`"),
                    format!("expected float rank 4, found {other:?}"),
                )),
            }
        };
        let features = output("features")?;
        let trav = output("traversability")?;
        if features[1] <= 0 {
            return Err(bad_model(model, "output `features`", "the feature dimension D must be fixed"));
        }
        if trav[1] != 1 {
            return Err(bad_model(model, "output `traversability`", format!("expected 1 channel, found {}", trav[1])));
        }
        Ok(features[1] as usize)
    }

    /// Errors unless `head` classifies this model's features.
    pub fn check_head(&self, head: &CosineHead) -> Result<(), OrtError> {
        if head.dim() == self.dim {
            Ok(())
        } else {
            Err(OrtError::HeadMismatch {
                model: self.model.display().to_string(),
                model_dim: self.dim,
                head_dim: head.dim(),
            })
        }
    }

    /// The provider the session runs on (after any fallback).
    pub fn provider(&self) -> ExecutionProvider {
        self.provider
    }

    /// Runs a batch of equally sized images (one session call).
    pub fn infer_batch(&mut self, images: &[&RgbImage]) -> Result<Vec<SceneOutput>, SceneModelError> {
        let Some(first) = images.first() else { return Ok(Vec::new()) };
        let (w, h) = (first.width(), first.height());
        if !w.is_multiple_of(SIZE_MULTIPLE) || !h.is_multiple_of(SIZE_MULTIPLE) {
            return Err(SceneModelError::SizeNotMultiple { width: w, height: h, multiple: SIZE_MULTIPLE });
        }
        if let Some(im) = images.iter().find(|im| (im.width(), im.height()) != (w, h)) {
            return Err(SceneModelError::BadModel {
                what: "batch".into(),
                message: format!("images of {w}x{h} and {}x{} in one batch", im.width(), im.height()),
            });
        }
        let mut input = Vec::with_capacity(images.len() * 3 * (w * h) as usize);
        for im in images {
            input.extend(im.to_planar_unit());
        }
        let runtime = |e: ort::Error| SceneModelError::Runtime(e.to_string());
        let tensor = Tensor::from_array(([images.len(), 3, h as usize, w as usize], input)).map_err(runtime)?;
        let outputs = self.session.run(ort::inputs!["rgb" => tensor]).map_err(runtime)?;
        let (fw, fh) = (w / STRIDE, h / STRIDE);
        let (f_shape, f) = outputs["features"].try_extract_tensor::<f32>().map_err(runtime)?;
        let (t_shape, t) = outputs["traversability"].try_extract_tensor::<f32>().map_err(runtime)?;
        let want_f = [images.len() as i64, self.dim as i64, i64::from(fh), i64::from(fw)];
        let want_t = [images.len() as i64, 1, i64::from(fh), i64::from(fw)];
        if f_shape[..] != want_f || t_shape[..] != want_t {
            return Err(SceneModelError::BadModel {
                what: "outputs".into(),
                message: format!("shapes {f_shape:?} and {t_shape:?}, expected {want_f:?} and {want_t:?}"),
            });
        }
        let (nf, nt) = (self.dim * (fw * fh) as usize, (fw * fh) as usize);
        (0..images.len())
            .map(|i| {
                let features = FeatureMap::from_planar(fw, fh, self.dim, &f[i * nf..(i + 1) * nf])?;
                SceneOutput::new(features, t[i * nt..(i + 1) * nt].to_vec())
            })
            .collect()
    }
}

impl SceneModel for OrtSceneModel {
    fn feature_dim(&self) -> usize {
        self.dim
    }

    fn stride(&self) -> u32 {
        STRIDE
    }

    fn infer(&mut self, rgb: &RgbImage) -> Result<SceneOutput, SceneModelError> {
        Ok(self.infer_batch(&[rgb])?.remove(0))
    }
}
