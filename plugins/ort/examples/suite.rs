//! Runs every scenario of a folder (default `sim_scenarios/suite/`) with the
//! shipped network and prints one table row each: blocked, stuck events,
//! touches, imprints, guard decisions, goal, real obstacles freed or
//! planned through, the touch frame's artificial pixels called plant, time
//! and whether every expectation held.
//!
//! `cargo run --release -p plantnav-ort --example suite -- [FOLDER] [--method rap|map]`

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use plantnav::head::CosineHead;
use plantnav::imprint::ImprintMethod;
use plantnav::log_sink::NullSink;
use plantnav::refine::GuardDecision;
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::runner::{RunOptions, run_with_model};
use plantnav_sim::scenario::{ModelSpec, Scenario};

#[derive(Parser)]
#[command(about = "plantnav scenario suite: one row per scenario")]
struct Args {
    /// Folder of scenario files.
    #[arg(default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../sim_scenarios/suite"))]
    folder: PathBuf,
    /// Imprinting for every scenario (default: each scenario's own).
    #[arg(long)]
    method: Option<String>,
}

fn run(args: Args) -> Result<bool, String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(&args.folder)
        .map_err(|e| format!("{}: {e}", args.folder.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let shipped = ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"));
    let mut model = OrtSceneModel::load(&OrtConfig::new(&shipped.onnx)).map_err(|e| e.to_string())?;
    let base = CosineHead::load(&shipped.head).map_err(|e| e.to_string())?;
    println!(
        "| scenario | method | blocked | stuck | touches | imprints | guard (acc/narrow/rej) | ignored | goal | obstacles freed | planned through obstacles | artificial called plant % | time s | expectations |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut all_hold = true;
    for file in &files {
        let mut scenario = Scenario::load(file).map_err(|e| format!("{}: {e}", file.display()))?;
        if let (Some(m), ModelSpec::Network(n)) = (&args.method, &mut scenario.spec.model) {
            n.refine.method = if m == "map" { ImprintMethod::Map } else { ImprintMethod::Rap };
        }
        let method = match &scenario.spec.model {
            ModelSpec::Network(n) => n.refine.method.name(),
            ModelSpec::Oracle(_) => "oracle",
        };
        let clock = Instant::now();
        let r = run_with_model(&scenario, &RunOptions::default(), &mut NullSink, &mut model, base.clone())
            .map_err(|e| format!("{}: {e}", file.display()))?;
        let secs = clock.elapsed().as_secs_f64();
        let count = |f: fn(&GuardDecision) -> bool| r.refine_reports.iter().filter(|x| f(&x.guard)).count();
        let guard = format!(
            "{}/{}/{}",
            count(|g| matches!(g, GuardDecision::Accepted { .. })),
            count(|g| matches!(g, GuardDecision::Narrowed { .. })),
            count(|g| matches!(g, GuardDecision::Rejected { .. }))
        );
        let ignored: Vec<String> = r.touches_ignored.iter().map(|(why, n)| format!("{why:?} {n}")).collect();
        let collateral =
            r.refine_checks.last().map_or("-".to_string(), |c| format!("{:.1}", c.obstacle_as_plant * 100.0));
        let failures = r.failures(&scenario);
        all_hold &= failures.is_empty();
        println!(
            "| {} | {method} | {} | {} | {} | {} | {guard} | {} | {} | {} | {} | {collateral} | {secs:.0} | {} |",
            scenario.spec.name,
            r.blocked_before_refinement,
            r.stuck_events.len(),
            r.touched_parts,
            r.refinements,
            if ignored.is_empty() { "-".to_string() } else { ignored.join(", ") },
            r.goal_reached,
            r.obstacles_freed.len(),
            r.obstacles_planned_through.len(),
            if failures.is_empty() { "hold".to_string() } else { failures.join("; ") }
        );
    }
    Ok(all_hold)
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
