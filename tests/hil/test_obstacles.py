"""Obstacles set over CAN, closed loop over vcan, lock-step:

- a moving circle crossing the path: the host moves it every step
  (OBSTACLE_MOVE with centre and velocity); no state is ever inside it,
  the target is reached, and the trajectory equals `ncds-train rollout
  --obstacles` bit for bit;
- obstacles added and removed mid-run: while one is there, every velocity
  equals `ncds-train query --obstacles`, after its removal plain `query`;
  STATUS lists the table; a ninth obstacle is refused (`full`)."""

from __future__ import annotations

import csv
import math
import struct
import subprocess

from ncds_can import REMOVE_ALL, Client, closed_loop, query, read_rollout

RADIUS, MARGIN = 3.0, 1.0
SPEED = 10.0  # mm/s, along x1


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def write_obstacles(path, centre, velocity=(0.0, 0.0)):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x1", "x2", "r1", "r2", "margin", "v1", "v2"])
        w.writerow([repr(centre[0]), repr(centre[1]), RADIUS, RADIUS, MARGIN, velocity[0], velocity[1]])


def outside(x, centre) -> float:
    """Distance from the margin's circle (negative inside)."""
    return math.dist(x, centre) - (RADIUS + MARGIN)


def test_a_moving_obstacle_crossing_the_path_is_never_entered(model, dbc_fd, reference, bus, firmware, out_dir):
    trajs, dt = reference
    ref = trajs[0]
    steps = len(ref) - 1
    meet = 60  # the nominal path is at `ref[meet]` when the obstacle gets there
    velocity = (f32(SPEED), 0.0)
    start = [f32(ref[meet][0] - SPEED * meet * dt), f32(ref[meet][1])]
    step = f32(velocity[0] * f32(dt))
    centres = [start]
    for _ in range(steps):
        c = centres[-1]
        centres.append([f32(c[0] + step), c[1]])
    client = Client(bus, str(dbc_fd))
    with firmware(model, client, fd=True, timeout_ms=1000):
        client.set_obstacle(0, start, [RADIUS, RADIUS], MARGIN, velocity)

        def move(k, _x):
            client.move_obstacle(0, centres[k], velocity)

        traj, _ = closed_loop(client, ref[0], dt, steps, before_step=move)
        status = client.status()
    assert status.obstacle_ids == [0] and status.obstacle_result == "ok", status
    status.counters.pop("deadline_misses")
    assert all(v == 0 for v in status.counters.values()), status.counters
    clearance = [outside(x, c) for x, c in zip(traj, centres)]
    assert min(clearance) >= 0.0, f"step {clearance.index(min(clearance))} inside the obstacle: {min(clearance):.4f} mm"
    assert min(clearance) < RADIUS + MARGIN, f"the obstacle never came near: {min(clearance):.2f} mm"
    end = math.dist(traj[-1], [0.0, 0.0])
    assert end <= 0.5, f"ends {end:.3f} mm from the target"
    # The same run from the tools: rollout moves the obstacle by v·dt a step.
    obstacles = out_dir / "moving-obstacle.csv"
    write_obstacles(obstacles, start, velocity)
    starts = out_dir / "moving-start.csv"
    starts.write_text("x1,x2\n" + ",".join(repr(c) for c in ref[0]) + "\n")
    rolled = out_dir / "moving-rollout.csv"
    subprocess.run(
        ["ncds-train", "rollout", str(model), "--starts", str(starts), "--dt", repr(dt), "--steps", str(steps),
         "--obstacles", str(obstacles), "-o", str(rolled)],
        check=True,
    )
    want, _ = read_rollout(rolled)
    assert traj == want[0], "the CAN closed loop differs from ncds-train rollout --obstacles"
    print(f"moving obstacle ({SPEED} mm/s, r {RADIUS} + {MARGIN} mm): closest {min(clearance):.3f} mm outside, "
          f"ends {end:.4f} mm from the target")


def test_obstacles_added_and_removed_mid_run(model, dbc, reference, bus, firmware, out_dir):
    trajs, dt = reference
    ref = trajs[1]
    steps, add_at, remove_at = 300, 30, 150
    centre = [f32(c) for c in ref[80]]
    client = Client(bus, str(dbc))
    seen = {}
    with firmware(model, client, timeout_ms=1000):

        def change(k, _x):
            if k == add_at:
                client.set_obstacle(2, centre, [RADIUS, RADIUS], MARGIN)
                seen["added"] = client.wait_status(lambda s: s.obstacle_ids == [2])
            if k == remove_at:
                client.remove_obstacle(2)
                seen["removed"] = client.wait_status(lambda s: s.obstacle_ids == [])

        traj, pairs = closed_loop(client, ref[0], dt, steps, before_step=change)
        # A full table: ids 0..7 fit, the ninth id is refused.
        for oid in range(9):
            client.set_obstacle(oid, [0.9 * client.bounds[0][1], 0.9 * client.bounds[1][1]], [1.0, 1.0], 0.0)
        full = client.wait_status(lambda s: s.obstacle_result_id == 8)
        client.remove_obstacle(REMOVE_ALL)
        empty = client.wait_status(lambda s: s.obstacle_result_id == REMOVE_ALL)
    assert seen["added"].obstacle_ids == [2] and seen["added"].obstacle_result == "ok", seen["added"]
    assert seen["removed"].obstacle_ids == [] and seen["removed"].obstacle_result_id == 2, seen["removed"]
    assert (full.obstacle_result, full.obstacle_result_id, full.obstacle_ids) == ("full", 8, list(range(8))), full
    assert full.counters["obstacle_refused"] == 1
    assert empty.obstacle_ids == [] and empty.obstacle_result_id == REMOVE_ALL
    present = pairs[add_at:remove_at]
    assert min(outside(x, centre) for x, _ in present) >= 0.0
    assert min(outside(x, centre) for x, _ in present) < RADIUS, "the path never met the obstacle"
    obstacles = out_dir / "mid-run-obstacle.csv"
    write_obstacles(obstacles, centre)
    modulated = out_dir / "mid-run-query.csv"
    states = out_dir / "mid-run-states.csv"
    with open(states, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x1", "x2"])
        w.writerows([[repr(c) for c in x] for x, _ in present])
    subprocess.run(["ncds-train", "query", str(model), str(states), "--obstacles", str(obstacles), "-o", str(modulated)],
                   check=True)
    with open(modulated) as f:
        want = [[float(v) for v in row.values()] for row in csv.DictReader(f)]
    assert [v for _, v in present] == want, "velocities with the obstacle differ from query --obstacles"
    after = pairs[remove_at:]
    assert [v for _, v in after] == query(model, [x for x, _ in after], out_dir, "after-removal")
    before = pairs[:add_at]
    assert [v for _, v in before] == query(model, [x for x, _ in before], out_dir, "before-adding")
    assert any(a != b for a, b in zip([v for _, v in present], query(model, [x for x, _ in present], out_dir, "nominal"))), \
        "the obstacle changed no velocity"
