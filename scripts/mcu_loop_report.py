#!/usr/bin/env python3
"""The fixed-rate 1 kHz loop on the emulated Cortex-M4F: for models of
scripts/mcu_report.py's table (trained into out/mcu/ as that script does),
a host streaming one state per millisecond (2 rollouts of 150 states from
demo starts, classic CAN) played to `tests/mcu/run --realtime`, which runs
firmware-sim's loop (`runner::run`) on SysTick time, at 8 and at 16 ns of
virtual time per instruction (`-icount shift=3` and `4`: a 168 MHz core at
1.34 and at 2.69 cycles per instruction, around mcu_report.py's assumed
1.5). Prints Markdown, the rows in the order named: per model and speed,
the states answered / dropped, the loop's deadline misses, the longest
compute time, the longest time from a state's arrival to its answer and
the share of the time until the trace's last frame that the core spent
asleep in `wfi`.
usage: scripts/mcu_loop_report.py [--only NAME...]"""

import argparse
import csv
import re
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "mcu"))
import candump  # noqa: E402
import mcu_report  # noqa: E402

REPO = mcu_report.REPO
OUT = mcu_report.OUT
BIN = REPO / "target" / "release"
BASE = "0x120"
SHIFTS = (3, 4)
# The preset's rows (the 2-D default, the 7-DoF latent preset, the pose
# preset) and two models above the 1 kHz budget.
DEFAULT_ROWS = [
    "Sshape-H32-Q4-m4f-1khz",
    "panda-v-H32-Q4-latent2-m4f-1khz",
    "pose-H32-Q4-m4f-1khz",
    "Sshape-H64-Q8-affine",
    "panda-v-H64-Q8-latent2",
]


def starts(shape, name):
    """The rollout's start flags: the LASA shape, or the first sample of
    each of the first two demos of the CSV set."""
    if not shape.startswith("csv:"):
        return ["--lasa", shape]
    rows = {}
    with open(OUT / f"{shape[4:]}.csv") as f:
        for r in csv.DictReader(f):
            rows.setdefault(r["demo"], r)
    cols = [c for c in next(iter(rows.values())) if c not in ("demo", "t")]
    path = OUT / f"{name}-loop-starts.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in list(rows.values())[:2]:
            w.writerow([r[c] for c in cols])
    return ["--starts", path]


def trace_for(shape, name, model):
    dbc = OUT / f"{name}-loop.dbc"
    subprocess.run([BIN / "firmware-sim", "dbc", "--image", model, "--base-id", BASE, "-o", dbc], check=True)
    ref = OUT / f"{name}-loop-rollout.csv"
    subprocess.run([BIN / "ncds-train", "rollout", model, *starts(shape, name), "--steps", "150", "-o", ref],
                   check=True, stdout=subprocess.DEVNULL)
    trace = OUT / f"{name}-loop.log"
    subprocess.run([sys.executable, REPO / "tests/mcu/make_trace.py", "--dbc", dbc, "--reference", ref,
                    "--starts", "2", "--steps", "150", "-o", trace], check=True)
    return trace


def frames(log, ident):
    """(µs, data) of the frames with id `ident` (hex text) in a candump log."""
    return [(ts, data) for ts, fid, data, _ in candump.read(log) if fid == ident]


def worst_latency_us(trace, log):
    """The longest time from the last frame of a state to the first frame
    of its answer (matched by `seq`, the latest state before the answer)."""
    states = frames(trace, "121")
    worst = 0
    for t, data in frames(log, "122"):
        if data[1] != 0:
            continue
        arrived = max((ts for ts, d in states if d[0] == data[0] and ts <= t), default=None)
        if arrived is not None and t - arrived < 50_000:  # not a stale hold's zero answer
            worst = max(worst, t - arrived)
    return worst


def loop_run(model, trace, name, shift):
    out = OUT / f"{name}-loop-shift{shift}.log"
    r = subprocess.run([REPO / "tests/mcu/run", model, trace, "-o", out, "--base-id", BASE, "--realtime",
                        "--icount-shift", str(shift)], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"mcu_loop_report: {name}: the firmware failed (exit {r.returncode}):\n{r.stdout}{r.stderr}")
    line = next(l for l in r.stdout.splitlines() if "fixed-rate loop" in l)
    num = lambda pat: int(re.search(pat, line).group(1))  # noqa: E731
    return {
        "answered": num(r"answered (\d+) states"),
        "dropped": num(r"overload_dropped=(\d+)"),
        "misses": num(r"deadline_misses=(\d+)"),
        "compute_max_us": num(r"compute max (\d+) us"),
        "asleep_pct": round(100 * num(r"asleep (\d+) us") / num(r"asleep \d+ us of the (\d+) us")),
        "latency_us": worst_latency_us(trace, out),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="these rows of mcu_report.py's table")
    args = ap.parse_args()
    rows = mcu_report.rows_named(ap, args.only or DEFAULT_ROWS)
    OUT.mkdir(parents=True, exist_ok=True)
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "ncds-train", "-p", "firmware-sim"], check=True, cwd=REPO)
    print("| model | D | control step (instructions) | 8 ns per instruction | 16 ns per instruction |")
    print("|---|---|---|---|---|")
    for name, config in rows.items():
        shape = config[0]
        _, _, fp = mcu_report.ensure(*config)
        model = OUT / f"{name}.ncds"
        trace = trace_for(shape, name, model)
        cells = []
        for shift in SHIFTS:
            m = loop_run(model, trace, name, shift)
            cells.append(f"{m['answered']} / {m['dropped']}, {m['misses']} misses, {m['compute_max_us']} µs, {m['latency_us']} µs, {m['asleep_pct']} % asleep")
        print(f"| {name} | {fp['dim']} | {fp['step_instructions']:,} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
