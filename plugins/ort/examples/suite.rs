//! Runs every scenario of a folder (default `sim_scenarios/suite/`) with the
//! shipped network and prints one table row each: blocked, stuck events,
//! touches, imprints, guard decisions, goal, real obstacles freed or
//! planned through, the touch frame's artificial pixels called plant, time
//! and whether every expectation held.
//!
//! With `--cross`, a second pass runs every scenario again from the union
//! of every imprinted row the first pass saved (heads × scenarios: under
//! the head's class-sum rule the union turns at least as much into plant
//! as any one of the heads).
//!
//! `cargo run --release -p plantnav-ort --example suite -- [FOLDER] [--method rap|map] [--head H] [--save-heads DIR] [--cross] [--train-before-touch] [--people]`

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use plantnav::head::{CosineHead, RowOrigin};
use plantnav::imprint::ImprintMethod;
use plantnav::log_sink::NullSink;
use plantnav::refine::GuardDecision;
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::runner::{RunOptions, TruthCheck, run_with_model};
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
    /// Folder of the model to run (`plantnav_scene.onnx` and its head);
    /// default: the shipped model in `models/`.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"))]
    model: PathBuf,
    /// Start every scenario from this head instead of the model's own.
    #[arg(long)]
    head: Option<PathBuf>,
    /// Save each scenario's refined head here as `<scenario>.head.json`.
    #[arg(long)]
    save_heads: Option<PathBuf>,
    /// Then run every scenario from the union of all the saved heads.
    #[arg(long)]
    cross: bool,
    /// Train every refinement on the frames from before the hand came
    /// (`refine.train_before_touch`).
    #[arg(long)]
    train_before_touch: bool,
    /// Give the navigator a person detector's mask with every frame.
    #[arg(long)]
    people: bool,
}

struct Suite {
    files: Vec<PathBuf>,
    model: OrtSceneModel,
    method: Option<ImprintMethod>,
    train_before_touch: bool,
    people: bool,
}

impl Suite {
    /// One table; `true` when every expectation held.
    fn table(&mut self, head: &CosineHead, save_heads: Option<&Path>) -> Result<bool, String> {
        println!(
            "| scenario | method | blocked | stuck | touches | imprints | guard (acc/narrow/rej) | ignored | goal | obstacles freed | planned through obstacles | artificial called plant % | time s | expectations |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        let mut all_hold = true;
        for file in &self.files {
            let mut scenario = Scenario::load(file).map_err(|e| format!("{}: {e}", file.display()))?;
            let method = match &mut scenario.spec.model {
                ModelSpec::Network(n) => {
                    n.refine.method = self.method.unwrap_or(n.refine.method);
                    n.refine.train_before_touch |= self.train_before_touch;
                    n.refine.method.name()
                }
                ModelSpec::Oracle(_) => "oracle",
            };
            let head_out = save_heads.map(|d| d.join(format!("{}.head.json", scenario.spec.name)));
            let options = RunOptions { head_out, person_detector: self.people, ..Default::default() };
            let clock = Instant::now();
            let r = run_with_model(&scenario, &options, &mut NullSink, &mut self.model, head.clone())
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
            let collateral = r.refine_checks.last().map_or("-".to_string(), collateral_by_part);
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
}

/// `base` with every imprinted row of the heads saved in `dir`.
fn union_of(base: &CosineHead, dir: &Path) -> Result<CosineHead, String> {
    let mut union = base.clone();
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(".head.json"))
        .collect();
    files.sort();
    for f in &files {
        let head = CosineHead::load(f).map_err(|e| e.to_string())?;
        for row in head.rows().iter().filter(|r| r.origin == RowOrigin::Imprinted) {
            union.push_row(row.clone()).map_err(|e| e.to_string())?;
        }
    }
    println!("\nThe union of {} saved heads: {} imprinted rows\n", files.len(), union.imprinted_rows());
    Ok(union)
}

fn run(args: Args) -> Result<bool, String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(&args.folder)
        .map_err(|e| format!("{}: {e}", args.folder.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let method = match args.method.as_deref() {
        None => None,
        Some("rap") => Some(ImprintMethod::Rap),
        Some("map") => Some(ImprintMethod::Map),
        Some(other) => return Err(format!("--method {other}: expected rap or map")),
    };
    let shipped = ModelFiles::in_dir(&args.model);
    let model = OrtSceneModel::load(&OrtConfig::new(&shipped.onnx)).map_err(|e| e.to_string())?;
    let base = CosineHead::load(args.head.as_ref().unwrap_or(&shipped.head)).map_err(|e| e.to_string())?;
    let mut suite = Suite { files, model, method, train_before_touch: args.train_before_touch, people: args.people };
    let scratch = tempfile::tempdir().map_err(|e| e.to_string())?;
    let saved = args.save_heads.clone().or_else(|| args.cross.then(|| scratch.path().to_path_buf()));
    let mut all_hold = suite.table(&base, saved.as_deref())?;
    if let (true, Some(dir)) = (args.cross, &saved) {
        let union = union_of(&base, dir)?;
        all_hold &= suite.table(&union, None)?;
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

/// The share of artificial-object pixels called plant on the last touch
/// frame, with the parts above 0.5 % named (e.g. `12.6 (person 30.1)`).
fn collateral_by_part(c: &TruthCheck) -> String {
    let named: Vec<String> =
        c.objects_called_plant(0.005).iter().map(|(p, s)| format!("{} {:.1}", p.name(), s * 100.0)).collect();
    let total = format!("{:.1}", c.obstacle_as_plant * 100.0);
    if named.is_empty() { total } else { format!("{total} ({})", named.join(", ")) }
}
