#!/usr/bin/env python3
"""Writes the suite tables of docs/results.md from suites' summary.csv files.

Usage: python3 scripts/suite_report.py DIR [DIR ...] [--out docs/results.md]
Each DIR is an `ncds-train suite` folder (its summary.csv). The 2-D motions'
tables replace what stands between the BEGIN/END suite_report.py markers
of --out: per kind, mean, median and worst over all jobs (motions × seeds);
per motion, the mean over seeds and the default kind's ratio to `ncds` on
the same motion and seed (the worst over seeds). Stacked motions (`A+B`,
D > 2: the paper's Table 1 columns) go between the BEGIN/END
suite_report.py stacked markers: per motion and kind, the mean and worst
over seeds.
"""
import argparse, csv, json, os, statistics, sys
from collections import defaultdict

from page_block import replace_block

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BEGIN = "<!-- BEGIN suite_report.py -->"
END = "<!-- END suite_report.py -->"
BEGIN_STACKED = "<!-- BEGIN suite_report.py stacked -->"
END_STACKED = "<!-- END suite_report.py stacked -->"
METRICS = [("dtwd_point_mean", "DTWD per point (mm)", max), ("rmse", "RMSE (mm)", max),
           ("frechet", "Fréchet (mm)", max), ("dist_3t_max", "3T (mm)", max),
           ("reach_frac", "reach", min), ("ood_reach_frac", "OOD reach", min),
           ("ood_excursion_max", "OOD excursion (mm)", max), ("train_s", "train (s)", max)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+", metavar="DIR")
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "results.md"))
    a = ap.parse_args()
    rows, dims = [], {}
    for d in a.dirs:
        with open(os.path.join(d, "summary.csv")) as f:
            rows += list(csv.DictReader(f))
        dims.update(csv_dims(d))
    for r in rows:
        for k, _, _ in METRICS:
            r[k] = float(r[k])
    # Table 1's columns: stacked LASA motions and the users' own CSV
    # motions (e.g. the 7-DoF Panda sets), with their dimension.
    for r in rows:
        r["dim"] = dims.get(r["motion"], 2 * (r["motion"].count("+") + 1))
    stacked = [r for r in rows if "+" in r["motion"] or r["motion"] in dims]
    rows = [r for r in rows if r not in stacked]
    if stacked:
        block = stacked_block(stacked)
        replace_block(a.out, BEGIN_STACKED, END_STACKED, block)
        print(block)
    if not rows:
        return 0
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    motions = list(dict.fromkeys(r["motion"] for r in rows))
    seeds = sorted({int(r["seed"]) for r in rows})
    out = [BEGIN, f"Produced by `python3 scripts/suite_report.py DIR` from `ncds-train suite --lasa all "
           f"--kinds {','.join(kinds)} --seeds {len(seeds)} -o DIR` ({len(rows)} jobs).", ""]
    out.append("| kind | jobs | statistic | " + " | ".join(h for _, h, _ in METRICS) + " |")
    out.append("|---" * (3 + len(METRICS)) + "|")
    for k in kinds:
        rs = [r for r in rows if r["kind"] == k]
        for name, f in [("mean", statistics.mean), ("median", statistics.median), ("worst", None)]:
            cells = []
            for m, _, worst in METRICS:
                vals = [r[m] for r in rs]
                v = worst(vals) if f is None else f(vals)
                cells.append(f"{v:.3f}" if m.endswith("frac") else f"{v:.2f}")
            out.append(f"| {k} | {len(rs)} | {name} | " + " | ".join(cells) + " |")
    by = defaultdict(dict)
    for r in rows:
        by[(r["motion"], int(r["seed"]))][r["kind"]] = r
    ratios = []
    if "metric" in kinds and "ncds" in kinds:
        for (mo, s), d in by.items():
            if "metric" in d and "ncds" in d:
                ratios.append((d["metric"]["dtwd_point_mean"] / d["ncds"]["dtwd_point_mean"], mo, s))
        ratios.sort()
        w = ratios[-1]
        med_m = statistics.median(r["dtwd_point_mean"] for r in rows if r["kind"] == "metric")
        med_n = statistics.median(r["dtwd_point_mean"] for r in rows if r["kind"] == "ncds")
        out += ["", f"Default (`metric`) against `ncds` on the same motion and seed: per-point DTWD ratio "
                f"median {statistics.median(x[0] for x in ratios):.2f}, worst {w[0]:.2f} ({w[1]}, seed {w[2]}); "
                f"{sum(1 for x in ratios if x[0] <= 1.5)} of {len(ratios)} jobs within 1.5×; medians "
                f"{med_m:.2f} against {med_n:.2f} mm."]
    out += ["", "| motion | " + " | ".join(f"`{k}` DTWD/pt (mm)" for k in kinds)
            + (" | `metric` / `ncds` (worst seed)" if ratios else "")
            + " | " + " | ".join(f"`{k}` 3T (mm)" for k in kinds) + " |",
            "|---" * (1 + 2 * len(kinds) + (1 if ratios else 0)) + "|"]
    for mo in motions:
        cells = []
        for k in kinds:
            v = [by[(mo, s)][k]["dtwd_point_mean"] for s in seeds if k in by[(mo, s)]]
            cells.append(f"{statistics.mean(v):.2f}" if v else "")
        if ratios:
            rr = [x[0] for x in ratios if x[1] == mo]
            cells.append(f"{max(rr):.2f}" if rr else "")
        for k in kinds:
            v = [by[(mo, s)][k]["dist_3t_max"] for s in seeds if k in by[(mo, s)]]
            cells.append(f"{max(v):.4f}" if v else "")
        out.append(f"| {mo} | " + " | ".join(cells) + " |")
    out.append(END)
    block = "\n".join(out)
    replace_block(a.out, BEGIN, END, block)
    print(block)


def csv_dims(folder):
    """The dimension of each CSV motion of a suite's plan (manifest.json,
    `csv:PATH` motions), from the file's `x1..xD` header, by label (stem)."""
    path = os.path.join(folder, "manifest.json")
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        jobs = json.load(f)["jobs"]
    dims = {}
    for j in jobs:
        if j["motion"].startswith("csv:"):
            src = j["motion"][4:]
            with open(src) as f:
                header = f.readline().strip().split(",")
            dims[os.path.splitext(os.path.basename(src))[0]] = sum(1 for c in header if c.startswith("x"))
    return dims


def stacked_block(rows):
    """Per stacked motion and kind: mean and worst over seeds."""
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    motions = list(dict.fromkeys(r["motion"] for r in rows))
    seeds = sorted({int(r["seed"]) for r in rows})
    lasa = [m for m in motions if "+" in m]
    own = [m for m in motions if "+" not in m]
    source = (f"--lasa {','.join(lasa)}" if lasa else "") + (" --csv " + ",".join(f"{m}.csv" for m in own) if own else "")
    out = [BEGIN_STACKED, f"Produced by `python3 scripts/suite_report.py DIR` from `ncds-train suite {source.strip()} "
           f"--kinds {','.join(kinds)} --seeds {len(seeds)} -o DIR` ({len(rows)} jobs); "
           "mean over seeds, worst seed in brackets; data units (mm for LASA, rad for joint data).", "",
           "| motion | D | kind | DTWD per point | RMSE | Fréchet | 3T | reach | OOD reach | train (s) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for mo in motions:
        for k in kinds:
            rs = [r for r in rows if r["motion"] == mo and r["kind"] == k]
            if not rs:
                continue
            cells = []
            for m, _, worst in METRICS:
                if m == "ood_excursion_max":
                    continue
                vals = [r[m] for r in rs]
                fmt = ("{:.3f}" if m.endswith("frac") or max(vals) < 1
                       else "{:.1e}" if max(vals) >= 1e4 else "{:.2f}")
                cells.append(f"{fmt.format(statistics.mean(vals))} ({fmt.format(worst(vals))})")
            out.append(f"| {mo} | {rs[0]['dim']} | {k} | " + " | ".join(cells) + " |")
    out.append(END_STACKED)
    return "\n".join(out)


if __name__ == "__main__":
    sys.exit(main())
