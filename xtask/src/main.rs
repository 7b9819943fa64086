//! `cargo xtask setup | demo | test | fuzz | soak | campaign`: the README's commands on a fresh machine.
//!
//! - `setup` fetches ONNX Runtime 1.31.1 from its PyPI wheel (`pip download
//!   --no-deps`; nothing else is reachable from many robots, and `ort`'s own
//!   download cannot work here) and unpacks its shared libraries into
//!   `target/onnxruntime/`. Skipped when they are there or when
//!   `ORT_DYLIB_PATH` names an existing file.
//!   `setup --gpu` fetches the GPU build (`onnxruntime-gpu`, same version,
//!   with the CUDA and TensorRT providers) into `target/onnxruntime-gpu/`
//!   instead, for `scripts/gpu_check.sh`; nothing else uses it.
//!   Plain `setup` also makes `target/python`, a virtual environment with
//!   `training/requirements.txt` (JAX, ONNX, matplotlib) for the evaluation
//!   test's MD baseline and plot; skipped when it imports them already.
//! - `demo [ARGS]` runs setup, then the greenhouse demo (release build);
//!   with `--rerun FILE.rrd` or `--rerun-connect URL` the same scenario runs
//!   through plantnav-rerun's runner and is recorded in Rerun.
//! - `test [ARGS]` runs setup, then `cargo test --workspace [ARGS]` with
//!   `PLANTNAV_PYTHON` naming that environment's Python.
//! - `fuzz [SECONDS] [--target NAME]…` runs setup, then every fuzz target
//!   for SECONDS each (default 60) in the test build's profile (no second
//!   build); crashes land in `fuzz/crashes/`.
//! - `soak [MINUTES]` runs setup, then the node's soak test (release
//!   build, default 20 minutes).
//! - `campaign --count N --seed S [--jobs J]` runs setup, then N generated
//!   scenarios with the shipped network, one process each (release build;
//!   `target/campaign/results.jsonl`, resumable, and `report.md`).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

const ORT_VERSION: &str = "1.31.1";
const ORT_LIBRARY: &str = "libonnxruntime.so.1.31.1";

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace").to_path_buf()
}

fn run(cmd: &mut Command) -> Result<(), String> {
    let status = cmd.status().map_err(|e| format!("{cmd:?}: {e}"))?;
    if status.success() { Ok(()) } else { Err(format!("{cmd:?} failed ({status})")) }
}

/// Makes sure the ONNX Runtime library is where `plantnav-ort` looks for it.
fn setup() -> Result<(), String> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return if Path::new(&p).is_file() {
            Ok(())
        } else {
            Err(format!("ORT_DYLIB_PATH={} is not a file", Path::new(&p).display()))
        };
    }
    fetch_onnxruntime("onnxruntime", &workspace().join("target/onnxruntime"))
}

/// Fetches the wheel of `package` (`onnxruntime`, or `onnxruntime-gpu`
/// with the CUDA and TensorRT providers) at [`ORT_VERSION`] from PyPI and
/// unpacks its shared libraries into `dir`; skipped when they are there.
fn fetch_onnxruntime(package: &str, dir: &Path) -> Result<(), String> {
    if dir.join(ORT_LIBRARY).is_file() {
        return Ok(());
    }
    eprintln!("setup: fetching {package} {ORT_VERSION} from PyPI into {}", dir.display());
    let wheels = dir.join("wheel");
    std::fs::create_dir_all(&wheels).map_err(|e| format!("{}: {e}", wheels.display()))?;
    run(Command::new("python3")
        .args(["-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:"])
        .args([&format!("{package}=={ORT_VERSION}"), "--dest", &wheels.display().to_string()]))?;
    // Unpack only the shared libraries; temp names, then renames, so an
    // interrupted setup never leaves a truncated library behind.
    let unpack = r#"
import pathlib, sys, zipfile
wheels, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
found = sorted(wheels.glob(sys.argv[4].replace("-", "_") + "-" + sys.argv[3] + "-*.whl"))
if not found:
    sys.exit("no " + sys.argv[4] + " wheel in " + str(wheels))
with zipfile.ZipFile(found[-1]) as z:
    for name in z.namelist():
        base = name.rsplit("/", 1)[-1]
        if name.startswith("onnxruntime/capi/") and base.startswith("libonnxruntime") and ".so" in base:
            dest = out / base
            tmp = dest.with_name(dest.name + ".tmp")
            tmp.write_bytes(z.read(name))
            tmp.replace(dest)
"#;
    run(Command::new("python3").args(["-c", unpack]).arg(&wheels).arg(dir).arg(ORT_VERSION).arg(package))?;
    if dir.join(ORT_LIBRARY).is_file() {
        eprintln!("setup: {} ready", dir.join(ORT_LIBRARY).display());
        Ok(())
    } else {
        Err(format!("the wheel did not contain onnxruntime/capi/{ORT_LIBRARY}"))
    }
}

/// The evaluation's Python: a virtual environment under `target/python`.
fn python_env() -> Result<PathBuf, String> {
    let dir = workspace().join("target/python");
    let python = dir.join("bin/python");
    let probe = "import jax, optax, onnx, PIL, matplotlib, pyoctomap";
    let ready = |p: &Path| Command::new(p).args(["-c", probe]).output().is_ok_and(|o| o.status.success());
    if ready(&python) {
        return Ok(python);
    }
    eprintln!("setup: installing training/requirements.txt into {}", dir.display());
    run(Command::new("python3").args(["-m", "venv"]).arg(&dir))?;
    run(Command::new(&python)
        .args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check", "-r"])
        .arg(workspace().join("training/requirements.txt")))?;
    if ready(&python) { Ok(python) } else { Err(format!("{} cannot `{probe}` after pip install", python.display())) }
}

fn cargo() -> Command {
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(workspace());
    c
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") if args.get(1).is_some_and(|a| a == "--gpu") => {
            fetch_onnxruntime("onnxruntime-gpu", &workspace().join("target/onnxruntime-gpu"))
        }
        Some("setup") => setup().and_then(|_| python_env().map(|_| ())),
        Some("demo") => setup().and_then(|_| {
            let rest = &args[1..];
            if rest.iter().any(|a| a.starts_with("--rerun")) {
                let runner = ["run", "--release", "-p", "plantnav-rerun", "--example", "run_scenario_rerun", "--"];
                run(cargo()
                    .args(runner)
                    .arg("sim_scenarios/row_end_touch.toml")
                    .args(["--out", "target/demo"])
                    .args(rest))
            } else {
                run(cargo().args(["run", "--release", "-p", "plantnav-ort", "--example", "demo", "--"]).args(rest))
            }
        }),
        Some("test") => setup().and_then(|_| python_env()).and_then(|python| {
            run(cargo().args(["test", "--workspace"]).args(&args[1..]).env("PLANTNAV_PYTHON", python))
        }),
        Some("fuzz") => setup().and_then(|_| run(cargo().args(["run", "-p", "plantnav-fuzz", "--"]).args(&args[1..]))),
        Some("soak") => setup().and_then(|_| {
            let minutes = args.get(1).map_or("20", String::as_str);
            run(cargo().args([
                "run",
                "--release",
                "-p",
                "plantnav-ros2",
                "--example",
                "soak",
                "--",
                "--minutes",
                minutes,
            ]))
        }),
        Some("campaign") => setup().and_then(|_| {
            run(cargo()
                .args(["run", "--release", "-p", "plantnav-ort", "--example", "campaign", "--"])
                .args(&args[1..]))
        }),
        _ => Err(
            "usage: cargo xtask setup [--gpu] | demo [ARGS] | test [ARGS] | fuzz [SECONDS] [--target NAME] | soak [MINUTES] \
             | campaign --count N --seed S [--jobs J]"
                .into(),
        ),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}
