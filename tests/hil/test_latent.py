"""A latent 7-DoF model (Panda joint space, d = 2; tests/fixture-models)
runs the closed loop over vcan, classic CAN and FD, bit for bit equal to
`ncds-train rollout`, ends on the target, keeps the Panda's joint and
joint-speed limits, and after a push off the learned manifold returns to
it (distance to the decoded point `μ(z)`, from `ncds-train query --latent`).
The CAN-driven trajectories land in target/hil/latent7-*-can.csv
(`scripts/plot_panda_ee.py` draws their end-effector path)."""

from __future__ import annotations

import csv
import math
import os
import subprocess

import pytest

from conftest import write_dbc
from ncds_can import Client, closed_loop, read_rollout, write_trajectories

# The Panda's published limits (rad, rad/s), as scripts/make_panda_demos.py has them.
Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
QD_MAX = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
DT, STEPS = 0.02, 600  # 12 s: twice the demos' 4–6 s
#: The push, 1.5 s into the run, and the time it has to return (3 s).
PUSH_STEP, PUSH = round(1.5 / DT), [0.15, 0.0, -0.1, 0.0, 0.1, 0.0, 0.0]
RETURN_STEPS = round(3.0 / DT)


def run(*args):
    subprocess.run([str(a) for a in args], check=True)


def manifold_dist(model, states, path):
    """`manifold_dist` of `ncds-train query --latent` at each state."""
    pts = path.with_suffix(".points.csv")
    with open(pts, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([f"x{k + 1}" for k in range(7)])
        w.writerows([[repr(c) for c in x] for x in states])
    run("ncds-train", "query", model, pts, "--latent", "-o", path)
    with open(path) as f:
        return [float(r["manifold_dist"]) for r in csv.DictReader(f)]


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_latent_7dof_closed_loop_matches_rollout_keeps_limits_and_returns_after_a_push(
        model_latent7, bus, firmware, out_dir, fd):
    name = "latent7-" + ("fd" if fd else "classic")
    starts = os.environ["NCDS_HIL_STARTS_PANDA"]
    with open(os.environ["NCDS_HIL_PANDA_DEMOS"]) as f:
        rows = list(csv.reader(f))
    target = [float(v) for v in rows[-1][2:]]  # every demo ends on q*
    ref_path = out_dir / f"{name}-rollout.csv"
    run("ncds-train", "rollout", model_latent7, "--starts", starts, "--dt", DT, "--steps", STEPS, "-o", ref_path)
    trajs, _ = read_rollout(ref_path)
    dbc = out_dir / f"{name}.dbc"
    write_dbc(model_latent7, dbc, fd)
    client = Client(bus, str(dbc))
    with firmware(model_latent7, client, fd=fd, timeout_ms=1000) as fw:
        start = sorted(trajs)[0]
        ref = trajs[start]
        traj, _ = closed_loop(client, ref[0], DT, len(ref) - 1)
        assert traj == ref, "the CAN loop differs from ncds-train rollout"
        # The push: the loop continues from the pushed state as a rollout
        # from that state does.
        pushed, _ = closed_loop(client, ref[0], DT, len(ref) - 1, seq0=len(ref) - 1,
                                push=(PUSH_STEP, lambda x: [a + b for a, b in zip(x, PUSH)]))
        status = client.status()
        assert "dim 7" in fw.stderr()
    # The CAN-driven joint trajectories, for scripts/plot_panda_ee.py.
    write_trajectories(out_dir / f"{name}-can.csv", {0: traj, 1: pushed}, DT)
    assert pushed[:PUSH_STEP + 1] == ref[:PUSH_STEP + 1]
    x_push = [a + b for a, b in zip(ref[PUSH_STEP], PUSH)]
    after = out_dir / f"{name}-after-push.csv"
    after.with_suffix(".starts.csv").write_text(
        ",".join(f"x{k + 1}" for k in range(7)) + "\n" + ",".join(repr(c) for c in x_push) + "\n")
    run("ncds-train", "rollout", model_latent7, "--starts", after.with_suffix(".starts.csv"), "--dt", DT,
        "--steps", STEPS - PUSH_STEP, "-o", after)
    ref_after = read_rollout(after)[0][0]
    assert pushed[PUSH_STEP + 1:] == ref_after[1:], "after the push the CAN loop differs from the rollout"
    for tr in (traj, pushed):
        end = math.dist(tr[-1], target)
        assert end <= 1e-3, f"ends {end:.2e} rad from the target"
        for k, x in enumerate(tr):
            assert all(lo <= q <= hi for q, lo, hi in zip(x, Q_MIN, Q_MAX)), f"step {k}: {x} outside the joint limits"
        for k, (a, b) in enumerate(zip(tr, tr[1:])):
            if k + 1 == PUSH_STEP + 1 and tr is pushed:
                continue  # the push itself is not a commanded motion
            speed = [abs(q1 - q0) / DT for q0, q1 in zip(a, b)]
            assert all(s <= m for s, m in zip(speed, QD_MAX)), f"step {k}: joint speeds {speed}"
    # Back to the manifold: the distance to the decoded point falls from
    # the push to a tenth of it within 3 s (k = 2 1/s: e^-6 in ‖n − n*‖).
    dist = manifold_dist(model_latent7, pushed[PUSH_STEP + 1:], out_dir / f"{name}-manifold.csv")
    on = manifold_dist(model_latent7, ref[PUSH_STEP:PUSH_STEP + 1], out_dir / f"{name}-manifold-ref.csv")[0]
    assert dist[0] > 0.02 and dist[0] > 5 * on, f"the push moved the state off the manifold: {dist[0]} vs {on}"
    back = dist[RETURN_STEPS]
    assert back <= 0.1 * dist[0], f"3 s after the push: {back:.4f} of {dist[0]:.4f}"
    assert status.state == "running"
    status.counters.pop("deadline_misses")
    assert all(v == 0 for v in status.counters.values()), status.counters


def test_latent_44d_over_fd_matches_rollout_and_reaches_target(model_latent44, bus, firmware, out_dir):
    """A 44-D latent model (the lift of Sshape, d = 2) over CAN FD: 3 frames
    per state and per velocity (15 coordinates each), the same firmware
    build, bit for bit equal to `ncds-train rollout`, ending on the target
    (the origin)."""
    starts = os.environ["NCDS_HIL_STARTS_44D"]
    ref_path = out_dir / "latent44-rollout.csv"
    dt, steps = 0.02, 600  # 12 s: two demo durations and more
    run("ncds-train", "rollout", model_latent44, "--starts", starts, "--dt", dt, "--steps", steps, "-o", ref_path)
    trajs, _ = read_rollout(ref_path)
    dbc = out_dir / "latent44-fd.dbc"
    write_dbc(model_latent44, dbc, fd=True)
    client = Client(bus, str(dbc))
    assert client.obstacle_set is None, "obstacles above 20-D have no messages in the DBC"
    with firmware(model_latent44, client, fd=True, timeout_ms=1000) as fw:
        ref = trajs[sorted(trajs)[0]]
        traj, _ = closed_loop(client, ref[0], dt, len(ref) - 1)
        status = client.status()
        assert "dim 44" in fw.stderr()
    assert len(traj[0]) == 44
    assert traj == ref, "the CAN FD loop differs from ncds-train rollout"
    end = math.dist(traj[-1], [0.0] * 44)
    assert end <= 0.01, f"ends {end:.2e} from the target"
    status.counters.pop("deadline_misses")
    assert all(v == 0 for v in status.counters.values()), status.counters
