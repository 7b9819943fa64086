//! What the sink logs, read back from an in-memory recording.

use std::collections::BTreeMap;
use std::path::Path;

use plantnav_rerun::RerunSink;
use plantnav_rerun::rerun::log::{Chunk, LogMsg};
use plantnav_sim::runner::{RunOptions, run_file_with_sink};

#[test]
fn a_scenario_run_logs_every_stage() {
    let (rec, storage) = plantnav_rerun::rerun::RecordingStreamBuilder::new("plantnav-test").memory().unwrap();
    let mut sink = RerunSink::new(rec);
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim_scenarios/obstacle_behind_leaves.toml");
    let options = RunOptions::default();
    let (_, report) = run_file_with_sink(&scenario, &options, &mut sink).unwrap();
    sink.flush();
    let mut rows: BTreeMap<String, usize> = BTreeMap::new();
    for msg in storage.take() {
        if let LogMsg::ArrowMsg(_, arrow) = msg {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            *rows.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
        }
    }
    let steps = report.steps;
    // Every frame: camera pose + pinhole, images, costmap, robot, timings.
    for path in [
        "/world/camera/rgb",
        "/world/camera/depth",
        "/world/camera/segmentation",
        "/world/camera/traversability",
        "/costmap",
        "/world/costmap",
        "/world/robot",
        "/world/robot/footprint",
        "/timings/render",
        "/timings/plan",
    ] {
        let n = rows.get(path).copied().unwrap_or(0);
        assert!(n >= steps, "{path}: {n} rows for {steps} steps; logged: {rows:?}");
    }
    // The crate blocks the way from the first step: a stuck event, and voxels in tiles.
    assert!(rows.get("/events").copied().unwrap_or(0) >= 1, "{rows:?}");
    assert!(rows.keys().filter(|k| k.starts_with("/world/voxels/")).count() >= 3, "{rows:?}");
    assert!(rows.contains_key("/world/camera/hand"), "the touching person's hand: {rows:?}");
}
