#!/usr/bin/env python3
"""Obstacle avoidance on the ten LASA test shapes: the default kind (seed 0,
trained at its defaults into out/obstacles/ when missing) with obstacles
placed across its path, measured by `ncds-train eval --obstacles`. Prints
the Markdown table of docs/results.md ("Obstacles") and draws the Sshape
figure (docs/img/obstacles-sshape.png with --figure).

Each shape gets two layouts: one circle of radius 7 % of the data's scale
(its largest distance from the target) centred on the model's path from
demo 0's start at 40 % of the demo's duration, margin 1 % of the scale;
and that circle plus an ellipse (10 % × 4 %, yaw 30°) at 70 % of the path
from demo 1's start.

usage: scripts/obstacle_report.py [--shapes A,B,...] [--figure]"""

import argparse
import csv
import json
import math
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "out" / "obstacles"
BIN = REPO / "target" / "release" / "ncds-train"
SHAPES = "Angle,CShape,GShape,JShape,LShape,NShape,PShape,Sshape,Sine,Worm"


def path(model, shape):
    """The model's rollouts from the demo starts (3 durations at 20 ms): {start: [[x1, x2], ...]}."""
    out = OUT / f"{shape}-path.csv"
    subprocess.run([BIN, "rollout", model, "--lasa", shape, "-o", out], check=True)
    trajs = {}
    with open(out) as f:
        for r in csv.DictReader(f):
            trajs.setdefault(int(r["start"]), []).append([float(r["x1"]), float(r["x2"])])
    return trajs


def layouts(trajs):
    """The one-circle and the circle-and-ellipse layouts as CSV rows."""
    scale = max(math.hypot(*x) for t in trajs.values() for x in t)  # the target is the origin
    third = len(trajs[0]) // 3  # one duration of the 3 rolled out
    c0 = trajs[0][int(0.4 * third)]
    c1 = trajs[1][int(0.7 * third)]
    circle = [c0[0], c0[1], 0.07 * scale, 0.07 * scale, 0.01 * scale, 0.0]
    ellipse = [c1[0], c1[1], 0.10 * scale, 0.04 * scale, 0.01 * scale, 30.0]
    return {"one circle": [circle], "circle + ellipse": [circle, ellipse]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shapes", default=SHAPES)
    ap.add_argument("--figure", action="store_true")
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    print("| shape | obstacles | reach | stalled | min Γ (margin) | inside | DTWD per point (mm): alone → around | saddles (unstable eigenvalue, 1/s) | V grows at (of modulated points) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for shape in a.shapes.split(","):
        model = OUT / f"{shape}.ncds"
        if not model.exists():
            subprocess.run([BIN, "train", "--lasa", shape, "--quiet", "-o", model], check=True)
        trajs = path(model, shape)
        for label, rows in layouts(trajs).items():
            tag = "1" if len(rows) == 1 else "2"
            obs = OUT / f"{shape}-obstacles{tag}.csv"
            with open(obs, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["x1", "x2", "r1", "r2", "margin", "yaw_deg"])
                w.writerows(rows)
            js = OUT / f"{shape}-obstacles{tag}.json"
            subprocess.run([BIN, "eval", model, "--lasa", shape, "--obstacles", obs, "--json", js],
                           check=True, stdout=subprocess.DEVNULL)
            r = json.loads(js.read_text())
            o = r["obstacles"]
            saddles = ", ".join(f"{s['max_eig']:+.1f}" for s in o["saddles"])
            v = o["v_increasing_frac"]
            print(f"| {shape} | {label} | {o['reached']}/{o['starts']} | {len(o['stalled'])} | {o['min_gamma']:.3f} | "
                  f"{o['entered']} | {r['dtwd_point_mean']:.2f} → {o['dtwd_point_mean']:.2f} | {len(o['saddles'])}: {saddles} | "
                  f"{100 * v:.1f} % of {o['modulated_points']} |")
            if a.figure and shape == "Sshape" and tag == "2":
                subprocess.run([BIN, "plot", model, "--lasa", shape, "--obstacles", obs,
                                "-o", REPO / "docs" / "img" / "obstacles-sshape.png"], check=True)


if __name__ == "__main__":
    main()
