//! A missing ONNX Runtime library is an error that says how to get one.

use plantnav_ort::{OrtConfig, OrtError, OrtSceneModel, shipped};

#[test]
fn a_missing_library_is_a_clear_error() {
    // This test binary sets the variable before anything loads ONNX Runtime.
    unsafe { std::env::set_var("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so") };
    let e = OrtSceneModel::load(&OrtConfig::new(shipped::MODEL)).unwrap_err();
    assert!(matches!(e, OrtError::Library { .. }), "{e}");
    assert!(e.to_string().contains("cargo xtask setup"), "{e}");
}
