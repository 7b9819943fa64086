//! The evaluation end to end, reduced (3 test frames, 3 support pairs, two
//! margins, 2 MD epochs), so that it cannot rot: the set, the library's
//! path for Before / WI-MAP / WI-RAP, MD in JAX, the cost, the report and
//! its plot. Needs the Python of `cargo xtask setup` (`PLANTNAV_PYTHON`).

use std::path::Path;

use plantnav_eval::metrics::ClassScores;
use plantnav_eval::{EvalError, EvalOptions, ModelEntry, default_python, evaluate, write_report};
use plantnav_sim::evaluation::EvalSetConfig;

fn options(work: &Path) -> EvalOptions {
    EvalOptions {
        set: EvalSetConfig { test_frames: 3, support_pairs: 3, collateral_frames: 2, ..Default::default() },
        models: vec![ModelEntry::for_margin(0.0), ModelEntry::for_margin(0.1)],
        main_margin: 0.1,
        work_dir: work.to_path_buf(),
        python: Some(default_python()),
        md_epochs: 2,
        cost_repeats: 2,
        threads: 2,
    }
}

fn check(s: &ClassScores, what: &str) {
    for v in s.iou.iter().chain(&s.recall).chain(&s.precision).chain([&s.miou]) {
        assert!(v.is_finite() && (0.0..=1.0).contains(v), "{what}: {v}");
    }
}

#[test]
fn the_reduced_evaluation_runs_end_to_end() {
    let work = tempfile::tempdir().unwrap();
    let opts = options(work.path());
    let mut steps = 0;
    let r = evaluate(&opts, &mut |_| steps += 1).unwrap();
    assert_eq!(steps, plantnav_eval::progress_steps(&opts));
    assert_eq!(r.models.len(), 2);
    for m in &r.models {
        for (s, what) in [
            (&m.before, "before"),
            (&m.noisy.map, "noisy map"),
            (&m.noisy.rap, "noisy rap"),
            (&m.clean.map, "clean map"),
            (&m.clean.rap, "clean rap"),
            (&m.rap_by_row, "rap, winning row"),
        ] {
            check(s, &format!("m {} {what}", m.margin));
        }
    }
    let main = r.main().unwrap();
    // The touches were on the unfamiliar variety the model misses: a row
    // imprinted from them must find more of the plants.
    assert!(main.noisy.rap.iou[0] > main.before.iou[0], "{:?} vs {:?}", main.noisy.rap.iou, main.before.iou);
    assert!(main.noisy.rap.recall[0] > main.before.recall[0]);
    // Every kind of real obstacle is scored, before and after, as shares.
    let c = &main.collateral;
    for part in ["box", "shelf", "pot", "pipe", "person"] {
        assert!(c.pixels[part] > 0, "{part} not in the collateral frames");
        for shares in [&c.before, &c.noisy[0], &c.noisy[1], &c.clean[0], &c.clean[1]] {
            assert!((0.0..=1.0).contains(&shares[part]), "{part}: {shares:?}");
        }
    }
    // The noisy masks are mostly plant (the hand and arm leave them,
    // `touch::without_foreground`); the clean ones are their plant part.
    let m = &r.masks;
    assert!(m.noisy_plant_share >= 0.8 && m.clean_pixels > 0.0 && m.clean_pixels <= m.noisy_pixels, "{m:?}");

    let md = r.md.as_ref().expect("MD ran");
    for run in [&md.noisy, &md.clean] {
        assert_eq!(run.epochs.len(), 3);
        assert!((1..=2).contains(&run.best_epoch));
        run.epochs.iter().for_each(|e| check(&e.scores, "md"));
        assert!(run.train_s > 0.0 && run.rss_growth_mb >= 0.0);
    }
    // JAX's forward pass before fine-tuning scores what ONNX Runtime + the
    // Rust head score: the two implementations agree.
    let e0 = md.noisy.epochs[0].scores.miou;
    assert!((e0 - main.before.miou).abs() < 0.005, "JAX {e0} vs Rust {}", main.before.miou);
    assert!(r.cost.with_inference_ms > r.cost.imprint_ms && r.cost.imprint_ms > 0.0, "{:?}", r.cost);
    // The 3 support images' features alone are 3 × 80 × 60 × 32 floats.
    assert!(r.cost.held_mb > 1.8 && r.cost.memory_mb() >= r.cost.held_mb, "{:?}", r.cost);

    let report = work.path().join("docs/EVALUATION.md");
    write_report(&r, &work.path().join("results.json"), &report, opts.python.as_deref()).unwrap();
    let text = std::fs::read_to_string(&report).unwrap();
    for heading in
        ["## Table I", "## Table II", "## Table III", "## Collateral", "evaluation_iou.png", "WI-RAP", "MD (best epoch"]
    {
        assert!(text.contains(heading), "report lacks {heading}");
    }
    let png = image::open(work.path().join("docs/evaluation_iou.png")).unwrap();
    assert!(png.width() > 400 && png.height() > 200);
}

#[test]
fn a_missing_sweep_model_is_named_before_anything_runs() {
    let work = tempfile::tempdir().unwrap();
    let mut opts = options(work.path());
    opts.models.push(ModelEntry::for_margin(0.7));
    let e = evaluate(&opts, &mut |_| panic!("nothing should run")).unwrap_err();
    assert!(matches!(e, EvalError::Model { .. }), "{e}");
    assert!(e.to_string().contains("m0.7") && e.to_string().contains("sweep.py"), "{e}");
}

#[test]
fn the_main_margin_must_be_among_the_models() {
    let work = tempfile::tempdir().unwrap();
    let opts = EvalOptions { main_margin: 0.3, ..options(work.path()) };
    let e = evaluate(&opts, &mut |_| ()).unwrap_err();
    assert!(e.to_string().contains("main margin 0.3"), "{e}");
}

#[test]
fn a_broken_python_is_a_clear_error() {
    let work = tempfile::tempdir().unwrap();
    let mut opts = options(work.path());
    opts.set = EvalSetConfig { test_frames: 1, support_pairs: 1, collateral_frames: 1, ..Default::default() };
    opts.models = vec![ModelEntry::for_margin(0.1)];
    opts.python = Some("/nonexistent/python".into());
    let e = evaluate(&opts, &mut |_| ()).unwrap_err();
    assert!(matches!(e, EvalError::Md(_)) && e.to_string().contains("/nonexistent/python"), "{e}");
}
