#!/usr/bin/env python3
"""tests/make_demos.py --dim D [--demos N] -o DEMOS_CSV [--starts STARTS_CSV]

Writes smooth demonstrations in R^D that end at the origin, as
`demo,t,x1..xD` (the `ncds-train train --csv` format), and optionally their
start states as `x1..xD` (the `ncds-train rollout --starts` format). Each
demo is a decaying sum of two sinusoids per coordinate, with phases and
amplitudes from a fixed seed, so the data are reproducible. Fixture data
for dimensions no LASA set has (the rigs' D = 5 model)."""

from __future__ import annotations

import argparse
import math
import random


def demos(dim: int, n: int, samples: int = 400, duration: float = 4.0):
    rng = random.Random(5)
    amp = [rng.uniform(20.0, 50.0) for _ in range(dim)]
    phase = [rng.uniform(0.0, math.pi) for _ in range(dim)]
    out = []
    for d in range(n):
        scale = 1.0 + 0.08 * (d - (n - 1) / 2)
        traj = []
        for i in range(samples):
            t = duration * i / (samples - 1)
            s = 1.0 - t / duration  # 1 at the start, 0 at the target
            x = [scale * amp[k] * s * (math.sin(phase[k] + 1.5 * s) + 0.3 * math.sin(3.0 * s + k)) for k in range(dim)]
            traj.append((t, x))
        out.append(traj)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dim", type=int, required=True)
    ap.add_argument("--demos", type=int, default=3)
    ap.add_argument("-o", required=True)
    ap.add_argument("--starts")
    a = ap.parse_args()
    ds = demos(a.dim, a.demos)
    cols = [f"x{k + 1}" for k in range(a.dim)]
    with open(a.o, "w") as f:
        f.write(",".join(["demo", "t"] + cols) + "\n")
        for d, traj in enumerate(ds):
            for t, x in traj:
                f.write(",".join([str(d), f"{t:.6f}"] + [f"{v:.6f}" for v in x]) + "\n")
    if a.starts:
        with open(a.starts, "w") as f:
            f.write(",".join(cols) + "\n")
            for traj in ds:
                f.write(",".join(f"{v:.6f}" for v in traj[0][1]) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
