"""The data generators of the high-dimensional sets: the Panda joint-space
demos (scripts/make_panda_demos.py) end on one joint target, solve their
IK, stay continuous and inside the joint limits; the 44-D lift
(scripts/make_lift_demos.py) is injective, ends on the target and adds
the noise it says; the noisy spirals (scripts/make_noisy_demos.py) and
the noisy pose demos (scripts/make_pose_demos.py --noise-mm/--noise-deg)
add theirs and end where the noise-free ones do. `ncds-train train --csv` takes them all."""

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = REPO / "target" / "release" / "ncds-train"


def run(*args, check=True):
    return subprocess.run([str(a) for a in args], check=check, capture_output=True, text=True)


def demos(path):
    by = {}
    with open(path) as f:
        r = csv.reader(f)
        header = next(r)
        for row in r:
            by.setdefault(row[0], []).append([float(v) for v in row[1:]])
    return header, by


def test_panda_demos_end_on_one_joint_target_and_pass_their_checks(tmp_path):
    out, report = tmp_path / "v.csv", tmp_path / "v.json"
    run(sys.executable, REPO / "scripts/make_panda_demos.py", "--shape", "V", "--demos", "3",
        "--samples", "80", "--seed", "4", "-o", out, "--report", report, "--ee", tmp_path / "ee.csv")
    header, by = demos(out)
    assert header == ["demo", "t"] + [f"x{i}" for i in range(1, 8)]
    assert len(by) == 3 and all(len(d) == 80 for d in by.values())
    r = json.loads(report.read_text())
    ends = {tuple(d[-1][1:]) for d in by.values()}
    assert len(ends) == 1
    assert max(abs(a - b) for a, b in zip(next(iter(ends)), r["q_target"])) < 1e-8
    assert r["position_m"] < 1e-6 and r["angle_rad"] < 1e-6
    assert r["limit_margin_rad"] > 0 and r["step_rad"] < 0.05 and r["speed_share"] < 1
    # Times increase within every demo.
    for d in by.values():
        assert all(b[0] > a[0] for a, b in zip(d, d[1:]))
    # The same seed gives the same file.
    again = tmp_path / "again.csv"
    run(sys.executable, REPO / "scripts/make_panda_demos.py", "--shape", "V", "--demos", "3",
        "--samples", "80", "--seed", "4", "-o", again)
    assert again.read_bytes() == out.read_bytes()
    run(BIN, "train", "--csv", out, "--epochs", "2", "--fit-retries", "0", "--quiet", "-o", tmp_path / "v.ncds")


def test_panda_shape_must_be_known(tmp_path):
    r = run(sys.executable, REPO / "scripts/make_panda_demos.py", "--shape", "W", "-o",
            tmp_path / "w.csv", check=False)
    assert r.returncode != 0 and "`W`" in r.stderr


def test_lift_is_injective_ends_on_the_target_and_adds_its_noise(tmp_path):
    out, report = tmp_path / "l.csv", tmp_path / "l.json"
    run(sys.executable, REPO / "scripts/make_lift_demos.py", "--lasa", "Line", "--dim", "20",
        "--features", "6", "--noise", "0.01", "-o", out, "--report", report)
    header, by = demos(out)
    assert header == ["demo", "t"] + [f"x{i}" for i in range(1, 21)]
    r = json.loads(report.read_text())
    assert r["inverse_error"] < 1e-12
    assert r["noise_rms"] == pytest.approx(0.01 * r["scale"], rel=0.1)
    assert all(max(abs(v) for v in d[-1][1:]) == 0 for d in by.values())
    # Without noise two runs of different seeds give different maps.
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for seed, f in ((1, a), (2, b)):
        run(sys.executable, REPO / "scripts/make_lift_demos.py", "--lasa", "Line", "--dim", "20",
            "--features", "6", "--noise", "0", "--seed", seed, "-o", f)
    assert a.read_bytes() != b.read_bytes()
    bad = run(sys.executable, REPO / "scripts/make_lift_demos.py", "--lasa", "Line", "--dim", "5",
              "-o", tmp_path / "bad.csv", check=False)
    assert bad.returncode != 0 and "--dim" in bad.stderr
    run(BIN, "train", "--csv", out, "--epochs", "2", "--fit-retries", "0", "--quiet", "-o", tmp_path / "l.ncds")


def _rotate_x_axis(q):
    """The tool's x axis in the world: the first column of R(q)."""
    w, x, y, z = q
    return [1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)]


def test_panda_heading_poses_face_the_motion_and_train_a_pose_model(tmp_path):
    out, poses, report = tmp_path / "h.csv", tmp_path / "pose.csv", tmp_path / "h.json"
    run(sys.executable, REPO / "scripts/make_panda_demos.py", "--shape", "V", "--heading", "--demos", "2",
        "--samples", "200", "--seed", "3", "-o", out, "--pose", poses, "--report", report)
    r = json.loads(report.read_text())
    assert r["position_m"] < 1e-6 and r["angle_rad"] < 1e-6
    assert r["step_rad"] < 0.05 and r["speed_share"] < 1
    header, by = demos(poses)
    assert header == ["demo", "t", "x", "y", "z", "qw", "qx", "qy", "qz"]
    for d in by.values():
        for a, b in zip(d, d[1:]):
            q = a[4:8]
            assert abs(sum(c * c for c in q) - 1) < 1e-6
            # The tool points down, its x axis along the motion (away from
            # the apex, where the heading is averaged through the turn).
            ax = _rotate_x_axis(q)
            step = [b[1] - a[1], b[2] - a[2]]
            n = (step[0] ** 2 + step[1] ** 2) ** 0.5
            assert abs(ax[2]) < 1e-6 and abs(b[3] - 350.0) < 1e-3
            if n > 1e-9:
                assert ax[0] * step[0] / n + ax[1] * step[1] / n > 0.5, (a, b)
    run(BIN, "train", "--csv", poses, "--epochs", "2", "--fit-retries", "0", "--quiet", "-o", tmp_path / "p.ncds")
    info = run(BIN, "inspect", tmp_path / "p.ncds").stdout
    assert "pose            state" in info


def _rms(v):
    return (sum(x * x for x in v) / len(v)) ** 0.5


def test_noisy_demos_add_their_noise_end_on_the_target_and_smooth_back(tmp_path):
    clean, noisy = tmp_path / "clean.csv", tmp_path / "noisy.csv"
    gen = REPO / "scripts/make_noisy_demos.py"
    run(sys.executable, gen, "--sigma", "0", "-o", clean)
    run(sys.executable, gen, "--sigma", "0.2", "--seed", "3", "-o", noisy)
    header, c = demos(clean)
    _, n = demos(noisy)
    assert header == ["demo", "t", "x1", "x2"] and len(c) == len(n) == 5
    residuals = []
    for name, d in c.items():
        assert len(d) == 3001 and d[-1][1:] == [5.0, 5.0] and n[name][-1][1:] == [5.0, 5.0]
        assert all(abs(b[0] - a[0] - 0.001) < 1e-9 for a, b in zip(d, d[1:]))
        residuals += [p - q for a, b in zip(d[:-1], n[name][:-1]) for p, q in zip(a[1:], b[1:])]
    assert abs(_rms(residuals) - 0.2) < 0.005, _rms(residuals)
    again = tmp_path / "again.csv"
    run(sys.executable, gen, "--sigma", "0.2", "--seed", "3", "-o", again)
    assert again.read_bytes() == noisy.read_bytes()
    r = run(BIN, "train", "--csv", noisy, "--smooth", "0.01", "--epochs", "2", "--fit-retries", "0",
            "--quiet", "-o", tmp_path / "n.ncds")
    # No load warning: the demos end on one point and last 3 s.
    assert "do not end at one point" not in r.stderr and "lasts" not in r.stderr, r.stderr


def _angle_deg(a, b):
    """Geodesic angle between the rotations of unit quaternions a and b."""
    dot = min(1.0, abs(sum(p * q for p, q in zip(a, b))))
    return math.degrees(2 * math.acos(dot))


def test_noisy_pose_demos_add_their_noise_and_keep_their_ends(tmp_path):
    gen = REPO / "scripts/make_pose_demos.py"
    clean, zero, noisy = tmp_path / "clean.csv", tmp_path / "zero.csv", tmp_path / "noisy.csv"
    run(sys.executable, gen, "--seed", "2", "-o", clean)
    run(sys.executable, gen, "--seed", "2", "--noise-mm", "0", "--noise-deg", "0", "-o", zero)
    run(sys.executable, gen, "--seed", "2", "--noise-mm", "0.5", "--noise-deg", "1", "-o", noisy)
    # The noise has its own generator: the noise-free set is the same.
    assert zero.read_bytes() == clean.read_bytes()
    _, c = demos(clean)
    _, n = demos(noisy)
    assert c.keys() == n.keys()
    mm, deg = [], []
    for name, d in c.items():
        assert len(d) == len(n[name]) and n[name][-1] == d[-1]
        for a, b in zip(d[:-1], n[name][:-1]):
            assert a[0] == b[0]
            mm += [p - q for p, q in zip(a[1:4], b[1:4])]
            deg.append(_angle_deg(a[4:8], b[4:8]))
    # 0.5 mm per coordinate; 1° per axis, so an rms angle of √3 degrees.
    assert abs(_rms(mm) - 0.5) < 0.01, _rms(mm)
    assert abs(_rms(deg) - 3 ** 0.5) < 0.03, _rms(deg)
    run(BIN, "train", "--csv", noisy, "--smooth", "0.02", "--epochs", "2", "--fit-retries", "0",
            "--quiet", "-o", tmp_path / "p.ncds")
    assert "pose            state" in run(BIN, "inspect", tmp_path / "p.ncds").stdout
    bad = run(sys.executable, gen, "--noise-deg", "-1", "-o", tmp_path / "bad.csv", check=False)
    assert bad.returncode != 0 and "non-negative" in bad.stderr
