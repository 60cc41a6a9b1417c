#!/usr/bin/env python3
"""The end-effector path on the table of 7-DoF Panda joint trajectories:
forward kinematics (the Robotics Toolbox's DH Panda, as
scripts/make_panda_demos.py uses) of the demonstrations and of rollouts
(`ncds-train rollout`, or the CAN closed loop's CSV, `start,t,x1..x7`),
drawn in the table plane (x, y in m) with the height's deviation from the
plane reported. Writes a PNG; prints the largest height deviation and the
end points' distance to the target on the table.

usage: scripts/plot_panda_ee.py --demos DEMOS.csv --rollouts ROLLOUT.csv [--label TEXT] -o PNG"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import roboticstoolbox as rtb  # noqa: E402


def read(path: str, key: str) -> dict[str, np.ndarray]:
    """Joint trajectories of a CSV, grouped by the `key` column."""
    groups: dict[str, list[list[float]]] = defaultdict(list)
    with open(path) as f:
        for r in csv.DictReader(f):
            groups[r[key]].append([float(r[f"x{k + 1}"]) for k in range(7)])
    return {k: np.array(v) for k, v in groups.items()}


def ee_path(robot, q: np.ndarray) -> np.ndarray:
    return np.array([robot.fkine(qk).t for qk in q])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demos", required=True)
    ap.add_argument("--rollouts", required=True)
    ap.add_argument("--label", default="rollouts")
    ap.add_argument("-o", dest="out", required=True)
    a = ap.parse_args()
    robot = rtb.models.DH.Panda()
    demos = {k: ee_path(robot, q) for k, q in read(a.demos, "demo").items()}
    rolls = {k: ee_path(robot, q[:: max(1, len(q) // 400)]) for k, q in read(a.rollouts, "start").items()}
    target = next(iter(demos.values()))[-1]
    height = max(float(np.abs(p[:, 2] - target[2]).max()) for p in list(demos.values()) + list(rolls.values()))
    end = max(float(np.linalg.norm(p[-1, :2] - target[:2])) for p in rolls.values())
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for i, p in enumerate(demos.values()):
        ax.plot(p[:, 0], p[:, 1], color="0.6", lw=3, label="demonstrations" if i == 0 else None)
    for i, p in enumerate(rolls.values()):
        ax.plot(p[:, 0], p[:, 1], color="tab:red", lw=1.2, label=a.label if i == 0 else None)
        ax.plot(p[0, 0], p[0, 1], "o", color="tab:red", ms=4)
    ax.plot(target[0], target[1], "k*", ms=12, label="target")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"end effector on the table (height within {1000 * height:.1f} mm of the plane)")
    fig.tight_layout()
    fig.savefig(a.out)
    print(f"largest height deviation {1000 * height:.2f} mm; rollout ends within {1000 * end:.3f} mm of the target on the table")
    return 0


if __name__ == "__main__":
    sys.exit(main())
