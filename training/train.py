"""Pre-trains the plantnav scene model on the simulator and exports it.

    python training/train.py --margin 0.1 --seed 0 --out models/

Renders the training and held-out sets with the Rust simulator when they are
missing (training/data/, mostly the common variety so that the others are
under-represented, as in a real deployment), trains the network of
`model.py` with a cosine classifier under the ArcFace loss (additive angular
margin m, scale s) and a traversability head under binary cross-entropy,
checks that ONNX Runtime reproduces the JAX forward pass, and writes:

    <out>/<name>.onnx        the network (opset 17, dynamic N, H, W)
    <out>/<name>.head.json   the cosine head (scale, base class rows)
    <out>/<name>.golden.json an input crop and ONNX Runtime's outputs on it
    <out>/MODEL.md           the model card, with held-out figures (--card)

Deterministic by seed on one machine (JAX on CPU, fixed thread count).
"""

import argparse
import json
import os
import sys
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true intra_op_parallelism_threads=2")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from tqdm import tqdm  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data  # noqa: E402
import export  # noqa: E402
from model import count_params, forward, init_params, normalised_head  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(REPO, "training", "data")
TRAIN_SET, HELDOUT_SET = data.TRAIN_SET, data.HELDOUT_SET


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--margin", type=float, default=0.1, help="ArcFace additive angular margin m (radians)")
    p.add_argument("--scale", type=float, default=16.0, help="cosine scale s")
    p.add_argument("--dim", type=int, default=32, help="feature dimension D")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--crop", type=int, nargs=2, default=[128, 160], metavar=("H", "W"))
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--trav-weight", type=float, default=0.5, help="weight of the traversability loss")
    p.add_argument(
        "--appearance-weight",
        type=float,
        default=40.0,
        help="weight of the auxiliary loss that decodes each block's mean colour from the features",
    )
    p.add_argument(
        "--prototypes",
        type=int,
        default=4,
        help="head rows per class: k-means prototypes of the training features (0: the ArcFace weights)",
    )
    p.add_argument("--out", default=os.path.join(REPO, "models"))
    p.add_argument("--name", default="plantnav_scene")
    p.add_argument("--card", action=argparse.BooleanOptionalAction, default=True, help="write MODEL.md")
    return p.parse_args()


def arcface_logits(cos, onehot, margin, scale):
    """s * cos(theta + m) on the target class, s * cos(theta) elsewhere (with the usual
    fallback where theta + m would pass pi and cos stops decreasing)."""
    cos = jnp.clip(cos, -1.0 + 1e-7, 1.0 - 1e-7)
    sin = jnp.sqrt(1.0 - cos * cos)
    phi = cos * np.cos(margin) - sin * np.sin(margin)
    phi = jnp.where(cos > np.cos(np.pi - margin), phi, cos - np.sin(np.pi - margin) * margin)
    return scale * jnp.where(onehot, phi, cos)


def make_loss(args, class_weights):
    def loss_fn(params, rgb, cls, trav, trav_w):
        feats, t = forward(params, rgb)
        # Appearance: a linear decoder must recover each block's mean colour
        # from the features, so they keep what tells a purple leaf from a
        # brown box even where both are "artificial" to the classifier.
        # Without it the cosine loss collapses every non-plant thing onto one
        # direction and imprinting a new plant row claims all of them.
        n, _, h4, w4 = feats.shape
        block_rgb = rgb.reshape(n, 3, h4, 4, w4, 4).mean(axis=(3, 5))
        decoded = jnp.einsum("ndhw,cd->nchw", feats, params["appearance"]["w"]) + params["appearance"]["b"][None, :, None, None]
        appearance = jnp.mean((decoded - block_rgb) ** 2)
        cos = jnp.einsum("ndhw,cd->nhwc", feats, normalised_head(params))
        valid = cls != data.NONE
        target = jnp.where(valid, cls, 0)
        onehot = jax.nn.one_hot(target, data.NUM_CLASSES, dtype=bool)
        logits = arcface_logits(cos, onehot, args.margin, args.scale)
        ce = optax.softmax_cross_entropy_with_integer_labels(logits, target)
        w = valid * class_weights[target]
        ce = jnp.sum(ce * w) / jnp.maximum(jnp.sum(w), 1.0)
        p = jnp.clip(t[:, 0], 1e-6, 1 - 1e-6)
        bce = -(trav * jnp.log(p) + (1 - trav) * jnp.log(1 - p))
        bce = jnp.sum(bce * trav_w) / jnp.maximum(jnp.sum(trav_w), 1.0)
        return ce + args.trav_weight * bce + args.appearance_weight * appearance, (ce, bce)

    return loss_fn


def batches(ds, args, rng):
    n, h, w, _ = ds["rgb"].shape
    ch, cw = args.crop
    while True:
        idx = rng.integers(0, n, args.batch)
        rgb = np.empty((args.batch, 3, ch, cw), np.float32)
        cls = np.empty((args.batch, ch // 4, cw // 4), np.int32)
        trav = np.empty((args.batch, ch // 4, cw // 4), np.float32)
        tw = np.empty_like(trav)
        for b, i in enumerate(idx):
            y = 4 * rng.integers(0, (h - ch) // 4 + 1)
            x = 4 * rng.integers(0, (w - cw) // 4 + 1)
            flip = rng.random() < 0.5
            sl = (slice(y, y + ch), slice(x, x + cw))
            bl = (slice(y // 4, (y + ch) // 4), slice(x // 4, (x + cw) // 4))
            im = ds["rgb"][i][sl].astype(np.float32) / 255.0
            parts = [im.transpose(2, 0, 1), ds["cls"][i][bl], ds["trav"][i][bl], ds["trav_weight"][i][bl]]
            if flip:
                parts = [p[..., ::-1] for p in parts]
            rgb[b], cls[b], trav[b], tw[b] = parts
        yield rgb, cls, trav, tw


def features_of(params, rgb_u8, batch=8):
    """(features (N, H/4, W/4, D), traversability (N, H/4, W/4)) of uint8 images."""
    fwd = jax.jit(forward)
    feats, travs = [], []
    for i in range(0, len(rgb_u8), batch):
        x = jnp.asarray(rgb_u8[i : i + batch].astype(np.float32).transpose(0, 3, 1, 2) / 255.0)
        f, t = fwd(params, x)
        feats.append(np.asarray(f).transpose(0, 2, 3, 1))
        travs.append(np.asarray(t[:, 0]))
    return np.concatenate(feats), np.concatenate(travs)


def spherical_kmeans(x, k, rng, iterations=25):
    """k unit centroids of unit vectors x (n, D): k-means++ seeding, cosine assignment."""
    centres = [x[rng.integers(len(x))]]
    for _ in range(1, k):
        d = np.maximum(1.0 - np.max(x @ np.stack(centres).T, axis=1), 0.0) + 1e-12
        centres.append(x[rng.choice(len(x), p=d / d.sum())])
    c = np.stack(centres)
    for _ in range(iterations):
        assign = np.argmax(x @ c.T, axis=1)
        for j in range(k):
            if (assign == j).any():
                v = x[assign == j].sum(0)
                c[j] = v / np.linalg.norm(v)
    return c


def prototype_rows(params, ds, k, seed, images=200, per_class=60000):
    """The head: per class, k spherical k-means prototypes of its training features.

    Imprinting appends the normalised mean of touched features; base rows of
    the same kind (feature means, not ArcFace weights, which sit at an angle
    from the features they win) compete with it on equal terms, and several
    per class keep, e.g., boxes from sharing one prototype with pipes."""
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(ds["rgb"]), min(images, len(ds["rgb"])), replace=False))
    feats, _ = features_of(params, ds["rgb"][idx])
    cls = ds["cls"][idx]
    rows = []
    for c in range(data.NUM_CLASSES):
        x = feats[cls == c]
        if len(x) > per_class:
            x = x[rng.choice(len(x), per_class, replace=False)]
        for w in spherical_kmeans(x, k, rng):
            rows.append((c, w))
    return rows


def predict(params, rgb_u8, rows):
    """Class index per full-resolution pixel (nearest upsampling of the 1/4 map) and traversability."""
    feats, trav = features_of(params, rgb_u8)
    w = np.stack([r[1] for r in rows])
    row_class = np.array([r[0] for r in rows])
    cls = row_class[np.argmax(feats @ w.T, -1)]
    return np.repeat(np.repeat(cls, 4, 1), 4, 2), trav


def evaluate(params, ds, rows):
    """Per-class pixel accuracy (recall), plant accuracy per variety, traversability accuracy."""
    pred, trav = predict(params, ds["rgb"], rows)
    lab = ds["labels"]
    out = {"class_accuracy": {}, "plant_accuracy_by_variety": {}, "class_pixels": {}}
    for c, name in enumerate(export.CLASSES):
        m = lab == c
        out["class_accuracy"][name] = float((pred[m] == c).mean())
        out["class_pixels"][name] = int(m.sum())
    for v, name in enumerate(ds["varieties"]):
        m = (lab == 0) & (ds["variety"] == v)
        out["plant_accuracy_by_variety"][name] = float((pred[m] == 0).mean()) if m.any() else None
    valid = ds["trav_weight"] > 0.5
    out["traversability_accuracy"] = float(((trav > 0.5) == (ds["trav"] > 0.5))[valid].mean())
    return out


def onnx_check(path, params, rgb):
    """ONNX Runtime on the exported graph must match the JAX forward pass."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    f_onnx, t_onnx = sess.run(["features", "traversability"], {"rgb": rgb})
    f_jax, t_jax = forward(params, jnp.asarray(rgb))
    diff = max(float(np.abs(f_onnx - np.asarray(f_jax)).max()), float(np.abs(t_onnx - np.asarray(t_jax)).max()))
    if diff > 1e-4:
        raise SystemExit(f"ONNX Runtime differs from JAX by {diff:.2e}")
    return sess, diff


def inference_ms(sess, h, w, runs=20):
    x = np.random.default_rng(0).random((1, 3, h, w), dtype=np.float32)
    sess.run(None, {"rgb": x})
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        sess.run(None, {"rgb": x})
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def write_golden(sess, heldout, path):
    """A 64x48 crop of a held-out frame and ONNX Runtime's outputs on it, for the Rust test."""
    crop = heldout["rgb"][0][96:144, 128:192]
    x = crop.astype(np.float32).transpose(2, 0, 1)[None] / 255.0
    f, t = sess.run(["features", "traversability"], {"rgb": x})
    golden = {
        "width": 64,
        "height": 48,
        "rgb": crop.reshape(-1).tolist(),
        "features_shape": list(f.shape),
        "features": [round(float(v), 7) for v in f.reshape(-1)],
        "traversability_shape": list(t.shape),
        "traversability": [round(float(v), 7) for v in t.reshape(-1)],
    }
    export.write_atomically(path, json.dumps(golden).encode())


def write_card(args, path, stats, train_s, n_params, onnx_bytes, timings, diff):
    acc = stats["class_accuracy"]
    var = stats["plant_accuracy_by_variety"]
    common = var["common"]
    lines = [
        "# plantnav scene model — model card",
        "",
        "Written by `python training/train.py "
        f"--margin {args.margin} --seed {args.seed} --out models/` (do not edit by hand).",
        "",
        "## What it is",
        "",
        f"- A fully convolutional network, {n_params:,} parameters "
        f"({onnx_bytes / 1024:.0f} KiB as ONNX, float32), `training/model.py`.",
        "- Input `rgb` [N, 3, H, W], float RGB in [0, 1], H and W multiples of 8 (trained on 320x240 frames, "
        f"{args.crop[0]}x{args.crop[1]} crops).",
        f"- Outputs `features` [N, {args.dim}, H/4, W/4], L2-normalised per pixel, and `traversability` "
        "[N, 1, H/4, W/4], a probability.",
        f"- Cosine head `{args.name}.head.json`: scale s = {args.scale}; "
        + (
            f"{args.prototypes} rows per class (plant, artificial_object, ground), the spherical k-means "
            "prototypes of that class's training features (the ArcFace weights train the network; the head "
            "uses feature prototypes, the same kind of vector imprinting appends)"
            if args.prototypes > 0
            else "the ArcFace class weights, one row per class"
        )
        + "; a pixel's class is that of the row with the largest s cos(theta).",
        "",
        "## Training",
        "",
        f"- Data: {TRAIN_SET['count']} frames from the simulator (`examples/export_dataset.rs`, seed "
        f"{TRAIN_SET['seed']}), varieties common/yellowing/flowering/shadow in proportions "
        f"{TRAIN_SET['varieties']}, so the other varieties are under-represented as in a real deployment; "
        "flowering is left out entirely: it plays the unfamiliar variety a deployment meets, which the demo "
        "(`cargo xtask demo`) teaches the model by touch.",
        f"- Loss: ArcFace (additive angular margin m = {args.margin}, s = {args.scale}) over the 1/4-resolution "
        "block labels (majority class covering at least half the block; class-balanced), plus "
        f"{args.trav_weight} x binary cross-entropy for traversability, plus {args.appearance_weight} x the mean "
        "squared error of a linear decoder of each block's mean colour from the features (training only: it keeps "
        "appearance in the features, so that an unfamiliar plant and a box do not share one direction).",
        f"- Adam, lr {args.lr} with cosine decay, {args.steps} steps of batch {args.batch}, random crops and "
        f"horizontal flips, seed {args.seed}; {train_s / 60:.1f} min on this machine's 2 CPU cores (JAX "
        f"{jax.__version__}).",
        f"- ONNX Runtime reproduces the JAX forward pass to {diff:.1e} (checked at export).",
        "",
        "## Held-out accuracy",
        "",
        f"{HELDOUT_SET['count']} frames rendered with another seed ({HELDOUT_SET['seed']}) and all varieties "
        "equally often; per-pixel accuracy (recall) at full resolution, the 1/4 map upsampled by nearest.",
        "",
        "| class | accuracy | pixels |",
        "|---|---|---|",
    ]
    for name in export.CLASSES:
        lines.append(f"| {name} | {acc[name] * 100:.1f} % | {stats['class_pixels'][name]:,} |")
    lines += ["", "| plant variety | plant accuracy | vs common |", "|---|---|---|"]
    for name, a in var.items():
        lines.append(f"| {name} | {a * 100:.1f} % | {(a - common) * 100:+.1f} points |" if a is not None else f"| {name} | – | |")
    lines += [
        "",
        f"Traversability (thresholded at 0.5) agrees with the ground truth on {stats['traversability_accuracy'] * 100:.1f} %"
        " of labelled blocks.",
        "",
        "The Rust test `plugins/ort/tests/accuracy.rs` checks the shipped model on fresh frames of the common "
        "variety (>= 90 % per class) through plantnav-ort.",
        "",
        "## Inference time",
        "",
        "ONNX Runtime (Python, CPU provider, 2 intra-op threads), median of 20 runs, batch 1, on this machine:",
        "",
        "| input | ms |",
        "|---|---|",
    ]
    for (h, w), ms in timings.items():
        lines.append(f"| {w}x{h} | {ms:.1f} |")
    lines += ["", "From Rust: `cargo run --release -p plantnav-ort --example bench_inference`.", ""]
    export.write_atomically(path, "\n".join(lines).encode())


def main():
    args = parse_args()
    if any(c % 8 for c in args.crop):
        raise SystemExit(f"--crop {args.crop}: both sides must be multiples of 8")
    os.makedirs(args.out, exist_ok=True)
    train_dir, heldout_dir = os.path.join(DATA, "train"), os.path.join(DATA, "heldout")
    data.ensure(train_dir, repo=REPO, **TRAIN_SET)
    data.ensure(heldout_dir, repo=REPO, **HELDOUT_SET)
    ds, heldout = data.load(train_dir), data.load(heldout_dir)

    freq = np.array([(ds["cls"] == c).sum() for c in range(data.NUM_CLASSES)], np.float64)
    class_weights = jnp.asarray((freq.sum() / freq) ** 0.5 / ((freq.sum() / freq) ** 0.5).mean(), jnp.float32)

    params = init_params(jax.random.PRNGKey(args.seed), args.dim)
    # Training-only decoder of the appearance loss (not exported).
    params["appearance"] = {"w": jnp.zeros((3, args.dim), jnp.float32), "b": jnp.full((3,), 0.5, jnp.float32)}
    sched = optax.warmup_cosine_decay_schedule(0.0, args.lr, min(100, args.steps // 10), args.steps, args.lr * 0.02)
    opt = optax.adam(sched)
    state = opt.init(params)
    loss_fn = make_loss(args, class_weights)

    @jax.jit
    def step(params, state, *b):
        (loss, (ce, bce)), g = jax.value_and_grad(loss_fn, has_aux=True)(params, *b)
        updates, state = opt.update(g, state, params)
        return optax.apply_updates(params, updates), state, loss, ce, bce

    rng = np.random.default_rng(args.seed)
    gen = batches(ds, args, rng)
    t0 = time.time()
    bar = tqdm(range(args.steps), desc=f"train m={args.margin}", unit="step")
    for i in bar:
        params, state, loss, ce, bce = step(params, state, *next(gen))
        if i % 25 == 0:
            bar.set_postfix(loss=f"{float(loss):.3f}", ce=f"{float(ce):.3f}", bce=f"{float(bce):.3f}")
    train_s = time.time() - t0

    if args.prototypes > 0:
        rows = prototype_rows(params, ds, args.prototypes, args.seed)
    else:
        rows = list(enumerate(np.asarray(normalised_head(params))))
    stats = evaluate(params, heldout, rows)
    print(json.dumps(stats, indent=1))
    onnx_path = os.path.join(args.out, f"{args.name}.onnx")
    export.save(params, rows, args.scale, onnx_path, os.path.join(args.out, f"{args.name}.head.json"))
    sess, diff = onnx_check(onnx_path, params, heldout["rgb"][:2].astype(np.float32).transpose(0, 3, 1, 2) / 255.0)
    write_golden(sess, heldout, os.path.join(args.out, f"{args.name}.golden.json"))
    stats.update(margin=args.margin, scale=args.scale, seed=args.seed, steps=args.steps, train_seconds=train_s)
    export.write_atomically(os.path.join(args.out, f"{args.name}.stats.json"), json.dumps(stats, indent=1).encode())
    if args.card:
        timings = {(240, 320): inference_ms(sess, 240, 320), (480, 640): inference_ms(sess, 480, 640)}
        write_card(args, os.path.join(args.out, "MODEL.md"), stats, train_s, count_params({k: v for k, v in params.items() if k != "appearance"}),
                   os.path.getsize(onnx_path), timings, diff)
    print(f"wrote {onnx_path} ({train_s / 60:.1f} min training)")


if __name__ == "__main__":
    main()
