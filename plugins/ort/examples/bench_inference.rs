//! Median latency of the shipped scene model through ONNX Runtime at
//! 320x240 and 640x480 with 1 and 2 threads, and of the whole frame
//! (inference + cosine head + voxel fusion + costmap update) at 320x240.
//!
//! `cargo run --release -p plantnav-ort --example bench_inference`
//! Targets: <= 40 ms inference at 320x240 with 2 threads; whole frame >= 15 Hz.

use plantnav::stats::median;
use std::time::Instant;

use plantnav::head::CosineHead;
use plantnav::scene_model::{RgbImage, SceneModel};
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::dataset::DatasetConfig;

#[path = "shared/whole_frame.rs"]
mod whole_frame;

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let runs = 30;
    let head = CosineHead::load(&shipped().head)?;
    for (w, h) in [(320, 240), (640, 480)] {
        let config = DatasetConfig { width: w, height: h, ..Default::default() };
        let sample = config.sample(7, 0)?;
        let rgb = RgbImage::new(w, h, sample.frame.rgb.clone())?;
        for threads in [1, 2] {
            let mut model = OrtSceneModel::load(&OrtConfig { threads, ..OrtConfig::new(shipped().onnx) })?;
            model.infer(&rgb)?;
            let times: Vec<f64> = (0..runs)
                .map(|_| {
                    let t = Instant::now();
                    model.infer(&rgb).expect("inference");
                    t.elapsed().as_secs_f64() * 1e3
                })
                .collect::<Vec<_>>();
            println!("inference {w}x{h}, {threads} thread(s): median {:.2} ms over {runs} runs", median(times));
        }
    }

    // The whole frame at 320x240: a camera driving up the demo's cross aisle.
    let mut model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx))?;
    let f = whole_frame::whole_frame(&mut model, &head, 320, 240, runs)?;
    println!(
        "whole frame 320x240, 2 threads: median {:.1} ms ({:.0} Hz): inference {:.1}, head {:.1}, fusion {:.1}, costmap {:.2} ms",
        f.total,
        f.hz(),
        f.inference,
        f.head,
        f.fusion,
        f.costmap
    );
    Ok(())
}
