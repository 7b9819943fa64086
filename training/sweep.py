"""The margin sweep: the scene model pre-trained with m in {0.0, ..., 0.5},
everything else as the shipped model, into models/sweep/m<m>/.

    python training/sweep.py [--margins 0.0 0.1 ...] [--out models/sweep]

About 6 minutes per model on 2 CPU cores. The evaluation (issue 6) reads
these folders.
"""

import argparse
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=os.path.join(os.path.dirname(HERE), "models", "sweep"))
    args, rest = p.parse_known_args()
    for m in args.margins:
        out = os.path.join(args.out, f"m{m:.1f}")
        cmd = [sys.executable, os.path.join(HERE, "train.py"), "--margin", str(m), "--seed", str(args.seed),
               "--out", out, "--no-card", *rest]
        print(" ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)


if __name__ == "__main__":
    main()
