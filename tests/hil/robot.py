#!/usr/bin/env python3
"""The robot side of the main job, run inside the vcan VM: boots
`firmware-sim` on vcan0 with MODEL, plays the robot in lock-step from every
start of a `ncds-train rollout` CSV (same dt and steps), writes the
CAN-driven trajectories as CSV (`start,t,x1..xD`), compares them with the
rollout and stops the controller with COMMAND stop.

usage: robot.py --image MODEL --reference ROLLOUT_CSV -o OUT_CSV [--fd] [--base-id ID]"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from ncds_can import Client, closed_loop, open_bus, read_rollout, write_trajectories  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--image", required=True)
    ap.add_argument("--reference", required=True)
    ap.add_argument("-o", dest="out", required=True)
    ap.add_argument("--fd", action="store_true")
    ap.add_argument("--base-id", default="0x100")
    a = ap.parse_args()
    base = int(a.base_id, 0)
    out = Path(a.out)
    dbc = out.with_suffix(".dbc")
    fd = ["--fd"] if a.fd else []
    subprocess.run(["firmware-sim", "dbc", "--image", a.image, "--base-id", a.base_id, *fd, "-o", str(dbc)], check=True)
    trajs, dt = read_rollout(a.reference)
    bus = open_bus(base)
    client = Client(bus, str(dbc))
    fw = subprocess.Popen(
        ["firmware-sim", "--can", "vcan0", "--image", a.image, "--base-id", a.base_id, "--timeout-ms", "2000", *fd]
    )
    try:
        client.status(timeout=30, bursts=1)
        got, worst_dev, worst_end, seq = {}, 0.0, 0.0, 0
        target = [0.0] * client.dim  # every LASA demo ends at the origin
        for s in sorted(trajs):
            ref = trajs[s]
            traj, _ = closed_loop(client, ref[0], dt, len(ref) - 1, seq0=seq)
            seq = (seq + len(ref) - 1) % 256
            worst_dev = max(worst_dev, max(math.dist(p, q) for p, q in zip(traj, ref)))
            end = math.dist(traj[-1], target)
            worst_end = max(worst_end, end)
            got[s] = traj
            print(f"start {s}: {len(traj) - 1} CAN round trips, ends {end:.4f} mm from the target")
        st = client.status()
        client.command("stop")
        fw.wait(timeout=20)
    finally:
        if fw.poll() is None:
            fw.terminate()
            fw.wait()
        bus.shutdown()
    write_trajectories(out, got, dt)
    print(f"CAN closed loop vs ncds-train rollout: max deviation {worst_dev:.3g} mm; worst end {worst_end:.4f} mm from the target")
    print(f"controller status: {st.state}, counters {st.counters}, compute max {st.compute_us_max} us (emulated CPU)")
    return 0 if worst_dev == 0.0 and worst_end <= 0.5 else 1


if __name__ == "__main__":
    sys.exit(main())
