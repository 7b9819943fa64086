//! The shipped model on fresh simulator frames of the common variety: every
//! class at least 90 % pixel accuracy, through the Rust code path (ort +
//! CosineHead), at full resolution (the 1/4 map read by nearest pixel).

use plantnav::head::CosineHead;
use plantnav::scene_model::{RgbImage, SceneModel};
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::dataset::DatasetConfig;
use plantnav_sim::render::NO_LABEL;

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

#[test]
fn at_least_90_percent_per_class_on_the_common_variety() {
    let mut model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx)).unwrap();
    let head = CosineHead::load(&shipped().head).unwrap();
    // Seed 7: neither the training (1) nor the model card's held-out set (2).
    let config = DatasetConfig { variety_weights: [1.0, 0.0, 0.0, 0.0], ..Default::default() };
    let (mut correct, mut total) = ([0usize; 3], [0usize; 3]);
    for i in 0..12 {
        let s = config.sample(7, i).unwrap();
        let f = &s.frame;
        let out = model.infer(&RgbImage::new(f.width, f.height, f.rgb.clone()).unwrap()).unwrap();
        let fw = out.features.width();
        for (p, &label) in f.labels.iter().enumerate() {
            if label == NO_LABEL {
                continue;
            }
            let (c, r) = (p as u32 % f.width / 4, p as u32 / f.width / 4);
            let predicted = head.predict(out.features.pixel((r * fw + c) as usize)).probs;
            let best = (0..3).max_by(|a, b| predicted[*a].total_cmp(&predicted[*b])).unwrap();
            total[label as usize] += 1;
            correct[label as usize] += usize::from(best == label as usize);
        }
    }
    let accuracy: Vec<f64> = correct.iter().zip(&total).map(|(c, t)| *c as f64 / (*t).max(1) as f64).collect();
    println!(
        "pixel accuracy plant {:.3}, artificial_object {:.3}, ground {:.3}",
        accuracy[0], accuracy[1], accuracy[2]
    );
    for (name, (a, t)) in ["plant", "artificial_object", "ground"].iter().zip(accuracy.iter().zip(&total)) {
        assert!(*t > 1000, "{name}: only {t} pixels in the test frames");
        assert!(*a >= 0.9, "{name}: pixel accuracy {a:.3} < 0.9");
    }
}
