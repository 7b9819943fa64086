"""How far the scene model's features keep an unfamiliar plant apart from objects.

    python training/separation.py [--model models/plantnav_scene.onnx] [--json out.json]

Imprinting adds a plant row: the normalised mean of touched features. It is
only safe where that row wins the plant's pixels and not those of boxes,
pipes or people. On the held-out frames (training/data/heldout, all
varieties), each frame showing enough of the flowering variety (left out of
training) gives one such row, from its flowering blocks; the row is added to
the shipped head and judged on the blocks of every held-out frame:

- `flowering_won`: share of flowering blocks the row (or any plant row) wins;
- `<part>_won`: share of that part's blocks (pot, box, pipe, shelf, person)
  the row turns into plant (they were not plant under the shipped head);
- the same at the narrowest `min_cos` of the guard's ladder (the 10 %
  quantiles of the row's own cosines) that keeps every part under 2 %;
- `rival_share`: flowering blocks within 0.94 cosine of a non-plant base row
  (`RefineConfig::max_rival_cos` leaves them out of the training mask).

Medians over the rows are printed. No Rust and no training involved: a
check of the feature space itself, run before shipping a retrained model.
"""

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MIN_BLOCKS = 40
MAX_PART_SHARE = 0.02
RIVAL_COS = 0.94


def features(model, rgb_u8):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    sess = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
    out = []
    for im in rgb_u8:
        x = im.astype(np.float32).transpose(2, 0, 1)[None] / 255.0
        out.append(sess.run(["features"], {"rgb": x})[0][0].transpose(1, 2, 0))
    return np.stack(out)


def block_centre(a):
    """Full-resolution (N, H, W) -> the value at each 4x4 block's centre pixel."""
    return a[:, data.STRIDE // 2 :: data.STRIDE, data.STRIDE // 2 :: data.STRIDE]


def measure(model, head_path, heldout):
    with open(head_path) as f:
        head = json.load(f)
    classes = ["plant", "artificial_object", "ground"]
    w = np.array([r["weight"] for r in head["rows"]], np.float32)
    row_class = np.array([classes.index(r["class"]) for r in head["rows"]])
    feats = features(model, heldout["rgb"])
    n, hb, wb, d = feats.shape
    cls = heldout["cls"][:, :hb, :wb]
    part = block_centre(heldout["part"])[:, :hb, :wb]
    variety = block_centre(heldout["variety"])[:, :hb, :wb]
    flowering_index = heldout["varieties"].index("flowering")
    flowering = (cls == 0) & (variety == flowering_index)
    x = feats.reshape(-1, d)
    cos = x @ w.T
    best = cos.argmax(1)
    plant_now = row_class[best] == 0
    best_other = np.where(row_class[None, :] == 0, -2.0, cos).max(1)
    best_all = cos.max(1)
    flat_flowering = flowering.reshape(-1)
    flat_part = part.reshape(-1)
    flat_cls = cls.reshape(-1)
    kinds = {name: (flat_cls == 1) & (flat_part == i) for i, name in enumerate(heldout["parts"]) if name not in ("leaf", "stem")}
    rival = float((best_other[flat_flowering] >= RIVAL_COS).mean())

    results = []
    for i in range(n):
        m = flowering[i].reshape(-1)
        if m.sum() < MIN_BLOCKS:
            continue
        v = feats[i].reshape(-1, d)[m].sum(0)
        row = v / np.linalg.norm(v)
        c = x @ row
        wins = c > best_all  # the new row beats every base row

        def shares(t):
            won = (wins & (c >= t)) | plant_now
            out = {"flowering_won": float(won[flat_flowering].mean())}
            for name, k in kinds.items():
                if k.any():
                    out[f"{name}_won"] = float((won & ~plant_now)[k].sum() / k.sum())
            return out

        plain = shares(-1.0)
        own = np.sort(feats[i].reshape(-1, d)[m] @ row)
        narrowed = None
        for q in range(0, 10):
            t = float(own[len(own) * q // 10])
            s = shares(t)
            if all(val <= MAX_PART_SHARE for key, val in s.items() if key != "flowering_won"):
                narrowed = dict(s, min_cos=t)
                break
        results.append({"frame": i, "plain": plain, "narrowed": narrowed})
    return {"rows": len(results), "rival_share": rival, "results": results}


def summary(m):
    lines = [f"rows from held-out frames: {m['rows']}; flowering blocks within {RIVAL_COS} of a non-plant row: {m['rival_share'] * 100:.1f} %"]
    plain = [r["plain"] for r in m["results"]]
    keys = list(plain[0].keys()) if plain else []
    lines.append("median over rows, no threshold: " + ", ".join(f"{k} {np.median([p[k] for p in plain]) * 100:.1f} %" for k in keys))
    narrowed = [r["narrowed"] for r in m["results"] if r["narrowed"] is not None]
    lines.append(f"rows that some min_cos keeps under {MAX_PART_SHARE * 100:.0f} % of every part: {len(narrowed)} of {len(plain)}")
    won = sorted(r["narrowed"]["flowering_won"] if r["narrowed"] else 0.0 for r in m["results"])
    if won:
        lines.append(f"flowering won at that min_cos (0 where none): median {np.median(won) * 100:.1f} %")
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=os.path.join(REPO, "models", "plantnav_scene.onnx"))
    p.add_argument("--head", default=None, help="default: the model's .head.json beside it")
    p.add_argument("--json", default=None, help="also write the per-row figures here")
    args = p.parse_args()
    head = args.head or args.model.replace(".onnx", ".head.json")
    heldout_dir = os.path.join(REPO, "training", "data", "heldout")
    data.ensure(heldout_dir, repo=REPO, **data.HELDOUT_SET)
    m = measure(args.model, head, data.load(heldout_dir))
    print(summary(m))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(m, f, indent=1)


if __name__ == "__main__":
    main()
