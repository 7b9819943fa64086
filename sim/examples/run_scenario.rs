//! Runs a scenario file and prints its report; writes the costmap before
//! and after (with the path) and the camera's RGB and labels at the stuck
//! moment as PNGs.
//!
//! `cargo run --release --example run_scenario -- sim_scenarios/open_aisle.toml [--out DIR]`

use std::path::PathBuf;

use clap::Parser;
use plantnav_sim::runner::{RunOptions, run_file};

#[derive(Parser)]
#[command(about = "Run a plantnav simulator scenario")]
struct Args {
    /// The scenario file.
    scenario: PathBuf,
    /// Folder for the PNGs.
    #[arg(long, default_value = "target/scenarios")]
    out: PathBuf,
    /// Stop after this many steps.
    #[arg(long)]
    max_steps: Option<usize>,
    /// Print the robot's state every step.
    #[arg(long)]
    trace: bool,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let options =
        RunOptions { output_dir: Some(args.out), max_steps: args.max_steps, trace: args.trace, ..Default::default() };
    match run_file(&args.scenario, &options) {
        Ok((scenario, report)) => {
            print!("{report}");
            let failures = report.failures(&scenario);
            if failures.is_empty() {
                println!("  expectations: all hold");
                std::process::ExitCode::SUCCESS
            } else {
                for f in &failures {
                    println!("  EXPECTATION FAILED: {f}");
                }
                std::process::ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(2)
        }
    }
}
