"""Times OctoMap's insertPointCloud on the clouds written by the bench_fusion example.

Usage: python3 scripts/octomap_bench.py CLOUDS.f64 MAX_RANGE ROUNDS
CLOUDS.f64 holds, per cloud, little-endian float64 values: the sensor origin
(x, y, z), the point count n, then n x 3 map-frame points. Every round
inserts every cloud in turn into one OcTree(0.05), as the example fuses its
frames. Prints one JSON line: the median seconds per insert and points per
second.
"""

import json
import statistics
import sys
import time

import numpy as np
import pyoctomap


def read_clouds(path):
    raw = np.fromfile(path, dtype="<f8")
    clouds, i = [], 0
    while i < len(raw):
        origin, n = raw[i : i + 3].copy(), int(raw[i + 3])
        i += 4
        clouds.append((origin, raw[i : i + 3 * n].reshape(n, 3).copy()))
        i += 3 * n
    return clouds


def main() -> None:
    path, max_range, rounds = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    clouds = read_clouds(path)
    tree = pyoctomap.OcTree(0.05)
    for origin, cloud in clouds:  # warm up as the example does
        tree.insertPointCloud(cloud, origin, max_range=max_range)
    times, points = [], []
    for _ in range(rounds):
        for origin, cloud in clouds:
            t0 = time.perf_counter()
            tree.insertPointCloud(cloud, origin, max_range=max_range)
            times.append(time.perf_counter() - t0)
            points.append(len(cloud))
    median = statistics.median(times)
    print(json.dumps({"median_s": median, "points_per_s": statistics.median(points) / median}))


if __name__ == "__main__":
    main()
