//! The shipped model through ONNX Runtime from Rust: same numbers as Python,
//! and models that do not fit are errors.

use plantnav::head::CosineHead;
use plantnav::scene_model::{RgbImage, SceneModel, SceneModelError};
use plantnav_ort::{ExecutionProvider, ModelFiles, OrtConfig, OrtError, OrtSceneModel};

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

fn data(name: &str) -> String {
    format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[derive(serde::Deserialize)]
struct Golden {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
    features_shape: Vec<usize>,
    features: Vec<f32>,
    traversability: Vec<f32>,
}

/// The provider the golden test runs on: `PLANTNAV_ORT_PROVIDER` (`cuda`,
/// `tensor_rt`; `scripts/gpu_check.sh` sets it), the CPU by default, with
/// the tolerance each is held to.
fn provider_under_test() -> (ExecutionProvider, f32) {
    match std::env::var("PLANTNAV_ORT_PROVIDER").as_deref() {
        Ok("cuda") => (ExecutionProvider::Cuda { device_id: 0 }, 1e-3),
        Ok("tensor_rt") => (ExecutionProvider::TensorRt { device_id: 0, fp16: false }, 1e-3),
        Ok("cpu") | Err(_) => (ExecutionProvider::Cpu, 1e-4),
        Ok(other) => panic!("PLANTNAV_ORT_PROVIDER={other}: cpu, cuda or tensor_rt"),
    }
}

#[test]
fn rust_matches_python_onnxruntime_on_the_golden_input() {
    let golden: Golden = serde_json::from_str(&std::fs::read_to_string(shipped().golden).unwrap()).unwrap();
    let (provider, tolerance) = provider_under_test();
    let mut model = OrtSceneModel::load(&OrtConfig { provider, ..OrtConfig::new(shipped().onnx) }).unwrap();
    assert_eq!(model.provider(), provider, "no silent fallback");
    let out = model.infer(&RgbImage::from_interleaved(golden.width, golden.height, &golden.rgb).unwrap()).unwrap();
    let [_, d, h, w] = golden.features_shape[..] else { panic!("rank 4") };
    assert_eq!((out.features.dim(), out.features.height() as usize, out.features.width() as usize), (d, h, w));
    let n = h * w;
    let mut worst = 0.0f32;
    for i in 0..n {
        for (c, v) in out.features.pixel(i).iter().enumerate() {
            worst = worst.max((v - golden.features[c * n + i]).abs());
        }
        worst = worst.max((out.traversability[i] - golden.traversability[i]).abs());
    }
    assert!(worst <= tolerance, "largest difference from Python's onnxruntime on {provider:?}: {worst:e}");
}

#[test]
fn the_shipped_head_fits_the_shipped_model() {
    let model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx)).unwrap();
    let head = CosineHead::load(&shipped().head).unwrap();
    model.check_head(&head).unwrap();
    assert_eq!(model.feature_dim(), head.dim());
    assert_eq!(model.stride(), 4);
}

#[test]
fn models_that_do_not_fit_are_errors() {
    for (file, want) in [
        ("missing_traversability.onnx", "no output `traversability`"),
        ("features_rank3.onnx", "expected float rank 4"),
        ("wrong_input_name.onnx", "expected one input `rgb`"),
        ("no_such_model.onnx", "No such file"),
        (".", "is a folder"),
    ] {
        let e = OrtSceneModel::load(&OrtConfig::new(data(file))).unwrap_err();
        assert!(e.to_string().contains(want), "{file}: {e}");
    }
    let not_onnx = data("not_onnx.onnx");
    std::fs::write(&not_onnx, b"this is not a protobuf").unwrap();
    assert!(matches!(OrtSceneModel::load(&OrtConfig::new(&not_onnx)), Err(OrtError::Model(_))));
    let _ = std::fs::remove_file(not_onnx);

    // A well-formed model with D = 16 against the shipped head (D = 32).
    let model = OrtSceneModel::load(&OrtConfig::new(data("dim16.onnx"))).unwrap();
    let head = CosineHead::load(&shipped().head).unwrap();
    let e = model.check_head(&head).unwrap_err();
    assert!(matches!(e, OrtError::HeadMismatch { model_dim: 16, head_dim: 32, .. }), "{e}");
}

#[test]
fn images_the_network_cannot_take_are_errors() {
    let mut model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx)).unwrap();
    let odd = RgbImage::new(324, 240, vec![[0; 3]; 324 * 240]).unwrap();
    assert!(matches!(model.infer(&odd), Err(SceneModelError::SizeNotMultiple { multiple: 8, .. })));
    let a = RgbImage::new(16, 16, vec![[0; 3]; 256]).unwrap();
    let b = RgbImage::new(32, 16, vec![[0; 3]; 512]).unwrap();
    assert!(model.infer_batch(&[&a, &b]).is_err());
    let outs = model.infer_batch(&[&a, &a]).unwrap();
    assert_eq!(outs.len(), 2);
    assert_eq!(outs[0], outs[1]);
}

#[test]
fn a_missing_gpu_provider_is_an_error_unless_fallback_is_asked_for() {
    // The PyPI wheel is a CPU build: CUDA cannot register.
    let mut config = OrtConfig::new(shipped().onnx);
    config.provider = ExecutionProvider::Cuda { device_id: 0 };
    match OrtSceneModel::load(&config) {
        Err(OrtError::Provider { provider, .. }) => assert_eq!(provider, "cuda"),
        Ok(m) => assert_eq!(m.provider(), config.provider, "CUDA registered: this ONNX Runtime has it"),
        Err(e) => panic!("{e}"),
    }
    config.allow_cpu_fallback = true;
    let m = OrtSceneModel::load(&config).unwrap();
    assert!(matches!(m.provider(), ExecutionProvider::Cpu | ExecutionProvider::Cuda { .. }));
}

#[test]
fn too_many_threads_is_an_error_that_names_them() {
    // 100000 intra-op threads crashed ONNX Runtime after a minute.
    let config = OrtConfig { threads: 100_000, ..OrtConfig::new(shipped().onnx) };
    let e = OrtSceneModel::load(&config).err().unwrap();
    assert!(matches!(e, OrtError::Config(_)) && e.to_string().contains("threads"), "{e}");
}
