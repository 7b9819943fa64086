//! The GPU path, checked: the shipped model on ONNX Runtime's CPU, CUDA
//! and TensorRT providers, each output compared with the CPU provider's
//! (features and traversability, at most 1e-3 apart on the golden input
//! and on simulated frames at 320×240 and 640×480), then inference and the
//! whole frame (inference + head + fusion + costmap) timed per provider at
//! both sizes, in the same run. Prints a Markdown table; exits non-zero
//! when a provider is missing or disagrees.
//!
//! Needs the GPU build of ONNX Runtime (`cargo xtask setup --gpu`, then
//! `ORT_DYLIB_PATH=target/onnxruntime-gpu/libonnxruntime.so.1.31.1`);
//! `scripts/gpu_check.sh` does both. Never part of CI.
//!
//! `cargo run --release -p plantnav-ort --example gpu_check [-- --runs 50 --providers cpu,cuda,tensor_rt]`

use std::time::Instant;

use clap::Parser;
use plantnav::head::CosineHead;
use plantnav::scene_model::{RgbImage, SceneModel, SceneOutput};
use plantnav::stats::median;
use plantnav_ort::{ExecutionProvider, ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::dataset::DatasetConfig;

// Only the total is printed here; bench_inference prints every stage.
#[allow(dead_code)]
#[path = "shared/whole_frame.rs"]
mod whole_frame;

#[derive(Parser)]
struct Args {
    /// Timed runs per figure.
    #[arg(long, default_value_t = 50)]
    runs: usize,
    /// Providers to check, comma separated: cpu, cuda, tensor_rt.
    #[arg(long, value_delimiter = ',', default_values_t = ["cpu".to_string(), "cuda".into(), "tensor_rt".into()])]
    providers: Vec<String>,
    /// Largest difference from the CPU provider's outputs that passes.
    #[arg(long, default_value_t = 1e-3)]
    tolerance: f32,
}

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

fn provider(name: &str) -> Result<ExecutionProvider, String> {
    match name {
        "cpu" => Ok(ExecutionProvider::Cpu),
        "cuda" => Ok(ExecutionProvider::Cuda { device_id: 0 }),
        "tensor_rt" => Ok(ExecutionProvider::TensorRt { device_id: 0, fp16: false }),
        other => Err(format!("unknown provider {other:?} (cpu, cuda, tensor_rt)")),
    }
}

/// Largest absolute difference between two outputs of the same image.
fn difference(a: &SceneOutput, b: &SceneOutput) -> f32 {
    let n = a.traversability.len();
    let features = (0..n).flat_map(|i| a.features.pixel(i).iter().zip(b.features.pixel(i)).map(|(x, y)| (x - y).abs()));
    let traversability = a.traversability.iter().zip(&b.traversability).map(|(x, y)| (x - y).abs());
    features.chain(traversability).fold(0.0, f32::max)
}

#[derive(serde::Deserialize)]
struct Golden {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let head = CosineHead::load(&shipped().head)?;
    let golden: Golden = serde_json::from_str(&std::fs::read_to_string(shipped().golden)?)?;
    let mut images = vec![RgbImage::from_interleaved(golden.width, golden.height, &golden.rgb)?];
    for (w, h) in [(320, 240), (640, 480)] {
        let config = DatasetConfig { width: w, height: h, ..Default::default() };
        for i in 0..3 {
            let sample = config.sample(11, i)?;
            images.push(RgbImage::new(w, h, sample.frame.rgb.clone())?);
        }
    }
    let mut cpu = OrtSceneModel::load(&OrtConfig::new(shipped().onnx))?;
    let reference: Vec<SceneOutput> = images.iter().map(|im| cpu.infer(im)).collect::<Result<_, _>>()?;
    let mut failed = Vec::new();
    println!(
        "| provider | largest difference from CPU | inference 320x240 | inference 640x480 | whole frame 320x240 | whole frame 640x480 |"
    );
    println!("|---|---|---|---|---|---|");
    for name in &args.providers {
        let config = OrtConfig { provider: provider(name)?, ..OrtConfig::new(shipped().onnx) };
        let mut model = match OrtSceneModel::load(&config) {
            Ok(m) => m,
            Err(e) => {
                let e = e.to_string().trim().replace('\n', " ");
                println!("| {name} | unavailable: {e} | | | | |");
                failed.push(format!("{name}: {e}"));
                continue;
            }
        };
        let mut worst = 0.0f32;
        for (im, want) in images.iter().zip(&reference) {
            worst = worst.max(difference(&model.infer(im)?, want));
        }
        if worst.is_nan() || worst > args.tolerance {
            failed.push(format!("{name}: outputs differ from the CPU's by {worst:e} (> {:e})", args.tolerance));
        }
        // The first simulated frame of each size; one untimed run first
        // (TensorRT builds its engine per input shape).
        let mut inference = Vec::new();
        for im in [&images[1], &images[4]] {
            model.infer(im)?;
            let times: Vec<f64> = (0..args.runs)
                .map(|_| {
                    let t = Instant::now();
                    model.infer(im).expect("inference ran before");
                    t.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            inference.push(median(times));
        }
        let small = whole_frame::whole_frame(&mut model, &head, 320, 240, args.runs)?;
        let large = whole_frame::whole_frame(&mut model, &head, 640, 480, args.runs)?;
        println!(
            "| {name} | {worst:.1e} | {:.2} ms | {:.2} ms | {:.1} ms ({:.0} Hz) | {:.1} ms ({:.0} Hz) |",
            inference[0],
            inference[1],
            small.total,
            small.hz(),
            large.total,
            large.hz()
        );
    }
    println!("(CPU: 2 intra-op threads, the shipped configuration; medians of {} runs)", args.runs);
    if failed.is_empty() { Ok(()) } else { Err(failed.join("; ").into()) }
}
