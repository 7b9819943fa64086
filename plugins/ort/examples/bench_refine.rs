//! Refinement costs with the shipped model at 320x240: imprinting a row
//! from 5 cached (features, mask) pairs (WI-MAP and WI-RAP), the same
//! including the 5 forward passes, replaying 10 cached keyframes into the
//! voxel map, and the keyframe cache's memory. Medians.
//!
//! `cargo run --release -p plantnav-ort --example bench_refine`
//! Targets: imprint <= 2 ms; with the forward passes <= 5x one inference.

use plantnav::stats::median;
use std::time::Instant;

use plantnav::camera::PinholeIntrinsics;
use plantnav::head::CosineHead;
use plantnav::imprint::{ImprintMethod, ImprintPair, imprint};
use plantnav::keyframes::Keyframe;
use plantnav::refine::{RefineConfig, Refiner};
use plantnav::scene_model::{RgbImage, SceneModel, SceneOutput};
use plantnav::touch::coverage;
use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::robot::Robot;
use plantnav_sim::scenario::Scenario;
use plantnav_sim::{CameraRig, Renderer};

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

fn time_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    median(
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scenario =
        Scenario::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../sim_scenarios/row_end_touch.toml").as_ref())?;
    let world = scenario.world.build()?;
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), 320, 240)?;
    let renderer = Renderer { seed: 5, ..Default::default() };
    let mut model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx))?;
    let head = CosineHead::load(&shipped().head)?;
    // The stuck robot's view, 10 noisy frames; the mask: ground-truth flowering pixels.
    let robot = Robot::new(scenario.spec.robot.body, scenario.spec.robot.start);
    let rig = CameraRig { intrinsics: k, t_map_camera: robot.t_map_camera() };
    let frames: Vec<_> = (0..10).map(|i| renderer.render(&world, &rig, i)).collect();
    let images: Vec<RgbImage> =
        frames.iter().map(|f| RgbImage::new(f.width, f.height, f.rgb.clone())).collect::<Result<_, _>>()?;
    let outputs: Vec<SceneOutput> = images.iter().map(|im| model.infer(im)).collect::<Result<_, _>>()?;
    let masks: Vec<Vec<f32>> = frames
        .iter()
        .map(|f| {
            let m: Vec<bool> = f.labels.iter().zip(&f.variety).map(|(l, v)| *l == 0 && *v == 2).collect();
            coverage(&m, f.width, f.height, 4)
        })
        .collect();
    let weight: f32 = masks[..5].iter().flatten().sum();
    println!("training mask: {weight:.0} feature pixels over 5 frames");

    let pairs: Vec<ImprintPair> =
        outputs[..5].iter().zip(&masks).map(|(o, m)| ImprintPair { features: &o.features, mask: m }).collect();
    for method in [ImprintMethod::Map, ImprintMethod::Rap] {
        let ms = time_ms(200, || {
            imprint(method, &pairs).expect("imprint");
        });
        println!("imprint {} from 5 cached pairs: median {ms:.3} ms", method.name());
    }
    let one = time_ms(20, || {
        model.infer(&images[0]).expect("inference");
    });
    let with_passes = time_ms(10, || {
        let outs: Vec<SceneOutput> = images[..5].iter().map(|im| model.infer(im).expect("inference")).collect();
        let pairs: Vec<ImprintPair> =
            outs.iter().zip(&masks).map(|(o, m)| ImprintPair { features: &o.features, mask: m }).collect();
        imprint(ImprintMethod::Rap, &pairs).expect("imprint");
    });
    println!(
        "imprint WI-RAP including the 5 forward passes: median {with_passes:.1} ms ({:.1}x one inference of {one:.1} ms)",
        with_passes / one
    );

    // Replay: 10 keyframes, fused first, then re-fused under the head.
    let mut refiner = Refiner::new(head, RefineConfig::default())?;
    let mut map = VoxelMap::new(VoxelMapConfig { voxel_size: 0.05, ..Default::default() })?;
    for (i, (f, out)) in frames.iter().zip(&outputs).enumerate() {
        let kf = Keyframe {
            output: out.clone(),
            depth: f.depth.clone(),
            intrinsics: k,
            t_map_camera: rig.t_map_camera,
            stamp: i as f64,
            people: None,
        };
        map.integrate(&refiner.observe(kf)?.0)?;
    }
    let mut voxels = 0;
    let replay = time_ms(10, || {
        voxels = refiner.replay(&mut map).expect("replay");
    });
    println!("replay of {} keyframes ({voxels} voxels): median {replay:.1} ms", refiner.cache().len());
    println!(
        "keyframe cache: {} frames, {:.2} MB ({:.0} KB each)",
        refiner.cache().len(),
        refiner.cache().heap_bytes() as f64 / 1e6,
        refiner.cache().heap_bytes() as f64 / 1e3 / refiner.cache().len() as f64
    );
    Ok(())
}
