"""Spline couplings are a header field, not a build: the firmware-sim that
runs the affine fixtures runs a spline-coupling model's closed loop over
vcan bit for bit equal to `ncds-train rollout` and `ncds-train query`, and
it ends on the target."""

from __future__ import annotations

import math
import subprocess

from conftest import write_dbc
from ncds_can import Client, closed_loop, query, read_rollout


def test_spline_closed_loop_matches_rollout_and_query(model_spline, shape, bus, firmware, out_dir):
    ref_path = out_dir / "rollout-spline.csv"
    dt = 0.02
    subprocess.run(
        ["ncds-train", "rollout", str(model_spline), "--lasa", shape, "--dt", str(dt), "-o", str(ref_path)],
        check=True,
    )
    trajs, _ = read_rollout(ref_path)
    dbc = out_dir / "ncds-spline.dbc"
    write_dbc(model_spline, dbc, fd=False)
    client = Client(bus, str(dbc))
    pairs = []
    with firmware(model_spline, client, timeout_ms=1000):
        seq = 0
        for start in sorted(trajs)[:2]:
            ref = trajs[start]
            traj, p = closed_loop(client, ref[0], dt, len(ref) - 1, seq0=seq)
            seq = (seq + len(ref) - 1) % 256
            pairs.extend(p)
            assert len(traj) == len(ref)
            for k, (a, b) in enumerate(zip(traj, ref)):
                assert a == b, f"start {start} step {k}: CAN {a} vs rollout {b}"
            end = math.dist(traj[-1], [0.0, 0.0])
            assert end <= 0.5, f"start {start} ends {end:.3f} mm from the target"
        status = client.status()
    assert status.state == "running"
    status.counters.pop("deadline_misses")
    assert all(v == 0 for v in status.counters.values()), status.counters
    expected = query(model_spline, [x for x, _ in pairs], out_dir, "spline")
    mismatches = [(x, v, q) for (x, v), q in zip(pairs, expected) if v != q]
    assert len(expected) == len(pairs) and not mismatches, mismatches[:1]
