"""One firmware-sim build serves a blob of any dimension: a 5-D model (no
LASA set has five coordinates; tests/make_demos.py makes its demos) runs the
closed loop over vcan, classic CAN and FD, bit for bit equal to
`ncds-train rollout`, and ends on the target."""

from __future__ import annotations

import math
import os
import subprocess

import pytest

from conftest import write_dbc
from ncds_can import Client, closed_loop, read_rollout


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_5d_closed_loop_matches_rollout_and_reaches_target(model_5d, bus, firmware, out_dir, fd):
    starts = os.environ["NCDS_HIL_STARTS_5D"]
    ref_path = out_dir / "rollout-5d.csv"
    dt, steps = 0.02, 600  # 12 s: three demo durations
    subprocess.run(
        ["ncds-train", "rollout", str(model_5d), "--starts", starts, "--dt", str(dt),
         "--steps", str(steps), "-o", str(ref_path)],
        check=True,
    )
    trajs, _ = read_rollout(ref_path)
    dbc = out_dir / f"ncds-5d-{'fd' if fd else 'classic'}.dbc"
    write_dbc(model_5d, dbc, fd)
    client = Client(bus, str(dbc))
    with firmware(model_5d, client, fd=fd, timeout_ms=1000) as fw:
        seq = 0
        for start in sorted(trajs)[:2]:
            ref = trajs[start]
            traj, _ = closed_loop(client, ref[0], dt, len(ref) - 1, seq0=seq)
            seq = (seq + len(ref) - 1) % 256
            assert len(traj) == len(ref) and len(traj[0]) == 5
            for k, (a, b) in enumerate(zip(traj, ref)):
                assert a == b, f"start {start} step {k}: CAN {a} vs rollout {b}"
            end = math.dist(traj[-1], [0.0] * 5)
            assert end <= 0.5, f"start {start} ends {end:.3f} from the target"
        status = client.status()
        assert "dim 5" in fw.stderr()
    assert status.state == "running"
    status.counters.pop("deadline_misses")
    assert all(v == 0 for v in status.counters.values()), status.counters
