//! The scenario runner with Rerun: like plantnav's `run_scenario` example,
//! and `--rerun FILE.rrd` saves a recording, `--rerun-connect URL` streams
//! to a running viewer (e.g. `rerun+http://127.0.0.1:9876/proxy`). Without
//! either, nothing of Rerun runs. Network scenarios (`model.kind =
//! "network"`, e.g. the demo's `row_end_touch.toml`) run with the shipped
//! model through plantnav-ort, with the touch, the masks and the imprint
//! decisions in the recording.
//!
//! `cargo run --release -p plantnav-rerun --example run_scenario_rerun -- sim_scenarios/row_end_touch.toml --rerun out.rrd`

use std::path::PathBuf;

use clap::Parser;
use plantnav::head::CosineHead;
use plantnav::log_sink::{LogSink, NullSink};
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_rerun::RerunSink;
use plantnav_sim::runner::{Report, RunOptions, run_with_model, run_with_sink};
use plantnav_sim::scenario::{ModelSpec, Scenario};

/// The repository's shipped model.
fn shipped() -> ModelFiles {
    ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))
}

#[derive(Parser)]
#[command(about = "Run a plantnav simulator scenario, optionally recorded in Rerun")]
struct Args {
    /// The scenario file.
    scenario: PathBuf,
    /// Folder for the PNGs.
    #[arg(long, default_value = "target/scenarios")]
    out: PathBuf,
    /// Stop after this many steps.
    #[arg(long)]
    max_steps: Option<usize>,
    /// Save a Rerun recording here.
    #[arg(long, conflicts_with = "rerun_connect")]
    rerun: Option<PathBuf>,
    /// Stream to a Rerun viewer at this URL.
    #[arg(long)]
    rerun_connect: Option<String>,
}

/// An oracle scenario as it is; a network scenario with the shipped model.
fn run(
    path: &std::path::Path,
    options: &RunOptions,
    sink: &mut dyn LogSink,
) -> Result<(Scenario, Report), Box<dyn std::error::Error>> {
    let scenario = Scenario::load(path)?;
    let report = match &scenario.spec.model {
        ModelSpec::Oracle(_) => run_with_sink(&scenario, options, sink)?,
        ModelSpec::Network(_) => {
            let mut model = OrtSceneModel::load(&OrtConfig::new(shipped().onnx))?;
            let head = CosineHead::load(&shipped().head)?;
            run_with_model(&scenario, options, sink, &mut model, head)?
        }
    };
    Ok((scenario, report))
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let sink = match (&args.rerun, &args.rerun_connect) {
        (Some(path), _) => RerunSink::save(path).map(Some),
        (None, Some(url)) => RerunSink::connect(url).map(Some),
        (None, None) => Ok(None),
    };
    let mut sink = match sink {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let options = RunOptions { output_dir: Some(args.out), max_steps: args.max_steps, ..Default::default() };
    let result = match &mut sink {
        Some(s) => run(&args.scenario, &options, s as &mut dyn LogSink),
        None => run(&args.scenario, &options, &mut NullSink),
    };
    if let Some(s) = &sink {
        s.flush();
    }
    match result {
        Ok((scenario, report)) => {
            print!("{report}");
            let failures = report.failures(&scenario);
            for f in &failures {
                println!("  EXPECTATION FAILED: {f}");
            }
            if failures.is_empty() { std::process::ExitCode::SUCCESS } else { std::process::ExitCode::FAILURE }
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(2)
        }
    }
}
