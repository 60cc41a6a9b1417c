"""Closed loop over vcan, lock-step: Python plays the robot from every demo
start of the trained model; the trajectory must equal `ncds-train rollout`
and every velocity must equal `ncds-train query` bit for bit."""

from __future__ import annotations

import math

from ncds_can import Client, closed_loop, query, write_trajectories


def test_closed_loop_matches_rollout_and_query_bit_for_bit(model, dbc, reference, bus, firmware, out_dir):
    trajs, dt = reference
    client = Client(bus, str(dbc))
    got_trajs, pairs = [], []
    with firmware(model, client, timeout_ms=1000):
        seq = 0
        for start in sorted(trajs):
            ref = trajs[start]
            traj, p = closed_loop(client, ref[0], dt, len(ref) - 1, seq0=seq)
            seq = (seq + len(ref) - 1) % 256
            got_trajs.append(traj)
            pairs.extend(p)
        status = client.status()
    write_trajectories(out_dir / "can-trajectories.csv", dict(enumerate(got_trajs)), dt)
    assert status.state == "running"
    misses = status.counters.pop("deadline_misses")
    print(f"deadline misses {misses} (emulated CPU), compute max {status.compute_us_max} us")
    assert all(v == 0 for v in status.counters.values()), status.counters
    for start, traj in zip(sorted(trajs), got_trajs):
        ref = trajs[start]
        assert len(traj) == len(ref)
        for k, (a, b) in enumerate(zip(traj, ref)):
            assert a == b, f"start {start} step {k}: CAN {a} vs rollout {b}"
        end = math.dist(traj[-1], [0.0] * len(traj[-1]))
        assert end <= 0.5, f"start {start} ends {end:.3f} mm from the target"
    expected = query(model, [x for x, _ in pairs], out_dir, "closed-loop")
    assert len(expected) == len(pairs)
    mismatches = [(x, v, q) for (x, v), q in zip(pairs, expected) if v != q]
    assert not mismatches, f"{len(mismatches)} velocities differ from query, first {mismatches[0]}"


def test_push_mid_run_still_reaches_target(model, dbc, reference, bus, firmware):
    trajs, dt = reference
    client = Client(bus, str(dbc))
    ref = trajs[0]
    steps = len(ref) - 1
    with firmware(model, client, timeout_ms=1000):
        # A 30 mm shove towards the middle of the state box (so it stays in bounds).
        center = [(lo + hi) / 2 for lo, hi in client.bounds]

        def shove(x):
            d = math.dist(x, center)
            return [a + 30.0 * (c - a) / d for a, c in zip(x, center)]

        traj, _ = closed_loop(client, ref[0], dt, steps, push=(steps // 4, shove))
    k = steps // 4
    assert math.dist(traj[k + 1], ref[k + 1]) > 20.0
    end = math.dist(traj[-1], [0.0] * client.dim)
    assert end <= 0.5, f"after the push the robot ends {end:.3f} mm from the target"


def test_closed_loop_over_can_fd(model, dbc_fd, reference, bus, firmware):
    trajs, dt = reference
    client = Client(bus, str(dbc_fd))
    assert client.state_msg.msg.is_fd and len(client.state_msg.parts) == 1
    ref = trajs[1]
    with firmware(model, client, fd=True, timeout_ms=1000):
        traj, _ = closed_loop(client, ref[0], dt, len(ref) - 1)
    assert traj == ref
