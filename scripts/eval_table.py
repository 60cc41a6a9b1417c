#!/usr/bin/env python3
"""Train every model kind on the test shapes and write the ten-shape table of docs/results.md.

Usage: python3 scripts/eval_table.py [--out docs/results.md] [--shapes A,B,...] [--kinds metric,ncds,anchored] [--extra FLAGS]
Needs a release build of ncds-train (cargo build --release) and the LASA data.
The table replaces what stands between the BEGIN/END markers of --out (the
rest of the page is kept); a file without the markers is written whole.
"""
import argparse, json, os, subprocess, sys, time, tempfile

from page_block import replace_block

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "ncds-train")
BEGIN = "<!-- BEGIN eval_table.py -->"
END = "<!-- END eval_table.py -->"
SHAPES = "Angle,CShape,GShape,JShape,LShape,NShape,PShape,Sshape,Sine,Worm"

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "results.md"))
    ap.add_argument("--shapes", default=SHAPES)
    ap.add_argument("--kinds", default="metric,ncds,anchored")
    ap.add_argument("--extra", default="", help="extra flags for `train`, e.g. --extra=--skew or --extra='--seed 1'")
    ap.add_argument("--bin", default=BIN, help="the ncds-train binary")
    a = ap.parse_args()
    rows = []
    work = tempfile.mkdtemp(prefix="ncds-eval-")
    for shape in a.shapes.split(","):
        for kind in a.kinds.split(","):
            model = os.path.join(work, f"{shape}-{kind}.ncds")
            t0 = time.time()
            subprocess.run([a.bin, "train", "--lasa", shape, "--kind", kind, "-o", model, "--quiet"] + a.extra.split(), check=True)
            secs = time.time() - t0
            js = os.path.join(work, f"{shape}-{kind}.json")
            subprocess.run([a.bin, "eval", model, "--lasa", shape, "--json", js], check=True, stdout=subprocess.DEVNULL)
            r = json.load(open(js))
            r["shape"], r["train_s"] = shape, secs
            rows.append(r)
            print(f"{shape:8s} {kind:8s} dtwd/pt {r['dtwd_point_mean']:.3f} mm  end {r['final_dist_mean']:.3f} mm  "
                  f"3T {r['dist_after_3t_max']:.4f} mm  train {secs:.1f} s", file=sys.stderr, flush=True)
    lines = [
        BEGIN,
        f"Produced by `python3 scripts/eval_table.py` (train flags: defaults{(' + ' + a.extra) if a.extra else ''}). "
        "DTWD is the paper's sum over both trajectories (1000 points each: the demo's own samples and an Euler rollout "
        "with the demo's sampling step from its start) and its per-point mean. *end*: distance to the target when the demo "
        "ends; *3T*: largest distance to the target after three times the longest demo duration (20 ms Euler steps) from "
        "the 7 demo starts, 20 random starts in the 50 % margin box and its 4 corners. *λmax*: largest eigenvalue of the "
        "symmetric part of the true Jacobian of the deployed f32 field over a 50×50 grid of the margin box, and the "
        "fraction of grid points where it is ≥ 0. *train*: wall time of `ncds-train train` on the machine that ran the script.",
        "",
        "| shape | kind | DTWD sum (mm) | DTWD per point (mm) | end (mm) | 3T (mm) | ‖f(x*)‖ (mm/s) | λmax box (1/s) | ≥ 0 (%) | train (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c = r["contraction_box"]
        lines.append(
            f"| {r['shape']} | {r['kind']} | {r['dtwd_mean']:.0f} ± {r['dtwd_std']:.0f} | {r['dtwd_point_mean']:.2f} ± {r['dtwd_point_std']:.2f} "
            f"| {r['final_dist_mean']:.3f} | {r['dist_after_3t_max']:.4f} | {r['f_at_target']:.2e} | {c['max_eig']:+.2f} | {100*c['frac_nonneg']:.1f} | {r['train_s']:.1f} |")
    for kind in a.kinds.split(","):
        rs = [r for r in rows if r["kind"] == kind]
        if rs:
            m = sum(r["dtwd_point_mean"] for r in rs) / len(rs)
            worst = max(r["dist_after_3t_max"] for r in rs)
            lines.append(f"| **mean** | {kind} | | {m:.2f} | | max {worst:.4f} | | | | |")
    lines.append(END)
    table = "\n".join(lines)
    replace_block(a.out, BEGIN, END, table, new_page_head="# Results\n\n")

if __name__ == "__main__":
    main()
