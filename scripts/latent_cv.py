#!/usr/bin/env python3
"""Leave-one-demo-out cross-validation of the latent option against the
direct default kind on the high-dimensional sets of docs/data.md
(`scripts/latent_report.py` makes them). For each set, each model and
each demo k: train on every demo but k (`ncds-train train --csv`, the
model's flags, `--seed`), then `ncds-train eval` on demo k alone, and
record its per-point DTWD (over the demo's own samples: 1 000 for the
LASA sets, 250 for the Panda ones) and whether its
rollout reaches the target. Two trainings run at a time. Writes
OUT/cv.json and prints Markdown: per set and model the mean held-out
DTWD over the folds, its standard error, the worst fold, on how many
folds the latent model is closer than the direct one, and the paired
difference's mean and standard error.

usage: scripts/latent_cv.py [-o OUT] [--sets NAME,...] [--seed N] [--epochs N]
                           [--latent-flags "..."] [--direct-flags "..."] [--jobs N]"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shlex
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from latent_report import REPO, SETS, build, evaluate, hold_out, make_csv, train  # noqa: E402


def folds(path: Path, out: Path) -> list[tuple[str, Path, Path]]:
    """One (demo, training CSV without it, CSV of it alone) per demo."""
    with open(path) as f:
        rows = list(csv.reader(f))
    result = []
    for name in dict.fromkeys(r[0] for r in rows[1:]):
        tr, ho = out / f"{path.stem}.no-{name}.csv", out / f"{path.stem}.only-{name}.csv"
        hold_out(rows, name, tr, ho)
        result.append((name, tr, ho))
    return result


def mean_se(xs: list[float]) -> tuple[float, float]:
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, float("nan")
    var = sum((x - m) ** 2 for x in xs) / (len(xs) - 1)
    return m, math.sqrt(var / len(xs))


def models(d: int, latent_flags: str | None, direct_flags: str | None,
           epochs: int | None) -> list[tuple[str, list[str]]]:
    """The two models of a fold and their `train` flags: the direct one
    with `direct_flags` (train's defaults without), the latent one with
    `latent_flags` (`--latent d` without), both with `--epochs` if given."""
    tail = [] if epochs is None else ["--epochs", str(epochs)]
    direct = shlex.split(direct_flags) if direct_flags else []
    latent = shlex.split(latent_flags) if latent_flags else ["--latent", str(d)]
    return [("direct", direct + tail), ("latent", latent + tail)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-o", dest="out", default=str(REPO / "out" / "latent-cv"))
    ap.add_argument("--sets", default="lasa8d")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, help="train every model this many epochs (default: train's own)")
    ap.add_argument("--latent-flags", help="the latent model's flags (default: --latent d of the set)")
    ap.add_argument("--direct-flags", help="the direct model's extra flags (default: none, train's defaults)")
    ap.add_argument("--jobs", type=int, default=2, help="trainings at a time")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    build()
    tasks = []
    for name in a.sets.split(","):
        _, _, d = SETS[name]
        pair = models(d, a.latent_flags, a.direct_flags, a.epochs)
        data = make_csv(name, out, a.seed)
        for demo, tr, ho in folds(data, out):
            for label, flags in pair:
                tasks.append((name, label, demo, tr, ho, flags))

    def job(t):
        name, label, demo, tr, ho, flags = t
        model = out / f"{name}-{label}-no-{demo}.ncds"
        seconds = train(tr, model, flags, a.seed)
        ev = evaluate(model, ho)
        row = {"set": name, "model": label, "demo": demo, "flags": flags, "train_s": seconds,
               "dtwd_point": ev["dtwd_point_mean"], "dist_3t": ev["dist_after_3t_max"],
               "reach_frac": ev["reach_frac"]}
        print(json.dumps(row), file=sys.stderr, flush=True)
        return row

    with ThreadPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(job, tasks))
    (out / "cv.json").write_text(json.dumps(rows, indent=1))
    print(f"Produced by `python3 scripts/latent_cv.py --sets {a.sets} --seed {a.seed}"
          + (f" --epochs {a.epochs}" if a.epochs else "")
          + (f" --latent-flags \"{a.latent_flags}\"" if a.latent_flags else "")
          + (f" --direct-flags \"{a.direct_flags}\"" if a.direct_flags else "") + "`.\n")
    print("| set | model | folds | held-out DTWD per point, mean (s.e.) | worst fold | reach | train (s, mean) |")
    print("|---|---|---|---|---|---|---|")
    for name in a.sets.split(","):
        by = {label: {r["demo"]: r for r in rows if r["set"] == name and r["model"] == label}
              for label in ("direct", "latent")}
        for label, rs in by.items():
            xs = [r["dtwd_point"] for r in rs.values()]
            m, se = mean_se(xs)
            reach = sum(r["reach_frac"] >= 1.0 for r in rs.values())
            t = sum(r["train_s"] for r in rs.values()) / len(rs)
            print(f"| {name} | {label} | {len(xs)} | {m:.4g} ({se:.2g}) | {max(xs):.4g} | "
                  f"{reach}/{len(xs)} | {t:.1f} |")
        diffs = [by["latent"][k]["dtwd_point"] - by["direct"][k]["dtwd_point"] for k in by["direct"]]
        m, se = mean_se(diffs)
        wins = sum(x < 0 for x in diffs)
        print(f"| {name} | latent − direct | {len(diffs)} | {m:+.4g} ({se:.2g}) | latent closer on "
              f"{wins}/{len(diffs)} folds | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
