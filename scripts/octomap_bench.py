"""Times OctoMap's insertPointCloud on a cloud written by the bench_fusion example.

Usage: python3 scripts/octomap_bench.py CLOUD.f64 OX OY OZ MAX_RANGE REPEATS
CLOUD.f64 holds N x 3 little-endian float64 points in the map frame.
Prints one JSON line: median seconds per insert and points per second.
"""

import json
import statistics
import sys
import time

import numpy as np
import pyoctomap


def main() -> None:
    path, ox, oy, oz, max_range, repeats = sys.argv[1:7]
    cloud = np.fromfile(path, dtype="<f8").reshape(-1, 3)
    origin = np.array([float(ox), float(oy), float(oz)])
    tree = pyoctomap.OcTree(0.05)
    times = []
    for _ in range(int(repeats)):
        t0 = time.perf_counter()
        tree.insertPointCloud(cloud, origin, max_range=float(max_range))
        times.append(time.perf_counter() - t0)
    median = statistics.median(times)
    print(json.dumps({"points": len(cloud), "median_s": median, "points_per_s": len(cloud) / median}))


if __name__ == "__main__":
    main()
