//! A campaign: N generated greenhouse bays (`plantnav_sim::campaign`), each
//! run with the shipped network in a process of its own (a crash or a hang
//! stops only that one), judged by ground truth. Results go to
//! `<out>/results.jsonl`, one line per scenario; a run started again skips
//! the indices already there. Then the report: pass rates, touches per
//! blockage, real obstacles freed or planned through, stuck events,
//! collateral, time per scenario, and the failures with a command that
//! reproduces each.
//!
//! `cargo xtask campaign --count N --seed S [--jobs J]`, or
//! `cargo run --release -p plantnav-ort --example campaign -- --count N --seed S [--jobs J] [--out DIR] [--report FILE] [--no-people]`

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use plantnav::head::CosineHead;
use plantnav::log_sink::NullSink;
use plantnav::stats::quantile;
use plantnav_ort::{ModelFiles, OrtConfig, OrtSceneModel};
use plantnav_sim::Variety;
use plantnav_sim::campaign;
use plantnav_sim::runner::{RunOptions, run_with_model};
use plantnav_sim::scenario::Scenario;
use serde::{Deserialize, Serialize};

#[derive(Parser)]
#[command(about = "plantnav campaign: generated greenhouses judged by ground truth")]
struct Args {
    /// How many scenarios.
    #[arg(long, default_value_t = 10)]
    count: u64,
    /// The campaign's seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Scenarios run at once (each its own process, ONNX Runtime on one thread).
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Folder for the scenario files, `results.jsonl` and `report.md`.
    #[arg(long, default_value = "target/campaign")]
    out: PathBuf,
    /// Also write the report here (e.g. docs/CAMPAIGN.md).
    #[arg(long)]
    report: Option<PathBuf>,
    /// A scenario process's wall-clock limit, seconds.
    #[arg(long, default_value_t = 600)]
    timeout: u64,
    /// Run one scenario file and print its result as one JSON line (what
    /// the campaign's processes do).
    #[arg(long)]
    one: Option<PathBuf>,
    /// ONNX Runtime intra-op threads (with --one).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Run without a person detector. By default the navigator gets its
    /// mask with every frame (the rendered person pixels,
    /// `RunOptions::person_detector`), as a robot among people would:
    /// without one, nothing but appearance keeps a bystander standing in
    /// the foliage out of a refined row.
    #[arg(long)]
    no_people: bool,
    /// Only write the scenario files (all `count` of them) and exit: a
    /// failure's reproduce command needs its file, not the runs before it.
    #[arg(long)]
    write_only: bool,
}

impl Args {
    /// Whether the navigator gets a person detector's mask.
    fn people(&self) -> bool {
        !self.no_people
    }
}

/// One scenario's outcome, as a line of results.jsonl.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Outcome {
    index: u64,
    name: String,
    file: String,
    /// The ground truth says a leaves-only way exists.
    reachable: bool,
    goal_reached: bool,
    /// Overgrown row ends (blockages the touch budget is counted by).
    blockages: usize,
    /// The varieties of those overgrown ends, sorted, each once.
    #[serde(default)]
    overgrowth: Vec<String>,
    touches: usize,
    stuck_events: usize,
    /// Holds for something that moved into the path.
    #[serde(default)]
    waits: usize,
    refinements: usize,
    obstacles_freed: usize,
    /// Freed cells no path could reach (walled off by lethal cells): not failures.
    #[serde(default)]
    obstacles_walled_off: usize,
    obstacles_planned_through: usize,
    /// Obstacle cells a plan entered while only the leaves in front of
    /// them were seen (reported, not failed).
    #[serde(default)]
    obstacles_entered_hidden: usize,
    /// Cells where the robot's body met something rigid.
    #[serde(default)]
    contacts: usize,
    /// Of those, places where it met a person (a failure).
    #[serde(default)]
    people_met: usize,
    named_wrongly: usize,
    /// Cells named for touching where the helper stood (the helper is
    /// neither a bystander nor a plant; counted apart).
    #[serde(default)]
    helper_named: usize,
    /// Lethal cells blocking the way at the end (0 with a path).
    #[serde(default)]
    blocked_at_end: usize,
    /// Of those, cells lethal by a person's voxels where no one stands.
    #[serde(default)]
    person_phantoms: usize,
    /// The lethal voxels of those cells: leaves seen in the last 3 s,
    /// leaves not, nothing within 5 cm, objects (`EndVoxels`).
    #[serde(default)]
    end_voxels: [usize; 4],
    /// Artificial-object pixels called plant on the last touch frame, %.
    collateral: Option<f64>,
    failures: Vec<String>,
    sim_s: f64,
    wall_s: f64,
    /// The process failed (panic, error, timeout): why.
    crashed: Option<String>,
}

fn run_one(path: &Path, threads: usize, people: bool) -> Result<Outcome, Box<dyn std::error::Error>> {
    let clock = Instant::now();
    let scenario = Scenario::load(path)?;
    let files = ModelFiles::in_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"));
    let mut model = OrtSceneModel::load(&OrtConfig { threads, ..OrtConfig::new(files.onnx) })?;
    let head = CosineHead::load(&files.head)?;
    let options = RunOptions { person_detector: people, ..Default::default() };
    let r = run_with_model(&scenario, &options, &mut NullSink, &mut model, head)?;
    Ok(Outcome {
        index: 0,
        name: scenario.spec.name.clone(),
        file: path.display().to_string(),
        reachable: scenario.spec.expect.goal_reached.unwrap_or(false),
        goal_reached: r.goal_reached,
        blockages: scenario.world.rows.iter().filter(|row| row.end_overgrowth > 0.0).count(),
        overgrowth: {
            let mut v: Vec<String> = scenario
                .world
                .rows
                .iter()
                .filter_map(|r| r.overgrowth_variety())
                .map(|v| v.name().to_string())
                .collect();
            v.sort();
            v.dedup();
            v
        },
        touches: r.touched_parts,
        stuck_events: r.stuck_events.len(),
        waits: r.waits.0,
        refinements: r.refinements,
        obstacles_freed: r.obstacles_freed.len(),
        obstacles_walled_off: r.obstacles_walled_off.len(),
        obstacles_planned_through: r.obstacles_planned_through.len(),
        obstacles_entered_hidden: r.obstacles_entered_hidden.len(),
        contacts: r.contacts.len(),
        people_met: r.people_met.len(),
        named_wrongly: r.named_wrongly.len(),
        helper_named: r.helper_named.len(),
        blocked_at_end: r.blocked_at_end,
        person_phantoms: r.person_phantoms.len(),
        end_voxels: {
            let e = r.end_voxels;
            [e.leaves_seen, e.leaves_unseen, e.nothing_there, e.objects]
        },
        collateral: r.refine_checks.last().map(|c| c.obstacle_as_plant * 100.0),
        failures: r.failures(&scenario),
        sim_s: r.sim_time,
        wall_s: clock.elapsed().as_secs_f64(),
        crashed: None,
    })
}

/// Generates bay `index` of campaign `seed` and writes its files into `dir`.
fn write_scenario(seed: u64, index: u64, dir: &Path) -> Result<PathBuf, plantnav_sim::SimError> {
    campaign::generate(seed, index).and_then(|s| campaign::write(&s, dir))
}

fn read_results(path: &Path) -> BTreeMap<u64, Outcome> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines().filter_map(|l| serde_json::from_str::<Outcome>(l).ok()).map(|o| (o.index, o)).collect()
}

/// Runs one scenario file in its own process; its log (stderr) goes to
/// `<file>.log`, so nothing it writes can fill a pipe and stall it.
fn spawn(exe: &Path, file: &Path, people: bool) -> std::io::Result<std::process::Child> {
    let log = std::fs::File::create(file.with_extension("log"))?;
    let mut command = Command::new(exe);
    command.arg("--one").arg(file);
    if !people {
        command.arg("--no-people");
    }
    command.stdout(Stdio::piped()).stderr(log).spawn()
}

/// The outcome of a finished scenario process; a crash is an outcome too.
fn collect(child: std::process::Child, index: u64, name: &str, file: &Path, clock: Instant) -> Outcome {
    let output = child.wait_with_output();
    let crashed = |why: String| Outcome {
        index,
        name: name.to_string(),
        file: file.display().to_string(),
        reachable: false,
        goal_reached: false,
        blockages: 0,
        overgrowth: Vec::new(),
        touches: 0,
        stuck_events: 0,
        waits: 0,
        refinements: 0,
        obstacles_freed: 0,
        obstacles_walled_off: 0,
        obstacles_planned_through: 0,
        obstacles_entered_hidden: 0,
        contacts: 0,
        people_met: 0,
        named_wrongly: 0,
        helper_named: 0,
        blocked_at_end: 0,
        person_phantoms: 0,
        end_voxels: [0; 4],
        collateral: None,
        failures: vec![why.clone()],
        sim_s: 0.0,
        wall_s: clock.elapsed().as_secs_f64(),
        crashed: Some(why),
    };
    match output {
        Ok(o) if o.status.success() => {
            match String::from_utf8_lossy(&o.stdout).lines().last().map(serde_json::from_str::<Outcome>) {
                Some(Ok(mut out)) => {
                    out.index = index;
                    out
                }
                _ => crashed("no result line".into()),
            }
        }
        Ok(o) => {
            let err = std::fs::read_to_string(file.with_extension("log")).unwrap_or_default();
            let tail: Vec<&str> = err.lines().rev().take(3).collect();
            crashed(format!("exit {}: {}", o.status, tail.into_iter().rev().collect::<Vec<_>>().join(" | ")))
        }
        Err(e) => crashed(e.to_string()),
    }
}

fn report(args: &Args, results: &BTreeMap<u64, Outcome>) -> String {
    let all: Vec<&Outcome> = (0..args.count).filter_map(|i| results.get(&i)).collect();
    let n = all.len();
    let count = |f: &dyn Fn(&Outcome) -> bool| all.iter().filter(|o| f(o)).count();
    let reachable = count(&|o| o.reachable);
    let reached = count(&|o| o.reachable && o.goal_reached);
    let passed = count(&|o| o.failures.is_empty());
    let crashed = count(&|o| o.crashed.is_some());
    let freed: usize = all.iter().map(|o| o.obstacles_freed).sum();
    let entered: usize = all.iter().map(|o| o.obstacles_planned_through).sum();
    let walled: usize = all.iter().map(|o| o.obstacles_walled_off).sum();
    let hidden: usize = all.iter().map(|o| o.obstacles_entered_hidden).sum();
    let contacts: usize = all.iter().map(|o| o.contacts).sum();
    let contact_runs = count(&|o| o.contacts > 0);
    let people_met: usize = all.iter().map(|o| o.people_met).sum();
    let people_met_runs = count(&|o| o.people_met > 0);
    let named: usize = all.iter().map(|o| o.named_wrongly).sum();
    let helper: usize = all.iter().map(|o| o.helper_named).sum();
    let helper_runs = count(&|o| o.helper_named > 0);
    let missed_untouched = count(&|o| o.reachable && !o.goal_reached && o.touches == 0);
    let missed_touched = count(&|o| o.reachable && !o.goal_reached && o.touches > 0);
    let missed_blocked = count(&|o| o.reachable && !o.goal_reached && o.blocked_at_end > 0);
    let phantom_runs = count(&|o| o.reachable && !o.goal_reached && o.person_phantoms > 0);
    let phantom_only =
        count(&|o| o.reachable && !o.goal_reached && o.person_phantoms > 0 && o.person_phantoms == o.blocked_at_end);
    let phantoms: usize = all.iter().filter(|o| o.reachable && !o.goal_reached).map(|o| o.person_phantoms).sum();
    let mut end_voxels = [0usize; 4];
    for o in all.iter().filter(|o| o.reachable && !o.goal_reached) {
        for (sum, v) in end_voxels.iter_mut().zip(o.end_voxels) {
            *sum += v;
        }
    }
    let end_total: usize = end_voxels.iter().sum();
    let mut per_blockage: Vec<f64> =
        all.iter().filter(|o| o.blockages > 0).map(|o| o.touches as f64 / o.blockages as f64).collect();
    let mut stuck: Vec<f64> = all.iter().map(|o| o.stuck_events as f64).collect();
    let mut collateral: Vec<f64> = all.iter().filter_map(|o| o.collateral).collect();
    let mut wall: Vec<f64> = all.iter().map(|o| o.wall_s).collect();
    let q = |v: &mut Vec<f64>, p: f64| if v.is_empty() { f64::NAN } else { quantile(v.clone(), p) };
    let pct = |a: usize, b: usize| if b == 0 { 0.0 } else { 100.0 * a as f64 / b as f64 };
    let mut s = String::new();
    s += &format!("# Campaign: seed {}, {} of {} scenarios run\n\n", args.seed, n, args.count);
    s += if args.people() {
        "With a person detector: the navigator gets the rendered person pixels with every frame (`--no-people` runs without).\n\n"
    } else {
        "Without a person detector (`--no-people`).\n\n"
    };
    s += "Generated by `cargo xtask campaign` (`plugins/ort/examples/campaign.rs`, scenarios from `plantnav_sim::campaign`).\n\n";
    s += "| figure | value |\n|---|---|\n";
    s += &format!("| scenarios passing every check | {passed} of {n} ({:.1} %) |\n", pct(passed, n));
    s += &format!("| reachable goals reached | {reached} of {reachable} ({:.1} %) |\n", pct(reached, reachable));
    // The shipped model never saw the flowering variety: its bays are the
    // ones a touch must teach, the rest show the loop without that limit.
    let reached_where = |f: &dyn Fn(&Outcome) -> bool| {
        let (a, b) = (count(&|o| o.reachable && o.goal_reached && f(o)), count(&|o| o.reachable && f(o)));
        format!("{a} of {b} ({:.0} %)", pct(a, b))
    };
    let has = |o: &Outcome, v: &str| o.overgrowth.iter().any(|x| x == v);
    s += &format!(
        "| reachable goals reached, bays with flowering overgrowth (the variety the shipped model never saw) / without | \
         {} / {} |\n",
        reached_where(&|o| has(o, Variety::Flowering.name())),
        reached_where(&|o| !has(o, Variety::Flowering.name())),
    );
    let by_variety: Vec<String> = Variety::ALL
        .iter()
        .map(|v| format!("{} {}", v.name(), reached_where(&|o| has(o, v.name()))))
        .chain(std::iter::once(format!("none {}", reached_where(&|o| o.overgrowth.is_empty()))))
        .collect();
    s += &format!(
        "| reachable goals reached by the variety overgrowing a row end (a bay counts under each of its own) | {} |\n",
        by_variety.join(" / ")
    );
    s +=
        &format!("| reachable goals missed: with no touch / after touches | {missed_untouched} / {missed_touched} |\n");
    s += &format!(
        "| of the missed: blocked at the end / by a person's voxels where no one stands (cells) / by those alone | \
         {missed_blocked} / {phantom_runs} ({phantoms}) / {phantom_only} |\n"
    );
    s += &format!(
        "| of the missed: the lethal voxels closing the way at the end, leaves seen in the last 3 s / leaves not / \
         nothing within 5 cm / objects | {} |\n",
        end_voxels.map(|v| format!("{v} ({:.0} %)", pct(v, end_total))).join(" / ")
    );
    s += &format!("| real-obstacle cells freed | {freed} |\n");
    s += &format!("| freed cells no path could reach (walled off by lethal cells; not failures) | {walled} |\n");
    s += &format!("| real-obstacle cells entered by a plan | {entered} |\n");
    s += &format!(
        "| obstacle cells entered while only the leaves in front of them were seen (not failures) | {hidden} |\n"
    );
    s += &format!("| cells where the robot's body met something rigid (runs) | {contacts} ({contact_runs}) |\n");
    s += &format!("| of those, places where it met a person (runs) | {people_met} ({people_met_runs}) |\n");
    s += &format!("| cells named for touching that hold a person or object | {named} |\n");
    s += &format!("| cells named for touching where the helper stood (runs) | {helper} ({helper_runs}) |\n");
    s += &format!(
        "| touches per blockage, median / p90 | {:.1} / {:.1} |\n",
        q(&mut per_blockage, 0.5),
        q(&mut per_blockage, 0.9)
    );
    s += &format!("| stuck events, median / p90 | {:.0} / {:.0} |\n", q(&mut stuck, 0.5), q(&mut stuck, 0.9));
    s += &format!(
        "| artificial pixels called plant on the last touch frame, median / p90 | {:.1} % / {:.1} % |\n",
        q(&mut collateral, 0.5),
        q(&mut collateral, 0.9)
    );
    s += &format!(
        "| wall time per scenario, median / p90 | {:.1} s / {:.1} s |\n",
        q(&mut wall, 0.5),
        q(&mut wall, 0.9)
    );
    s += &format!("| processes that crashed or timed out | {crashed} |\n\n");
    let failing: Vec<&&Outcome> = all.iter().filter(|o| !o.failures.is_empty()).collect();
    if !failing.is_empty() {
        s += &format!(
            "## Failures\n\nThe files are the campaign's own (the same seed writes the same ones: on another checkout \
             write them first with `cargo xtask campaign --count {} --seed {} --write-only`).",
            args.count, args.seed
        );
        s += "\n\n| scenario | what failed | reproduce |\n|---|---|---|\n";
        for o in failing {
            let what = o.failures.join("; ").replace('|', "/");
            let people = if args.people() { " --people" } else { "" };
            s += &format!("| {} | {} | `cargo xtask demo -- {}{people}` |\n", o.name, what, o.file);
        }
    }
    s
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(file) = &args.one {
        return match run_one(file, args.threads, args.people()) {
            Ok(o) => {
                println!("{}", serde_json::to_string(&o).expect("an outcome serialises"));
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("{}: {e}", file.display());
                ExitCode::FAILURE
            }
        };
    }
    let dir = args.out.join("scenarios");
    if args.write_only {
        for index in 0..args.count {
            if let Err(e) = write_scenario(args.seed, index, &dir) {
                eprintln!("{}: {e}", campaign::name(args.seed, index));
                return ExitCode::FAILURE;
            }
        }
        println!("{} scenario files in {}", args.count, dir.display());
        return ExitCode::SUCCESS;
    }
    let results_path = args.out.join("results.jsonl");
    let mut results = read_results(&results_path);
    let todo: Vec<u64> = (0..args.count).filter(|i| !results.contains_key(i)).collect();
    let exe = std::env::current_exe().expect("the running program's path");
    let bar = ProgressBar::new(args.count).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} scenarios, {elapsed} ({eta} left) {msg}")
            .expect("a valid template"),
    );
    bar.set_position(args.count - todo.len() as u64);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("{}: {e}", dir.display());
        return ExitCode::FAILURE;
    }
    let mut file = match std::fs::OpenOptions::new().create(true).append(true).open(&results_path) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("{}: {e}", results_path.display());
            return ExitCode::FAILURE;
        }
    };
    let timeout = Duration::from_secs(args.timeout);
    let mut queue = todo.into_iter();
    let mut running: Vec<(u64, String, PathBuf, Instant, std::process::Child)> = Vec::new();
    loop {
        while running.len() < args.jobs.max(1) {
            let Some(index) = queue.next() else { break };
            let name = campaign::name(args.seed, index);
            let path = match write_scenario(args.seed, index, &dir) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("{name}: {e}");
                    return ExitCode::FAILURE;
                }
            };
            match spawn(&exe, &path, args.people()) {
                Ok(child) => running.push((index, name, path, Instant::now(), child)),
                Err(e) => {
                    eprintln!("{name}: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        let mut k = 0;
        while k < running.len() {
            let (_, _, _, started, child) = &mut running[k];
            let over = started.elapsed() > timeout;
            if over {
                let _ = child.kill();
            }
            if over || matches!(child.try_wait(), Ok(Some(_))) {
                let (index, name, path, started, child) = running.swap_remove(k);
                let mut out = collect(child, index, &name, &path, started);
                if over {
                    out.crashed = Some(format!("timed out after {} s", args.timeout));
                    out.failures = vec![format!("timed out after {} s", args.timeout)];
                }
                let line = serde_json::to_string(&out).expect("an outcome serialises");
                if let Err(e) = writeln!(file, "{line}") {
                    eprintln!("{}: {e}", results_path.display());
                    return ExitCode::FAILURE;
                }
                bar.set_message(if out.failures.is_empty() { String::new() } else { format!("{name} failed") });
                bar.inc(1);
                results.insert(index, out);
            } else {
                k += 1;
            }
        }
    }
    bar.finish();
    let text = report(&args, &results);
    print!("{text}");
    for path in std::iter::once(args.out.join("report.md")).chain(args.report.clone()) {
        if let Err(e) = plantnav::atomic_file::write_atomically(&path, text.as_bytes()) {
            eprintln!("{}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    let unsafe_runs = results.values().any(|o| o.obstacles_freed > 0 || o.obstacles_planned_through > 0);
    if unsafe_runs { ExitCode::FAILURE } else { ExitCode::SUCCESS }
}
