//! Fuzzing on stable Rust: every parser and entry point that takes outside
//! data, driven by `proptest` with byte-level mutations of seed inputs.
//!
//! Each [`Target`] takes bytes. Text targets (scenario, world, node config,
//! head, map_server) read them as a file; message targets decode them as
//! CDR, as DDS delivers them; structured targets (`voxel_map`,
//! `navigator`) read their operations and values from them through
//! `arbitrary::Unstructured`. A target panics only on a bug: every bad
//! input must come back as an error. The inputs are the seeds (the
//! project's own files and messages, and `fuzz/corpus/<target>/`) changed
//! by a few mutations: bit flips, cut and repeated spans, numbers replaced
//! by NaN, infinities, huge and negative values, and structural tokens.
//!
//! There is no coverage feedback: libFuzzer and AFL++ need a
//! coverage-instrumented second build of the whole tree, and a short run
//! of every target has to be part of `cargo test` (README, "Reliability").
//! What a failure leaves is a file in `fuzz/crashes/<target>/`, shrunk by
//! proptest, which the tests replay from then on.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestError, TestRng, TestRunner};

pub mod targets;

/// One fuzz target.
pub struct Target {
    /// Its name: the folder under `corpus/` and `crashes/`.
    pub name: &'static str,
    /// What it covers, one line.
    pub about: &'static str,
    /// The built-in seeds (more come from `corpus/<name>/`).
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// Runs one input; panics only on a bug.
    pub run: fn(&[u8]),
}

/// Inputs longer than this are cut, bytes: every seed is shorter, and
/// bounded inputs keep each run short.
pub const MAX_INPUT: usize = 1 << 16;

/// One input running longer than this is a hang, seconds.
pub const HANG_S: u64 = 30;

/// Values that break numeric code, as text.
const NUMBERS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "-0.0",
    "1e308",
    "-1e308",
    "1e-320",
    "4294967296",
    "18446744073709551616",
    "100000",
    "1e9",
    "2147483648",
    "-9223372036854775809",
    "0.0000001",
];

/// Bytes that change the structure of TOML, JSON and YAML.
const TOKENS: &[&str] = &[
    "[",
    "]",
    "{",
    "}",
    "[[",
    "]]",
    "=",
    "\"",
    "'",
    ",",
    ":",
    "\n",
    "#",
    "\\",
    "- ",
    "[[rows]]\n",
    "[[objects]]\n",
    "null",
    "true",
    "\u{0}",
    "\u{feff}",
    "ü",
];

/// A change to a seed.
#[derive(Debug, Clone)]
enum Mutation {
    FlipBit(usize, u8),
    SetByte(usize, u8),
    Delete(usize, u8),
    Repeat(usize, u8, u8),
    Insert(usize, usize),
    ReplaceNumber(usize, usize),
    Truncate(usize),
}

impl Mutation {
    fn apply(&self, b: &mut Vec<u8>) {
        let at = |i: &usize, len: usize| if len == 0 { 0 } else { i % len };
        match self {
            Mutation::FlipBit(i, bit) if !b.is_empty() => {
                let k = at(i, b.len());
                b[k] ^= 1 << (bit % 8);
            }
            Mutation::SetByte(i, v) if !b.is_empty() => {
                let k = at(i, b.len());
                b[k] = *v;
            }
            Mutation::Delete(i, n) => {
                let k = at(i, b.len());
                let end = (k + usize::from(*n) + 1).min(b.len());
                b.drain(k..end);
            }
            Mutation::Repeat(i, n, times) => {
                let k = at(i, b.len());
                let end = (k + usize::from(*n) + 1).min(b.len());
                let span = b[k..end].to_vec();
                for _ in 0..*times % 16 {
                    b.splice(end..end, span.iter().copied());
                }
            }
            Mutation::Insert(i, t) => {
                let k = at(i, b.len());
                let token = TOKENS[t % TOKENS.len()].as_bytes();
                b.splice(k..k, token.iter().copied());
            }
            Mutation::ReplaceNumber(i, t) => {
                let number = NUMBERS[t % NUMBERS.len()].as_bytes();
                let digits: Vec<usize> = (0..b.len()).filter(|&k| b[k].is_ascii_digit()).collect();
                if digits.is_empty() {
                    let k = at(i, b.len());
                    b.splice(k..k, number.iter().copied());
                } else {
                    let mut start = digits[i % digits.len()];
                    let number_byte = |c: u8| c.is_ascii_digit() || matches!(c, b'.' | b'e' | b'E' | b'-' | b'+');
                    while start > 0 && number_byte(b[start - 1]) {
                        start -= 1;
                    }
                    let mut end = start;
                    while end < b.len() && number_byte(b[end]) {
                        end += 1;
                    }
                    b.splice(start..end, number.iter().copied());
                }
            }
            Mutation::Truncate(i) => {
                let k = at(i, b.len());
                b.truncate(k);
            }
            _ => {}
        }
        b.truncate(MAX_INPUT);
    }
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::FlipBit(i, b)),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::SetByte(i, b)),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, n)| Mutation::Delete(i, n)),
        1 => (any::<usize>(), any::<u8>(), any::<u8>()).prop_map(|(i, n, t)| Mutation::Repeat(i, n, t)),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(i, t)| Mutation::Insert(i, t)),
        3 => (any::<usize>(), any::<usize>()).prop_map(|(i, t)| Mutation::ReplaceNumber(i, t)),
        1 => (any::<usize>()).prop_map(Mutation::Truncate),
    ]
}

/// Seeds changed by up to eight mutations, and now and then random bytes.
fn inputs(seeds: Arc<Vec<Vec<u8>>>) -> impl Strategy<Value = Vec<u8>> {
    let n = seeds.len().max(1);
    let mutated = (0..n, prop::collection::vec(mutation(), 0..8)).prop_map(move |(i, changes)| {
        let mut b = seeds.get(i).cloned().unwrap_or_default();
        for m in &changes {
            m.apply(&mut b);
        }
        b
    });
    prop_oneof![9 => mutated, 1 => prop::collection::vec(any::<u8>(), 0..512)]
}

/// `fuzz/` in this repository.
pub fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// The files in `dir` that `keep` accepts, with their bytes, sorted by path.
pub fn files_in(dir: &Path, keep: impl Fn(&Path) -> bool) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && keep(p))
        .filter_map(|p| std::fs::read(&p).ok().map(|b| (p, b)))
        .collect();
    files.sort();
    files
}

/// The files of `fuzz/<kind>/<target>/` (hidden ones left out), sorted by name.
pub fn files_of(kind: &str, target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    files_in(&fuzz_dir().join(kind).join(target), |p| {
        !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.'))
    })
}

/// What a fuzzing run did.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The target.
    pub target: &'static str,
    /// Inputs run.
    pub runs: u64,
    /// Seconds spent.
    pub seconds: f64,
    /// The crash file written, if an input failed.
    pub crash: Option<PathBuf>,
    /// The panic message of that input.
    pub message: Option<String>,
}

/// A crash file's name: a hash of its bytes (FNV-1a), so one input is one file.
fn crash_name(bytes: &[u8]) -> String {
    let h = bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| (h ^ u64::from(*b)).wrapping_mul(0x100_0000_01b3));
    format!("{h:016x}")
}

fn save_crash(target: &str, bytes: &[u8], prefix: &str) -> PathBuf {
    let dir = fuzz_dir().join("crashes").join(target);
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join(format!("{prefix}{}", crash_name(bytes)));
    let _ = plantnav::atomic_file::write_atomically(&path, bytes);
    path
}

/// Runs `target` on mutated seeds for `budget`, from `seed`. Stops at the
/// first failing input, which proptest shrinks and this saves under
/// `fuzz/crashes/<target>/`. An input that runs longer than [`HANG_S`] is
/// saved as `hang-…` and the process aborts (a hang cannot be unwound).
pub fn fuzz(target: &Target, budget: Duration, seed: u64) -> Outcome {
    let mut seeds = (target.seeds)();
    seeds.extend(files_of("corpus", target.name).into_iter().map(|(_, b)| b));
    let strategy = inputs(Arc::new(seeds));
    let start = Instant::now();
    let runs = Arc::new(AtomicU64::new(0));
    let current = Arc::new(Mutex::new(Vec::new()));
    let done = Arc::new(AtomicBool::new(false));
    let watchdog = {
        let (runs, current, done, name) = (Arc::clone(&runs), Arc::clone(&current), Arc::clone(&done), target.name);
        std::thread::spawn(move || {
            let (mut last, mut since) = (u64::MAX, Instant::now());
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(200));
                let now = runs.load(Ordering::Relaxed);
                if now != last {
                    (last, since) = (now, Instant::now());
                } else if since.elapsed() > Duration::from_secs(HANG_S) {
                    let input = current.lock().map(|c| c.clone()).unwrap_or_default();
                    let path = save_crash(name, &input, "hang-");
                    eprintln!("fuzz {name}: an input ran over {HANG_S} s; saved to {}", path.display());
                    std::process::abort();
                }
            }
        })
    };
    // A panic is what we look for: keep its message, do not print it for
    // every shrinking step.
    let message = Arc::new(Mutex::new(None::<String>));
    let hook = std::panic::take_hook();
    {
        let message = Arc::clone(&message);
        std::panic::set_hook(Box::new(move |info| {
            if let Ok(mut m) = message.lock() {
                *m = Some(info.to_string());
            }
        }));
    }
    let mut outcome = Outcome { target: target.name, runs: 0, seconds: 0.0, crash: None, message: None };
    let mut batch = 0u64;
    while start.elapsed() < budget {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..16].copy_from_slice(&batch.to_le_bytes());
        let config = Config { cases: 64, failure_persistence: None, max_shrink_time: 60_000, ..Config::default() };
        let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &key));
        let result = runner.run(&strategy, |input| {
            if let Ok(mut c) = current.lock() {
                c.clone_from(&input);
            }
            runs.fetch_add(1, Ordering::Relaxed);
            (target.run)(&input);
            Ok::<(), TestCaseError>(())
        });
        if let Err(TestError::Fail(_, input)) = result {
            outcome.crash = Some(save_crash(target.name, &input, ""));
            outcome.message = message.lock().ok().and_then(|m| m.clone());
            break;
        }
        batch += 1;
    }
    std::panic::set_hook(hook);
    done.store(true, Ordering::Relaxed);
    let _ = watchdog.join();
    outcome.runs = runs.load(Ordering::Relaxed);
    outcome.seconds = start.elapsed().as_secs_f64();
    outcome
}

/// Runs every saved crash of `target` again; each must now pass.
pub fn replay_crashes(target: &Target) -> Vec<PathBuf> {
    let files = files_of("crashes", target.name);
    for (path, bytes) in &files {
        let result = std::panic::catch_unwind(|| (target.run)(bytes));
        assert!(result.is_ok(), "{}: {} fails again", target.name, path.display());
    }
    files.into_iter().map(|(p, _)| p).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_stay_bounded_and_numbers_get_replaced() {
        let mut b = b"a = 12.5\n".to_vec();
        Mutation::ReplaceNumber(0, 0).apply(&mut b);
        assert_eq!(b, b"a = nan\n");
        let mut b = vec![b'x'; MAX_INPUT];
        Mutation::Repeat(0, 255, 15).apply(&mut b);
        assert_eq!(b.len(), MAX_INPUT);
        let mut empty = Vec::new();
        for m in [Mutation::FlipBit(0, 3), Mutation::Delete(0, 3), Mutation::Truncate(0)] {
            m.apply(&mut empty);
        }
        assert!(empty.is_empty());
    }

    #[test]
    fn a_panicking_target_is_caught_shrunk_and_saved() {
        fn run(b: &[u8]) {
            assert!(!b.windows(3).any(|w| w == b"nan"), "found nan");
        }
        let target =
            Target { name: "selftest_nan", about: "panics on the bytes nan", seeds: || vec![b"x = 1.0".to_vec()], run };
        let outcome = fuzz(&target, Duration::from_secs(20), 7);
        let crash = outcome.crash.expect("the mutations write nan within seconds");
        // Shrinking drops the mutations that do not matter: one number replaced.
        assert_eq!(std::fs::read(&crash).unwrap(), b"x = nan");
        assert!(outcome.message.unwrap().contains("found nan"));
        std::fs::remove_dir_all(crash.parent().unwrap()).unwrap();
    }
}
