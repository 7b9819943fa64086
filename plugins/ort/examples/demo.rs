//! The greenhouse demo: the shipped network drives the robot into a row end
//! overgrown by a variety it never saw; it gets stuck, a person touches the
//! plants, the head is refined by weight imprinting, the cached keyframes
//! are replayed, the path opens and the robot reaches the goal. Prints what
//! happened with timings and writes the costmaps before and after as PNGs.
//!
//! `cargo xtask demo` (or `cargo run --release -p plantnav-ort --example demo -- [SCENARIO] [--method map]`)

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use plantnav::head::CosineHead;
use plantnav::imprint::ImprintMethod;
use plantnav::log_sink::NullSink;
use plantnav_ort::{OrtConfig, OrtSceneModel};
use plantnav_sim::runner::{RunOptions, run_with_model};
use plantnav_sim::scenario::{ModelSpec, Scenario};

#[derive(Parser)]
#[command(about = "plantnav greenhouse demo: stuck, touch, imprint, path cleared")]
struct Args {
    /// The scenario (a `kind = "network"` model).
    #[arg(default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../sim_scenarios/row_end_touch.toml"))]
    scenario: PathBuf,
    /// The ONNX model.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/plantnav_scene.onnx"))]
    model: PathBuf,
    /// The cosine head to start from (a refined head saved earlier reloads here).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/plantnav_scene.head.json"))]
    head: PathBuf,
    /// Imprinting: rap (WI-RAP) or map (WI-MAP); default: the scenario's.
    #[arg(long)]
    method: Option<String>,
    /// Folder for the PNGs and the refined head.
    #[arg(long, default_value = "target/demo")]
    out: PathBuf,
    /// Print the robot's state every step.
    #[arg(long)]
    trace: bool,
    /// Give the navigator a person detector's mask with every frame.
    #[arg(long)]
    people: bool,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
}

fn run(args: Args) -> Result<bool, String> {
    let mut scenario = Scenario::load(&args.scenario).map_err(|e| e.to_string())?;
    if let Some(m) = &args.method {
        let ModelSpec::Network(n) = &mut scenario.spec.model else {
            return Err(format!("{}: not a network scenario", args.scenario.display()));
        };
        n.refine.method = match m.as_str() {
            "rap" => ImprintMethod::Rap,
            "map" => ImprintMethod::Map,
            other => return Err(format!("--method {other}: expected rap or map")),
        };
    }
    let mut config = OrtConfig::new(&args.model);
    config.threads = args.threads;
    let mut model = OrtSceneModel::load(&config).map_err(|e| e.to_string())?;
    let head = CosineHead::load(&args.head).map_err(|e| e.to_string())?;
    model.check_head(&head).map_err(|e| e.to_string())?;
    println!(
        "model {} (D = {}), head {} ({} rows, {} imprinted)",
        args.model.display(),
        head.dim(),
        args.head.display(),
        head.rows().len(),
        head.imprinted_rows()
    );
    let head_out = args.out.join(format!("{}_refined_head.json", scenario.spec.name));
    let options = RunOptions {
        output_dir: Some(args.out.clone()),
        head_out: Some(head_out.clone()),
        trace: args.trace,
        person_detector: args.people,
        ..Default::default()
    };
    let report = run_with_model(&scenario, &options, &mut NullSink, &mut model, head).map_err(|e| e.to_string())?;
    print!("{report}");
    if report.refinements > 0 {
        println!("  refined head saved to {} (reload it with --head {})", head_out.display(), shown(&head_out));
    }
    let failures = report.failures(&scenario);
    for f in &failures {
        println!("  EXPECTATION FAILED: {f}");
    }
    if failures.is_empty() {
        println!("  expectations: all hold");
    }
    Ok(failures.is_empty())
}

fn shown(p: &Path) -> String {
    p.display().to_string()
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
