"""Checks a plantnav Rerun recording with Rerun's own tools.

Usage: python3 scripts/verify_rerun.py FILE.rrd STEPS [REFINEMENTS [REPLAYS]]
Runs `rerun rrd verify` (and checks its text: it exits 0 on files that are
no RRD at all) and `rerun rrd stats`, then reads the file back with
rerun.experimental.RrdReader and asserts the entity paths and row counts a
run of STEPS steps (with REFINEMENTS refinement attempts and REPLAYS
replays after touches already plant, default 0) must have. Prints `N passed, N failed`; exits 1 on any
failure.
"""

import subprocess
import sys
from collections import Counter

import rerun.experimental as rrx


def main() -> int:
    path, steps = sys.argv[1], int(sys.argv[2])
    refinements = int(sys.argv[3]) if len(sys.argv) > 3 else 0
    replays = int(sys.argv[4]) if len(sys.argv) > 4 else 0
    passed, failed = 0, 0

    def check(ok: bool, what: str) -> None:
        nonlocal passed, failed
        if ok:
            passed += 1
        else:
            failed += 1
            print(f"FAILED: {what}")

    verify = subprocess.run(["rerun", "rrd", "verify", path], capture_output=True, text=True, timeout=120)
    text = verify.stdout + verify.stderr
    check(verify.returncode == 0 and "1 file verified" in text, f"rerun rrd verify: {text.strip()}")
    stats = subprocess.run(["rerun", "rrd", "stats", path], capture_output=True, text=True, timeout=120)
    check(stats.returncode == 0 and len(stats.stdout) > 0, f"rerun rrd stats: {stats.stderr.strip()}")

    rows: Counter = Counter()
    labels: set = set()
    for chunk in rrx.RrdReader(path).stream().to_chunks():
        rows[str(chunk.entity_path)] += chunk.num_rows
        if str(chunk.entity_path) == "/world/camera/segmentation" and not chunk.is_static:
            batch = chunk.to_record_batch()
            for image in batch.column("SegmentationImage:buffer").to_pylist():
                if image:
                    labels.update(image[0] if isinstance(image[0], list) else image)
    print("rows per entity:", dict(sorted(rows.items())))
    # The segmentation also holds its static annotation context: one more row.
    check(rows.get("/world/camera/segmentation", 0) == steps + 1, "segmentation rows")
    per_frame = ["/world/camera/rgb", "/world/camera/depth", "/world/camera/traversability", "/world/robot",
                 "/world/robot/footprint", "/timings/render", "/timings/fuse", "/timings/plan"]
    for entity in per_frame:
        check(rows.get(entity, 0) == steps, f"{entity}: {rows.get(entity, 0)} rows, expected {steps}")
    # The costmap once per frame, and once more after each replay (a
    # refinement's, or a touch already plant's).
    for entity in ["/costmap", "/world/costmap"]:
        want = steps + refinements + replays
        check(rows.get(entity, 0) == want, f"{entity}: {rows.get(entity, 0)} rows, expected {want}")
    check(rows.get("/events", 0) >= 1, "no stuck event in /events")
    check(sum(1 for e in rows if e.startswith("/world/voxels/")) >= 3, "fewer than 3 voxel tiles")
    check("/world/camera/hand" in rows, "no hand keypoint")
    for mask in ["/world/camera/interaction_mask", "/world/camera/training_mask"]:
        check(rows.get(mask, 0) == refinements, f"{mask}: {rows.get(mask, 0)} rows, expected {refinements}")
    # Pixels won by imprinted rows carry their own label (3) once a row exists.
    if refinements > 0:
        check(3 in labels, f"no imprinted-row label in the segmentation (labels {sorted(labels)})")
    # Every refinement attempt is reported, besides the stuck events.
    check(rows.get("/events", 0) >= refinements + 1, f"/events: {rows.get('/events', 0)} rows")
    print(f"{passed} passed, {failed} failed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
