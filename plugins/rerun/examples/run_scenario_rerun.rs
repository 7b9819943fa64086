//! The scenario runner with Rerun: like plantnav's `run_scenario` example,
//! and `--rerun FILE.rrd` saves a recording, `--rerun-connect URL` streams
//! to a running viewer (e.g. `rerun+http://127.0.0.1:9876/proxy`). Without
//! either, nothing of Rerun runs.
//!
//! `cargo run --release -p plantnav-rerun --example run_scenario_rerun -- sim_scenarios/overgrown_row_end.toml --rerun out.rrd`

use std::path::PathBuf;

use clap::Parser;
use plantnav::log_sink::{LogSink, NullSink};
use plantnav::sim::runner::{RunOptions, run_file_with_sink};
use plantnav_rerun::RerunSink;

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
        Some(s) => run_file_with_sink(&args.scenario, &options, s as &mut dyn LogSink),
        None => run_file_with_sink(&args.scenario, &options, &mut NullSink),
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
