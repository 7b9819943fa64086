"""Loading the simulator's dataset export (examples/export_dataset.rs).

Per sample: `<name>_rgb.png`, `<name>_labels.png` (0 plant, 1
artificial_object, 2 ground, 255 none), `<name>_traversable.png` (0/1, 255),
`<name>_variety.png`, `<name>_part.png` (index into the manifest's `parts`,
255 ground or nothing). Labels are brought to the feature resolution (1/4) by
area: a block's label is its majority class when that class covers at least
half the block, else it is ignored; its traversability target is the
traversable fraction of its labelled pixels.
"""

import json
import os
import subprocess

import numpy as np
from PIL import Image

STRIDE = 4
NONE = 255
NUM_CLASSES = 3
# The shipped model's training set (mostly the common variety, flowering
# left out) and its held-out set (all varieties equally often).
TRAIN_SET = dict(count=1000, seed=1, varieties="0.88,0.06,0.0,0.06")
HELDOUT_SET = dict(count=80, seed=2, varieties="0.25,0.25,0.25,0.25")


def export(out, count, seed, varieties, repo):
    """Renders a dataset with the Rust simulator (deterministic by seed)."""
    cmd = [
        "cargo", "run", "--release", "--quiet", "-p", "plantnav-sim", "--example", "export_dataset", "--",
        "--out", out, "--count", str(count), "--seed", str(seed), "--varieties", varieties,
    ]
    subprocess.run(cmd, cwd=repo, check=True)


def ensure(out, count, seed, varieties, repo):
    """The dataset at `out`, exported first when it is missing, different or
    older than the part labels."""
    manifest = os.path.join(out, "manifest.json")
    if os.path.exists(manifest):
        with open(manifest) as f:
            m = json.load(f)
        want = [float(v) for v in varieties.split(",")]
        same = m["count"] == count and m["seed"] == seed and np.allclose(m["variety_weights"], want)
        if same and "parts" in m:
            return
    export(out, count, seed, varieties, repo)


def block_labels(labels, traversable):
    """Full-resolution labels (H, W) -> (class (H/4, W/4) with 255 ignored, trav target, trav weight)."""
    h, w = labels.shape
    hb, wb = h // STRIDE, w // STRIDE
    blocks = labels[: hb * STRIDE, : wb * STRIDE].reshape(hb, STRIDE, wb, STRIDE).transpose(0, 2, 1, 3)
    blocks = blocks.reshape(hb, wb, STRIDE * STRIDE)
    counts = np.stack([(blocks == c).sum(-1) for c in range(NUM_CLASSES)], -1)
    best = counts.argmax(-1)
    cls = np.where(counts.max(-1) * 2 >= STRIDE * STRIDE, best, NONE).astype(np.uint8)
    tb = traversable[: hb * STRIDE, : wb * STRIDE].reshape(hb, STRIDE, wb, STRIDE).transpose(0, 2, 1, 3)
    tb = tb.reshape(hb, wb, STRIDE * STRIDE)
    labelled = (tb != NONE).sum(-1)
    trav = np.where(labelled > 0, (tb == 1).sum(-1) / np.maximum(labelled, 1), 0.0).astype(np.float32)
    weight = (labelled / (STRIDE * STRIDE)).astype(np.float32)
    return cls, trav, weight


def load(folder):
    """All samples: rgb (N, H, W, 3) uint8, full-res labels and varieties, block targets."""
    with open(os.path.join(folder, "manifest.json")) as f:
        manifest = json.load(f)
    rgb, labels, variety, part, cls, trav, tw = [], [], [], [], [], [], []
    for s in manifest["samples"]:
        p = os.path.join(folder, s["name"])
        rgb.append(np.asarray(Image.open(p + "_rgb.png").convert("RGB")))
        lab = np.asarray(Image.open(p + "_labels.png"))
        tr = np.asarray(Image.open(p + "_traversable.png"))
        labels.append(lab)
        variety.append(np.asarray(Image.open(p + "_variety.png")))
        part.append(np.asarray(Image.open(p + "_part.png")))
        c, t, w = block_labels(lab, tr)
        cls.append(c)
        trav.append(t)
        tw.append(w)
    return {
        "rgb": np.stack(rgb),
        "labels": np.stack(labels),
        "variety": np.stack(variety),
        "part": np.stack(part),
        "cls": np.stack(cls),
        "trav": np.stack(trav),
        "trav_weight": np.stack(tw),
        "varieties": manifest["varieties"],
        "parts": manifest["parts"],
    }
