//! A short run of every fuzz target (3 s each, `PLANTNAV_FUZZ_SECONDS`
//! to change it), after replaying every saved crash: `cargo xtask fuzz`
//! runs them longer.

use std::time::Duration;

use plantnav_fuzz::{fuzz, replay_crashes, targets};

#[test]
fn every_target_replays_its_crashes_and_runs_clean() {
    let seconds = std::env::var("PLANTNAV_FUZZ_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let mut failures = Vec::new();
    for t in targets::all() {
        replay_crashes(&t);
        assert!(!(t.seeds)().is_empty(), "{}: no seeds", t.name);
        let o = fuzz(&t, Duration::from_secs_f64(seconds), 1);
        eprintln!("{}: {} inputs in {:.1} s", o.target, o.runs, o.seconds);
        assert!(o.runs > 0, "{}: ran nothing", t.name);
        if let Some(path) = o.crash {
            failures.push(format!("{}: {} (saved to {})", t.name, o.message.unwrap_or_default(), path.display()));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
