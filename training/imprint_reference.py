"""NumPy reference for WI-MAP and WI-RAP (docs/DESIGN.md, method step 7), and the golden
file the Rust test `tests/imprint.rs` compares against.

    python training/imprint_reference.py tests/data/imprint_golden.json
"""

import json
import sys

import numpy as np


def map_pool(feats, masks):
    """feats: list of (P, D) unit vectors; masks: list of (P,) weights in [0, 1]."""
    x, m = np.concatenate(feats).astype(np.float64), np.concatenate(masks).astype(np.float64)
    return (m[:, None] * x).sum(0) / m.sum()


def rap_pool(feats, masks):
    x, m = np.concatenate(feats).astype(np.float64), np.concatenate(masks).astype(np.float64)
    mean = (m[:, None] * x).sum(0) / m.sum()
    v = np.maximum(0.0, x @ mean)
    return ((v * m)[:, None] * x).sum(0) / m.sum()


def unit(v):
    return v / np.linalg.norm(v)


def main():
    rng = np.random.default_rng(0)
    w, h, d, n = 8, 6, 32, 5
    centre = unit(rng.normal(size=d))
    pairs = []
    for _ in range(n):
        x = rng.normal(size=(h * w, d)) * 0.6 + centre
        x[rng.random(h * w) < 0.2] *= -1  # spill: features opposite the plant's
        x = (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)
        mask = np.where(rng.random(h * w) < 0.4, rng.choice([0.25, 0.5, 1.0], h * w), 0.0).astype(np.float32)
        pairs.append((x, mask))
    feats, masks = [p[0] for p in pairs], [p[1] for p in pairs]
    out = {
        "width": w, "height": h, "dim": d,
        # 9 significant digits round-trip float32 exactly.
        "pairs": [{"features": [float("%.9g" % v) for v in f.reshape(-1)], "mask": m.tolist()} for f, m in pairs],
        "map": unit(map_pool(feats, masks)).tolist(),
        "rap": unit(rap_pool(feats, masks)).tolist(),
        "map_unnormalised": map_pool(feats, masks).tolist(),
        "rap_unnormalised": rap_pool(feats, masks).tolist(),
    }
    text = json.dumps(out)
    with open(sys.argv[1], "w") as f:
        f.write(text)


if __name__ == "__main__":
    main()
