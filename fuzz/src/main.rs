//! `cargo xtask fuzz [SECONDS] [--target NAME]…`: runs every fuzz target
//! (or the named ones) for SECONDS each, after replaying its saved
//! crashes; prints how long each ran clean. A failing input is shrunk and
//! saved under `fuzz/crashes/<target>/`, and the run exits with 1.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use plantnav_fuzz::{fuzz, replay_crashes, targets};

#[derive(Parser)]
#[command(about = "Fuzz plantnav's parsers and entry points")]
struct Args {
    /// Seconds per target.
    #[arg(default_value_t = 60.0)]
    seconds: f64,
    /// Only these targets (repeatable); `--list` names them.
    #[arg(long = "target")]
    targets: Vec<String>,
    /// The random seed of the first batch.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// List the targets and stop.
    #[arg(long)]
    list: bool,
    /// Run this one input through the (single) `--target` and stop: a
    /// saved crash, with its panic and backtrace (`RUST_BACKTRACE=1`).
    #[arg(long)]
    replay: Option<std::path::PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 86_400.0) {
        eprintln!("fuzz: SECONDS = {} must be in (0, 86400]", args.seconds);
        return ExitCode::FAILURE;
    }
    let mut chosen = Vec::new();
    for name in &args.targets {
        match targets::by_name(name) {
            Some(t) => chosen.push(t),
            None => {
                let names: Vec<_> = targets::all().iter().map(|t| t.name).collect();
                eprintln!("fuzz: no target {name:?}; the targets are {}", names.join(", "));
                return ExitCode::FAILURE;
            }
        }
    }
    if chosen.is_empty() {
        chosen = targets::all();
    }
    if let Some(file) = &args.replay {
        let [target] = chosen.as_slice() else {
            eprintln!("fuzz: --replay needs exactly one --target");
            return ExitCode::FAILURE;
        };
        let bytes = match std::fs::read(file) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("fuzz: {}: {e}", file.display());
                return ExitCode::FAILURE;
            }
        };
        (target.run)(&bytes);
        println!("{}: {} runs clean", target.name, file.display());
        return ExitCode::SUCCESS;
    }
    if args.list {
        for t in &chosen {
            println!("{:<14} {}", t.name, t.about);
        }
        return ExitCode::SUCCESS;
    }
    println!("| target | inputs | seconds clean | inputs/s | saved crashes replayed |");
    println!("|---|---|---|---|---|");
    let mut failed = false;
    for t in &chosen {
        let replayed = replay_crashes(t).len();
        let o = fuzz(t, Duration::from_secs_f64(args.seconds), args.seed);
        match &o.crash {
            None => println!(
                "| {} | {} | {:.0} | {:.0} | {replayed} |",
                o.target,
                o.runs,
                o.seconds,
                o.runs as f64 / o.seconds.max(1e-9)
            ),
            Some(path) => {
                failed = true;
                println!("| {} | {} | FAILED after {:.0} s | | {replayed} |", o.target, o.runs, o.seconds);
                eprintln!(
                    "fuzz {}: {}\n  saved to {}",
                    o.target,
                    o.message.as_deref().unwrap_or("(no message)"),
                    path.display()
                );
            }
        }
    }
    if failed { ExitCode::FAILURE } else { ExitCode::SUCCESS }
}
