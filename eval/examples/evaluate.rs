//! The seed paper's comparison on simulator data: Before, MD, WI-MAP and
//! WI-RAP, imprinting's cost against MD's, and the margin sweep; writes
//! `docs/EVALUATION.md` and `docs/evaluation_iou.png`.
//!
//! `cargo run --release -p plantnav-eval --example evaluate`
//!
//! Needs Python with the packages of `training/requirements.txt` for MD
//! and the plot (`--python`, default `$PLANTNAV_PYTHON`, else
//! `target/python/bin/python` from `cargo xtask setup`, else `python3`),
//! and the sweep models in `models/sweep/m<m>/` (`python
//! training/sweep.py`); m = 0.1 is the shipped model.

use std::path::PathBuf;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use plantnav_eval::{EvalOptions, ModelEntry, default_python, evaluate, progress_steps, write_report};
use plantnav_sim::evaluation::EvalSetConfig;

#[derive(Parser)]
#[command(about = "Before / MD / WI-MAP / WI-RAP on the simulator's evaluation set")]
struct Args {
    /// Held-out test frames.
    #[arg(long, default_value_t = 15)]
    test_frames: usize,
    /// Support (image, mask) pairs.
    #[arg(long, default_value_t = 5)]
    support: usize,
    /// Collateral frames (every kind of real obstacle in view).
    #[arg(long, default_value_t = 10)]
    collateral_frames: usize,
    /// Seed of the set.
    #[arg(long, default_value_t = 3)]
    seed: u64,
    /// Margins of the sweep (0.1 is the shipped model; the others live in models/sweep/m<m>/).
    #[arg(long, value_delimiter = ',', default_value = "0.0,0.1,0.2,0.3,0.4,0.5")]
    margins: Vec<f64>,
    /// MD epochs.
    #[arg(long, default_value_t = 15)]
    md_epochs: usize,
    /// Skip MD and the plot (no Python needed).
    #[arg(long)]
    no_python: bool,
    /// Python with JAX.
    #[arg(long)]
    python: Option<PathBuf>,
    /// Working folder.
    #[arg(long, default_value = "target/evaluation")]
    work_dir: PathBuf,
    /// The report (its plot goes beside it).
    #[arg(long, default_value = "docs/EVALUATION.md")]
    report: PathBuf,
    /// ONNX Runtime threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let models = args.margins.iter().map(|&m| ModelEntry::for_margin(m)).collect();
    let python = (!args.no_python).then(|| args.python.clone().unwrap_or_else(default_python));
    let options = EvalOptions {
        set: EvalSetConfig {
            test_frames: args.test_frames,
            support_pairs: args.support,
            collateral_frames: args.collateral_frames,
            seed: args.seed,
            ..Default::default()
        },
        models,
        main_margin: 0.1,
        work_dir: args.work_dir.clone(),
        python: python.clone(),
        md_epochs: args.md_epochs,
        cost_repeats: 5,
        threads: args.threads,
    };
    let bar = ProgressBar::new(progress_steps(&options));
    bar.set_style(ProgressStyle::with_template("{msg:>8} [{bar:30}] {pos}/{len} {elapsed}")?);
    let results = evaluate(&options, &mut |step| {
        bar.set_message(step.to_string());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    write_report(&results, &args.work_dir.join("results.json"), &args.report, python.as_deref())?;
    let main = results.main().ok_or("no main model")?;
    println!(
        "mIoU (noisy masks): Before {:.2}, WI-MAP {:.2}, WI-RAP {:.2}{}",
        main.before.miou * 100.0,
        main.noisy.map.miou * 100.0,
        main.noisy.rap.miou * 100.0,
        results
            .md
            .as_ref()
            .and_then(|m| m.noisy.best())
            .map_or(String::new(), |b| format!(", MD {:.2}", b.miou * 100.0))
    );
    println!(
        "WI-RAP {:.1} ms from images, {:.3} ms from cached features; report {}",
        results.cost.with_inference_ms,
        results.cost.imprint_ms,
        args.report.display()
    );
    Ok(())
}
