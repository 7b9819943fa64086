"""MD: the fine-tuning baseline of the seed paper's comparison.

Fine-tunes the whole scene model (every convolution and the cosine head's
rows) on the support images with output-level knowledge distillation:

    loss = CE(plant | interaction-mask pixels) + 0.5 * KL(p_before || p_now)

with p the class distribution (the head's row softmax summed per class),
T = 1, the full interaction masks (coverage of each 1/4 block) as plant
labels, batch 5, Adam at a constant lr 1e-4, for `--epochs` epochs (15).
After every epoch it scores the test frames (per-pixel IoU, recall and
precision at full resolution, the 1/4 map upsampled by nearest, a pixel's
class the most probable one, exactly as the Rust evaluation does); the
caller reports the best epoch by mIoU, as the paper does. It times the
steps and samples resident memory every millisecond.

    python training/md_baseline.py --set target/evaluation/set \
        --model models/plantnav_scene.onnx --head models/plantnav_scene.head.json \
        --out target/evaluation/md.json

`cargo run --release -p plantnav-eval --example evaluate` writes the set and
runs this script.
"""

import argparse
import json
import os
import resource
import sys
import threading
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true intra_op_parallelism_threads=2")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import onnx  # noqa: E402
import optax  # noqa: E402
from onnx import numpy_helper  # noqa: E402
from PIL import Image  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from model import NORM_EPS, forward  # noqa: E402

CLASSES = ["plant", "artificial_object", "ground"]
PLANT = 0
NO_LABEL = 255


def load_params(path):
    """The network's weights from the exported ONNX file (`<layer>.w`, `<layer>.b`)."""
    inits = {i.name: numpy_helper.to_array(i) for i in onnx.load(path).graph.initializer}
    layers = sorted({n[:-2] for n in inits if n.endswith(".w")})
    if not layers:
        raise SystemExit(f"{path}: no convolution weights found")
    return {name: {"w": jnp.asarray(inits[f"{name}.w"]), "b": jnp.asarray(inits[f"{name}.b"])} for name in layers}


def load_head(path):
    with open(path) as f:
        head = json.load(f)
    rows = np.array([r["weight"] for r in head["rows"]], np.float32)
    row_class = np.array([CLASSES.index(r["class"]) for r in head["rows"]])
    return jnp.asarray(rows), jax.nn.one_hot(row_class, len(CLASSES)), float(head["scale"])


def read_png(path):
    return np.asarray(Image.open(path))


def load_set(folder):
    with open(os.path.join(folder, "set.json")) as f:
        meta = json.load(f)
    test_rgb = np.stack([read_png(os.path.join(folder, f"test_{i:02}_rgb.png")) for i in range(meta["test"])])
    test_labels = np.stack([read_png(os.path.join(folder, f"test_{i:02}_labels.png")) for i in range(meta["test"])])
    support_rgb = np.stack([read_png(os.path.join(folder, f"support_{i:02}_rgb.png")) for i in range(meta["support"])])
    masks = {
        c: np.stack([read_png(os.path.join(folder, f"support_{i:02}_{c}.png")) > 127 for i in range(meta["support"])])
        for c in ("noisy", "clean")
    }
    return meta, test_rgb, test_labels, support_rgb, masks


def to_input(rgb_u8):
    return jnp.asarray(rgb_u8.astype(np.float32).transpose(0, 3, 1, 2) / 255.0)


def class_probs(params, rows, row_onehot, scale, x):
    """(N, H/4, W/4, 3): the head's row softmax summed per class."""
    feats, _ = forward(params, x)
    w = rows / jnp.maximum(jnp.linalg.norm(rows, axis=1, keepdims=True), NORM_EPS)
    logits = scale * jnp.einsum("ndhw,rd->nhwr", feats, w)
    return jax.nn.softmax(logits, axis=-1) @ row_onehot


def coverage(masks, stride):
    """Share of each stride x stride block a mask covers: (N, H/s, W/s)."""
    n, h, w = masks.shape
    return masks.reshape(n, h // stride, stride, w // stride, stride).mean(axis=(2, 4)).astype(np.float32)


def scores(pred, labels):
    """Per-class IoU, recall, precision and mIoU; an empty class scores 0."""
    valid = labels != NO_LABEL
    out = {"iou": [], "recall": [], "precision": []}
    for c in range(len(CLASSES)):
        t, p = (labels == c) & valid, (pred == c) & valid
        tp = float(np.sum(t & p))
        truth, predicted = float(np.sum(t)), float(np.sum(p))
        union = truth + predicted - tp
        out["iou"].append(tp / union if union else 0.0)
        out["recall"].append(tp / truth if truth else 0.0)
        out["precision"].append(tp / predicted if predicted else 0.0)
    out["miou"] = float(np.mean(out["iou"]))
    return out


class RssSampler:
    """Peak resident memory (bytes) over a block, sampled every millisecond."""

    def __enter__(self):
        self.before = self.peak = self._rss()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _rss(self):
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self._rss())
            time.sleep(0.001)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())


def fine_tune(base, head, support_x, labels_w, test_x, test_labels, stride, args):
    rows0, row_onehot, scale = head
    probs = jax.jit(lambda p, r, x: class_probs(p, r, row_onehot, scale, x))
    teacher = probs(base, rows0, support_x)

    def predict(params, rows):
        out = []
        for i in range(0, test_x.shape[0], args.batch):
            out.append(np.asarray(jnp.argmax(probs(params, rows, test_x[i : i + args.batch]), axis=-1)))
        cls = np.concatenate(out)
        full = np.repeat(np.repeat(cls, stride, 1), stride, 2)
        return full[:, : test_labels.shape[1], : test_labels.shape[2]]

    def loss_fn(trainable, x, teacher_p, label_w):
        p = class_probs(trainable["net"], trainable["rows"], row_onehot, scale, x)
        logp = jnp.log(jnp.clip(p, 1e-7, 1.0))
        ce = -jnp.sum(label_w * logp[..., PLANT]) / jnp.maximum(jnp.sum(label_w), 1e-6)
        kd = jnp.mean(jnp.sum(teacher_p * (jnp.log(jnp.clip(teacher_p, 1e-7, 1.0)) - logp), axis=-1))
        return ce + args.distillation * kd

    opt = optax.adam(args.lr)
    trainable = {"net": base, "rows": rows0}
    state = opt.init(trainable)

    @jax.jit
    def step(trainable, state, x, t, w):
        loss, grads = jax.value_and_grad(loss_fn)(trainable, x, t, w)
        updates, state = opt.update(grads, state, trainable)
        return optax.apply_updates(trainable, updates), state, loss

    epochs = [{"epoch": 0, "scores": scores(predict(base, rows0), test_labels)}]
    step_times = []
    n = support_x.shape[0]
    with RssSampler() as mem:
        for epoch in range(1, args.epochs + 1):
            for i in range(0, n, args.batch):
                sl = slice(i, i + args.batch)
                clock = time.perf_counter()
                trainable, state, loss = step(trainable, state, support_x[sl], teacher[sl], labels_w[sl])
                jax.block_until_ready(loss)
                step_times.append(time.perf_counter() - clock)
            epochs.append({"epoch": epoch, "scores": scores(predict(trainable["net"], trainable["rows"]), test_labels)})
    best = max(epochs[1:], key=lambda e: e["scores"]["miou"])
    return {
        "epochs": epochs,
        "best_epoch": best["epoch"],
        "train_s": float(sum(step_times)),
        "first_step_s": float(step_times[0]),
        "step_s": float(np.median(step_times[1:])) if len(step_times) > 1 else float(step_times[0]),
        "rss_growth_mb": (mem.peak - mem.before) / 1e6,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6,
    }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--set", required=True, help="folder written by the evaluate example")
    p.add_argument("--model", required=True)
    p.add_argument("--head", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--epochs", type=int, default=15)
    p.add_argument("--batch", type=int, default=5)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--distillation", type=float, default=0.5, help="weight of the distillation term (T = 1)")
    args = p.parse_args()
    if args.epochs < 1 or args.batch < 1:
        raise SystemExit("--epochs and --batch must be >= 1")

    meta, test_rgb, test_labels, support_rgb, masks = load_set(args.set)
    stride = int(meta["stride"])
    base = load_params(args.model)
    head = load_head(args.head)
    test_x, support_x = to_input(test_rgb), to_input(support_rgb)
    result = {
        "settings": {
            "epochs": args.epochs,
            "batch": args.batch,
            "lr": args.lr,
            "optimizer": "adam (constant lr)",
            "distillation": args.distillation,
            "temperature": 1.0,
            "jax": jax.__version__,
            "optax": optax.__version__,
        }
    }
    for condition in ("noisy", "clean"):
        labels_w = jnp.asarray(coverage(masks[condition], stride))
        result[condition] = fine_tune(base, head, support_x, labels_w, test_x, test_labels, stride, args)
        best = result[condition]["epochs"][result[condition]["best_epoch"]]["scores"]["miou"]
        print(f"MD {condition}: best epoch {result[condition]['best_epoch']}, mIoU {best * 100:.2f}, "
              f"{result[condition]['train_s']:.2f} s", flush=True)
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
