//! A missing ONNX Runtime library is an error that says how to get one.

use plantnav_ort::{ModelFiles, OrtConfig, OrtError, OrtSceneModel};

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

#[test]
fn a_missing_library_is_a_clear_error() {
    // This test binary sets the variable before anything loads ONNX Runtime.
    unsafe { std::env::set_var("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so") };
    let e = OrtSceneModel::load(&OrtConfig::new(shipped().onnx)).unwrap_err();
    assert!(matches!(e, OrtError::Library { .. }), "{e}");
    assert!(e.to_string().contains("cargo xtask setup"), "{e}");
}
