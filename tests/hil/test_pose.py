"""A pose model (R³ × SO(3); tests/fixture-models) runs the closed loop
over vcan: the robot sends its pose (position and unit quaternion),
integrates the twist it gets back on SO(3), `q ← q ⊗ Exp(ω Δt)`, and ends
within 0.5 mm and 0.5° of the target pose, also after a push in
orientation mid-run. Every twist is `ncds-train query`'s on the same f32
pose, bit for bit, and the loop follows `ncds-train rollout` (which
integrates the same way in f64)."""

from __future__ import annotations

import csv
import math
import os
import struct
import subprocess

from conftest import write_dbc
from ncds_can import Client, read_rollout

DT, STEPS = 0.02, 500  # 10 s
PUSH_STEP, PUSH = 150, (0.0, 0.6, 0.0)  # a 34° turn about the body y axis


def run(*args):
    subprocess.run([str(a) for a in args], check=True)


def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def qexp(r):
    th = math.sqrt(sum(c * c for c in r))
    k = 0.5 if th < 1e-9 else math.sin(th / 2) / th
    return (math.cos(th / 2), k * r[0], k * r[1], k * r[2])


def canonical(q):
    n = math.sqrt(sum(c * c for c in q))
    s = 1.0 if q[0] >= 0 else -1.0
    return tuple(s * c / n for c in q)


def angle(a, b):
    """Geodesic angle between two unit quaternions (degrees)."""
    d = min(1.0, abs(sum(x * y for x, y in zip(a, b))))
    return math.degrees(2 * math.acos(d))


def f32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


def pose_loop(client, start, seq0=0, push=None):
    """The robot: send the pose, integrate the twist (position by Euler,
    orientation on SO(3)); returns the poses and the (sent pose, twist)
    pairs."""
    p, q = list(start[:3]), canonical(start[3:])
    poses, pairs = [list(p) + list(q)], []
    for k in range(STEPS):
        if push is not None and k == push[0]:
            q = canonical(qmul(q, qexp(push[1])))
        x = list(p) + list(q)
        seq = (seq0 + k) % 256
        client.send_state(seq, x)
        tw = client.velocity(seq)
        pairs.append(([f32(c) for c in x], tw))
        p = [a + DT * b for a, b in zip(p, tw[:3])]
        q = canonical(qmul(q, qexp([DT * w for w in tw[3:]])))
        poses.append(list(p) + list(q))
    return poses, pairs


def target_pose(model):
    """The model's target pose, from `ncds-train inspect`."""
    out = subprocess.run(["ncds-train", "inspect", str(model)], capture_output=True, text=True, check=True).stdout
    line = next(l for l in out.splitlines() if l.startswith("target pose"))
    nums = [float(v) for part in line.split("[")[1:] for v in part.split("]")[0].split(",")]
    return nums[:3], tuple(nums[3:])


def test_pose_closed_loop_reaches_the_target_pose_and_recovers_from_a_turn(model_pose, bus, firmware, out_dir):
    starts = os.environ["NCDS_HIL_STARTS_POSE"]
    ref_path = out_dir / "pose-rollout.csv"
    run("ncds-train", "rollout", model_pose, "--starts", starts, "--dt", DT, "--steps", STEPS, "-o", ref_path)
    ref = read_rollout(ref_path)[0][0]
    dbc = out_dir / "pose.dbc"
    write_dbc(model_pose, dbc, fd=False)
    client = Client(bus, str(dbc))
    assert client.dim == 7 and client.vel_msg.names == ["vx", "vy", "vz", "wx", "wy", "wz"]
    with firmware(model_pose, client, timeout_ms=1000) as fw:
        poses, pairs = pose_loop(client, ref[0])
        pushed, pushed_pairs = pose_loop(client, ref[0], seq0=STEPS, push=(PUSH_STEP, PUSH))
        # Quaternions that are not rotations: counted, and answered with a
        # zero twist (the robot holds its pose).
        bad = [(0.0, 0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0, 1.0), (2.0, 0.0, 0.0, 0.0)]
        for k, q in enumerate(bad):
            seq = (2 * STEPS + k) % 256
            client.send_state(seq, list(ref[0][:3]) + list(q))
            assert client.velocity(seq) == [0.0] * 6, f"bad quaternion {q}"
        status = client.status()
        assert "(pose: x, y, z, qw, qx, qy, qz in, twist out)" in fw.stderr()
    # Every twist is the model's at the pose sent, bit for bit.
    pts = out_dir / "pose-sent.csv"
    with open(pts, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x", "y", "z", "qw", "qx", "qy", "qz"])
        w.writerows([[repr(c) for c in x] for x, _ in pairs + pushed_pairs])
    q_out = out_dir / "pose-query.csv"
    run("ncds-train", "query", model_pose, pts, "-o", q_out)
    with open(q_out) as f:
        expected = [[float(r[c]) for c in ("vx", "vy", "vz", "wx", "wy", "wz")] for r in csv.DictReader(f)]
    assert [tw for _, tw in pairs + pushed_pairs] == expected
    # The loop follows the rollout (f64 integration on both sides; the
    # robot's sin/cos are the platform's, the tools' libm's).
    dev = max(abs(a - b) for x, y in zip(poses, ref) for a, b in zip(x, y))
    assert dev < 1e-6, f"CAN loop vs rollout: {dev}"
    p_star, q_star = target_pose(model_pose)
    for name, tr in (("plain", poses), ("pushed", pushed)):
        end = tr[-1]
        dp = math.dist(end[:3], p_star)
        da = angle(end[3:], q_star)
        assert dp <= 0.5 and da <= 0.5, f"{name}: ends {dp:.3f} mm and {da:.3f}° from the target pose"
    # The push turned the tool by 34°, and the loop turned it back.
    assert angle(pushed[PUSH_STEP][3:], pushed[PUSH_STEP + 1][3:]) > 20
    assert status.state == "running"
    status.counters.pop("deadline_misses")
    assert status.counters.pop("out_of_bounds_input") == 2 and status.counters.pop("non_finite_input") == 1
    assert all(v == 0 for v in status.counters.values()), status.counters


def test_pose_closed_loop_goes_round_a_turned_ellipsoid_set_over_can(model_pose, bus, firmware, out_dir):
    """An ellipsoid (semi-axes 6, 3, 2 mm + 1 mm margin, turned 45° about
    z, sent as its quaternion) on the rollout's path: the robot's position
    never enters its margin, every twist equals `ncds-train query
    --obstacles` on the pose sent, and the loop still ends on the target
    pose."""
    starts = os.environ["NCDS_HIL_STARTS_POSE"]
    ref_path = out_dir / "pose-rollout-obstacle.csv"
    run("ncds-train", "rollout", model_pose, "--starts", starts, "--dt", DT, "--steps", STEPS, "-o", ref_path)
    ref = read_rollout(ref_path)[0][0]
    centre = [f32(c) for c in ref[40][:3]]
    axes, margin = (6.0, 3.0, 2.0), 1.0
    quaternion = (math.cos(math.pi / 8), 0.0, 0.0, math.sin(math.pi / 8))
    obstacles = out_dir / "pose-ellipsoid.csv"
    with open(obstacles, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x1", "x2", "x3", "r1", "r2", "r3", "margin", "qw", "qx", "qy", "qz"])
        w.writerow([repr(c) for c in centre] + list(axes) + [margin] + [repr(f32(c)) for c in quaternion])
    dbc = out_dir / "pose-fd.dbc"
    write_dbc(model_pose, dbc, fd=True)
    client = Client(bus, str(dbc))
    assert client.obstacle_set.names[7:11] == ["qw", "qx", "qy", "qz"], client.obstacle_set.names
    with firmware(model_pose, client, fd=True, timeout_ms=1000):
        client.set_obstacle(0, centre, axes, margin, quaternion=[f32(c) for c in quaternion])
        client.wait_status(lambda s: s.obstacle_ids == [0])
        poses, pairs = pose_loop(client, ref[0])
        status = client.status()
    assert status.counters["obstacle_refused"] == 0
    # Outside the margin: the ellipsoid norm of the position in the
    # obstacle's frame (R = rotation by 45° about z), with margin, ≥ 1.
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)

    def norm(p):
        d = [p[k] - centre[k] for k in range(3)]
        local = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
        return math.sqrt(sum((u / (a + margin)) ** 2 for u, a in zip(local, axes)))

    closest = min(norm(p[:3]) for p in poses)
    assert closest >= 1.0, f"the position entered the margin: norm {closest:.4f}"
    assert closest < 1.6, f"the loop never came near the ellipsoid: norm {closest:.3f}"
    pts = out_dir / "pose-obstacle-sent.csv"
    with open(pts, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x", "y", "z", "qw", "qx", "qy", "qz"])
        w.writerows([[repr(c) for c in x] for x, _ in pairs])
    q_out = out_dir / "pose-obstacle-query.csv"
    run("ncds-train", "query", model_pose, pts, "--obstacles", obstacles, "-o", q_out)
    with open(q_out) as f:
        expected = [[float(r[k]) for k in ("vx", "vy", "vz", "wx", "wy", "wz")] for r in csv.DictReader(f)]
    assert [tw for _, tw in pairs] == expected
    p_star, q_star = target_pose(model_pose)
    end = poses[-1]
    assert math.dist(end[:3], p_star) <= 0.5 and angle(end[3:], q_star) <= 0.5, end
    print(f"pose loop round a turned ellipsoid: closest norm {closest:.3f} (margin surface at 1)")
