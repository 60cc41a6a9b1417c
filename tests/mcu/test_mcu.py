"""The Cortex-M4F image (QEMU mps2-an386) runs the same control loop as
firmware-sim: on the same trace its frames are byte-identical to
`firmware-sim --replay`, its velocities equal `ncds-train query`, its
fixed-rate loop on the core's own clock answers what the replay answers and
sleeps between periods, a watchdog resets a stalled loop (in hardware if
its handler stalls too), a bad or missing
image is reported and held, and a HardFault exits non-zero.
Run on the host: `python3 -m pytest tests/mcu` (fixture models from
tests/fixture-models)."""

from __future__ import annotations

import csv
import os
import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HIL = REPO / "target" / "hil"
BIN = REPO / "target" / "release"
sys.path.insert(0, str(REPO / "tests" / "hil"))
sys.path.insert(0, str(REPO / "tests" / "mcu"))
import candump  # noqa: E402
BASE = "0x120"


def run(*args, check=True):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, check=check)


@pytest.fixture(scope="session", autouse=True)
def fixtures():
    subprocess.run([REPO / "tests" / "fixture-models"], check=True)


@pytest.fixture(scope="session")
def out(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("mcu")


def make_trace(model: Path, shape: str, out: Path, name: str, faults: bool, fd: bool = False, starts: int = 2,
               starts_csv: Path | None = None):
    dbc = out / f"{name}.dbc"
    run(BIN / "firmware-sim", "dbc", "--image", model, "--base-id", BASE, *(["--fd"] if fd else []), "-o", dbc)
    ref = out / f"{name}-rollout.csv"
    source = ["--starts", starts_csv] if starts_csv else ["--lasa", shape]
    run(BIN / "ncds-train", "rollout", model, *source, "--steps", "150", "-o", ref)
    trace = out / f"{name}.log"
    run(sys.executable, REPO / "tests/mcu/make_trace.py", "--dbc", dbc, "--reference", ref,
        "--starts", starts, "--steps", 150, *(["--faults"] if faults else []), "-o", trace)
    return trace


def both(model: Path, trace: Path, out: Path, name: str, fd: bool = False):
    extra = ["--fd"] if fd else []
    sim = out / f"{name}-sim.log"
    mcu = out / f"{name}-mcu.log"
    r_sim = run(BIN / "firmware-sim", "--replay", trace, "-o", sim, "--image", model, "--base-id", BASE, *extra, check=False)
    r_mcu = run(REPO / "tests/mcu/run", model, trace, "-o", mcu, "--base-id", BASE, *extra, check=False)
    return r_sim, r_mcu, sim, mcu


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_mcu_frames_equal_firmware_sim_replay_with_faults(out, fd):
    model = HIL / "fixture-Sshape.ncds"
    name = f"faults-{'fd' if fd else 'classic'}"
    trace = make_trace(model, "Sshape", out, name, faults=True, fd=fd)
    r_sim, r_mcu, sim, mcu = both(model, trace, out, name, fd)
    assert r_sim.returncode == 0, r_sim.stderr
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert sim.read_bytes() == mcu.read_bytes()
    lines = sim.read_text().splitlines()
    assert sum(" 122#" in l or " 122##" in l for l in lines) > 100
    # The counters the faults imply, as the MCU reports them.
    assert "non_finite_input=2 out_of_bounds_input=2" in r_mcu.stdout
    assert "bad_frames=4" in r_mcu.stdout
    print(r_mcu.stdout)


def _velocities(log: Path, dim: int, parts: int, fd: bool):
    """Completed VELOCITY vectors (seq, [v...]) of a candump log, in order."""
    per = -(-dim // parts)
    got, pending = [], {}
    for _, ident, data, _ in candump.read(log):
        if ident != "122":
            continue
        seq, part = data[0], data[1]
        n = min(per, dim - part * per)
        vals = struct.unpack_from(f"<{n}f", data, 2)
        pending.setdefault(seq, {})[part] = vals
        if len(pending[seq]) == parts:
            done = pending.pop(seq)
            v = [c for p in range(parts) for c in done[p]]
            got.append((seq, v))
    return got


def _assert_answers_equal_query(model, mcu, states, out, name, count, cols=None, answer_cols=None):
    """The `count` velocities the MCU answered (classic CAN, one frame per
    component, in order) equal `ncds-train query` on `states` (the trace's
    states as CSV text, columns `cols`, default `x1..xD`) bit for bit; the
    answer's columns are `answer_cols` (default `v1..vD`)."""
    dim = len(states[0])
    cols = cols or [f"x{k + 1}" for k in range(dim)]
    answer_cols = answer_cols or [f"v{k + 1}" for k in range(dim)]
    pts = out / f"{name}-points.csv"
    pts.write_text(",".join(cols) + "\n" + "\n".join(",".join(x) for x in states) + "\n")
    q = out / f"{name}-query.csv"
    run(BIN / "ncds-train", "query", model, pts, "-o", q)
    with open(q) as f:
        expected = [[float(r[c]) for c in answer_cols] for r in csv.DictReader(f)]
    got = _velocities(mcu, len(answer_cols), len(answer_cols), fd=False)
    assert len(states) == len(got) == len(expected) == count
    for k, ((seq, v), e) in enumerate(zip(got, expected)):
        assert seq == k % 256 and v == e, (k, v, e)


def _replay_from_starts(model, out, name, starts_csv, boot_text):
    """One start of `starts_csv` rolled out, sent as a trace to firmware-sim
    and the MCU: the same frames, and `boot_text` in the MCU's boot line.
    Returns the MCU log and the trace's first 150 rollout rows."""
    trace = make_trace(model, "", out, name, faults=False, starts=1, starts_csv=starts_csv)
    r_sim, r_mcu, sim, mcu = both(model, trace, out, name)
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert boot_text in r_mcu.stdout
    assert sim.read_bytes() == mcu.read_bytes()
    with open(out / f"{name}-rollout.csv") as f:
        return mcu, list(csv.DictReader(f))[:150]


def test_mcu_velocities_equal_query_bit_for_bit(out):
    model = HIL / "fixture-Sshape.ncds"
    trace = make_trace(model, "Sshape", out, "clean", faults=False)
    _, r_mcu, _, mcu = both(model, trace, out, "clean")
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    states = []
    with open(out / "clean-rollout.csv") as f:
        rows = list(csv.DictReader(f))
    for s in (0, 1):
        states += [[r["x1"], r["x2"]] for r in rows if int(r["start"]) == s][:150]
    _assert_answers_equal_query(model, mcu, states, out, "clean", 300)


def test_8d_model_on_the_mcu(out):
    model = HIL / "fixture-8d.ncds"
    trace = make_trace(model, "Angle,Line,Sine,JShape", out, "eight", faults=False, starts=1)
    r_sim, r_mcu, sim, mcu = both(model, trace, out, "eight")
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert "dim 8" in r_mcu.stdout
    assert sim.read_bytes() == mcu.read_bytes()
    assert len(_velocities(mcu, 8, 8, fd=False)) == 150


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_5d_model_on_the_same_image(out, fd):
    # No build serves one dimension: the image that ran the 2-D and 8-D
    # models reads D = 5 from this blob's header.
    model = HIL / "fixture-5d.ncds"
    name = f"five-{'fd' if fd else 'classic'}"
    trace = make_trace(model, "", out, name, faults=False, fd=fd, starts=1,
                       starts_csv=HIL / "starts-5d.csv")
    r_sim, r_mcu, sim, mcu = both(model, trace, out, name, fd=fd)
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert "dim 5" in r_mcu.stdout
    assert sim.read_bytes() == mcu.read_bytes()
    assert len(_velocities(mcu, 5, 5 if not fd else 1, fd=fd)) == 150


@pytest.mark.parametrize("name", ["seds", "spline"])
def test_another_kind_or_coupling_on_the_same_image(out, name):
    # Another kind (the SEDS mixture) or coupling (spline flows), not
    # another build: the blob runs on the image that ran the affine
    # contractive fields, frame for frame as firmware-sim, velocity for
    # velocity as `ncds-train query`.
    model = HIL / f"fixture-{name}.ncds"
    trace = make_trace(model, "Sshape", out, name, faults=False, starts=1)
    r_sim, r_mcu, sim, mcu = both(model, trace, out, name)
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert sim.read_bytes() == mcu.read_bytes()
    with open(out / f"{name}-rollout.csv") as f:
        states = [[r["x1"], r["x2"]] for r in csv.DictReader(f)][:150]
    _assert_answers_equal_query(model, mcu, states, out, name, 150)


def test_latent_7dof_model_on_the_same_image(out):
    # The latent option is a header field, not a build: the image reads d
    # and k from the blob and decodes the 7 joint velocities.
    model = HIL / "fixture-latent7.ncds"
    mcu, rows = _replay_from_starts(model, out, "latent7", HIL / "starts-panda.csv", "dim 7")
    states = [[r[f"x{k + 1}"] for k in range(7)] for r in rows]
    _assert_answers_equal_query(model, mcu, states, out, "latent7", 150)


def test_pose_model_on_the_same_image(out):
    # A pose blob (R³ × SO(3)): 7-component pose states in, 6-component
    # twists out, frame for frame as firmware-sim, twist for twist as
    # `ncds-train query`; the image is the one that ran the state models.
    model = HIL / "fixture-pose.ncds"
    mcu, rows = _replay_from_starts(model, out, "pose", HIL / "starts-pose.csv",
                                    "dim 6 (pose: x, y, z, qw, qx, qy, qz in, twist out)")
    cols = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    _assert_answers_equal_query(model, mcu, [[r[c] for c in cols] for r in rows], out, "pose", 150,
                                cols=cols, answer_cols=["vx", "vy", "vz", "wx", "wy", "wz"])


def test_pose_faults_on_the_same_image(out):
    # The fault trace on a pose model: a NaN position is not answered; a
    # pose whose quaternion is not a rotation (norm 2e6, zero, NaN) is
    # counted and answered with a zero twist, frame for frame as
    # firmware-sim.
    model = HIL / "fixture-pose.ncds"
    trace = make_trace(model, "", out, "pose-faults", faults=True, starts=1, starts_csv=HIL / "starts-pose.csv")
    r_sim, r_mcu, sim, mcu = both(model, trace, out, "pose-faults")
    assert r_sim.returncode == 0, r_sim.stderr
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert sim.read_bytes() == mcu.read_bytes()
    assert "non_finite_input=2 out_of_bounds_input=2" in r_mcu.stdout
    answers = _velocities(mcu, 6, 6, fd=False)
    seqs = [seq for seq, _ in answers]
    # seq 20 (NaN position) unanswered; 21 (norm 2e6), 27 (zero), 28 (NaN
    # quaternion) answered with zeros; their neighbours with the model's.
    assert 20 not in seqs[:40] and 19 in seqs and 22 in seqs
    by_seq = dict(answers[:40])
    for seq in (21, 27, 28):
        assert by_seq[seq] == [0.0] * 6, (seq, by_seq[seq])
    assert any(c != 0.0 for c in by_seq[26]) and any(c != 0.0 for c in by_seq[29])


def test_latent_44d_model_over_fd_on_the_same_image(out):
    # 44 coordinates over CAN FD (3 frames per vector) from a 44-D latent blob.
    model = HIL / "fixture-latent44.ncds"
    trace = make_trace(model, "", out, "latent44", faults=False, fd=True, starts=1,
                       starts_csv=HIL / "starts-44d.csv")
    r_sim, r_mcu, sim, mcu = both(model, trace, out, "latent44", fd=True)
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert "dim 44" in r_mcu.stdout
    assert sim.read_bytes() == mcu.read_bytes()
    assert len(_velocities(mcu, 44, 3, fd=True)) == 150


@pytest.mark.parametrize("defect", ["payload-crc", "payload-offset", "missing"])
def test_bad_image_is_reported_and_held(out, defect):
    model = HIL / "fixture-Sshape.ncds"
    trace = make_trace(model, "Sshape", out, f"bad-{defect}", faults=False, starts=1)
    image = out / f"bad-{defect}.ncds"
    if defect == "payload-crc":
        blob = bytearray(model.read_bytes())
        blob[-3] ^= 0x40
        image.write_bytes(blob)
        detail, words = 10, "payload CRC mismatch"
    elif defect == "payload-offset":
        # The prefix's payload offset (no CRC covers it) near the top of
        # the 32-bit address space: the end it implies must not wrap.
        blob = bytearray(model.read_bytes())
        blob[12:16] = (0xFFFF_FFF0).to_bytes(4, "little")
        image.write_bytes(blob)
        detail, words = 1, "blob truncated: payload needs"
    else:
        image.unlink(missing_ok=True)
        detail, words = 2, "not an NCDS blob"  # nothing flashed: erased region
    r_sim, r_mcu, sim, mcu = both(image, trace, out, f"bad-{defect}")
    assert r_mcu.returncode == 3, r_mcu.stdout + r_mcu.stderr
    assert words in r_mcu.stderr and "holding in fault" in r_mcu.stderr
    lines = mcu.read_text().splitlines()
    assert lines and all(" 123#" in l for l in lines), "a faulted controller sends STATUS only"
    page0 = [bytes.fromhex(l.split("#")[1]) for l in lines if l.split("#")[1].startswith("00")]
    assert all(p[1] == 3 and p[2] == detail for p in page0), "state fault with the defect's code"
    if defect != "missing":
        assert r_sim.returncode == 3 and sim.read_bytes() == mcu.read_bytes()
    if defect == "payload-offset":
        needed, found = map(int, re.search(r"needs (\d+) bytes, blob has (\d+)", r_mcu.stderr).groups())
        assert needed > found, r_mcu.stderr
    # The fixed-rate loop boots the same way: the booting burst, then the
    # defect in every STATUS after it, and no answer.
    rt = out / f"bad-{defect}-rt.log"
    r = run(REPO / "tests/mcu/run", image, trace, "-o", rt, "--base-id", BASE, "--realtime", check=False)
    assert r.returncode == 3 and words in r.stderr, r.stdout + r.stderr
    lines = rt.read_text().splitlines()
    assert lines and all(" 123#" in l for l in lines), "a faulted controller sends STATUS only"
    page0 = [bytes.fromhex(l.split("#")[1]) for l in lines if l.split("#")[1].startswith("00")]
    assert page0[0][1] == 0 and len(page0) > 1, page0
    assert all(p[1] == 3 and p[2] == detail for p in page0[1:]), "booting, then fault with the defect's code"



def _varint(n: int) -> bytes:
    """`n` as postcard writes an unsigned integer (LEB128)."""
    out = bytearray()
    while True:
        out.append((n & 0x7F) | (0x80 if n > 0x7F else 0))
        n >>= 7
        if not n:
            return bytes(out)


def _scaled_weights(model: Path, dst: Path, factor: float) -> None:
    """`model` with every weight times `factor`, written to `dst`: finite
    weights and fields, so the core validates the blob, but f32 arithmetic
    on them overflows. The header's payload CRC (a varint after the payload
    length's) and the prefix's header length, CRC and payload offset are
    made to match (docs/blob-format.md)."""
    b = model.read_bytes()
    hlen, offset = struct.unpack_from("<H", b, 6)[0], struct.unpack_from("<I", b, 12)[0]
    header, payload = b[16:16 + hlen], b[offset:]
    n = len(payload) // 4
    scaled = struct.pack(f"<{n}f", *(w * factor for w in struct.unpack(f"<{n}f", payload)))
    old = _varint(len(payload)) + _varint(zlib.crc32(payload))
    assert header.count(old) == 1, "the payload length and CRC, once"
    header = header.replace(old, _varint(len(payload)) + _varint(zlib.crc32(scaled)))
    offset = -(-(16 + len(header)) // 16) * 16
    prefix = b[:6] + struct.pack("<HII", len(header), zlib.crc32(header), offset)
    dst.write_bytes((prefix + header).ljust(offset, b"\0") + scaled)


def test_a_model_whose_arithmetic_overflows_is_answered_with_zeros(out):
    # The Sshape fixture's weights times 1e30: a valid blob whose f(x)
    # overflows. Neither the image nor firmware-sim sends a non-finite
    # VELOCITY: such an answer is zeros, counted in non_finite_output.
    model = HIL / "fixture-Sshape.ncds"
    trace = make_trace(model, "Sshape", out, "overflow", faults=False, starts=1)
    image = out / "overflow.ncds"
    _scaled_weights(model, image, 1e30)
    r_sim, r_mcu, sim, mcu = both(image, trace, out, "overflow")
    assert r_sim.returncode == 0 and r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert sim.read_bytes() == mcu.read_bytes()
    answers = _velocities(mcu, 2, 2, fd=False)
    assert len(answers) == 150
    zeros = sum(v == [0.0, 0.0] for _, v in answers)
    assert all(c == c and abs(c) != float("inf") for _, v in answers for c in v)
    c_mcu, c_sim = _counters(r_mcu.stdout), _counters(r_sim.stderr)
    assert c_mcu["non_finite_output"] == c_sim["non_finite_output"] == zeros > 100, (zeros, c_mcu)
    print(f"{zeros} of {len(answers)} answers overflowed:", r_mcu.stdout)


def _answer_lines(log: Path):
    """(timestamp in µs, frame text) of every VELOCITY frame of a log."""
    return [(ts, frame) for ts, ident, _, frame in candump.read(log) if ident == "122"]


def _counters(text: str) -> dict:
    """The `counters name=N ...` of a firmware report line."""
    line = next(l for l in text.splitlines() if "counters " in l)
    return {k: int(v) for k, v in (kv.split("=") for kv in line.split("counters ")[1].split())}


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_the_fixed_rate_loop_runs_on_the_core_in_time(out, fd):
    """--realtime: firmware-sim's fixed-rate loop on SysTick time, the trace
    played at its own pace. At 1 ns per instruction (-icount shift=0) the
    fixture model's control step is a few percent of a period, so the loop
    answers exactly what the lock-step replay answers, in order, each in the
    period its state arrived in; after the trace's last state the host's
    silence holds it, with one more zero-velocity answer and stale input.
    The core sleeps through the idle rest of each period."""
    model = HIL / "fixture-Sshape.ncds"
    name = f"loop-{'fd' if fd else 'classic'}"
    extra = ["--fd"] if fd else []
    trace = make_trace(model, "Sshape", out, name, faults=True, fd=fd)
    sim, rt = out / f"{name}-sim.log", out / f"{name}-rt.log"
    r_sim = run(BIN / "firmware-sim", "--replay", trace, "-o", sim, "--image", model, "--base-id", BASE, *extra)
    r = run(REPO / "tests/mcu/run", model, trace, "-o", rt, "--base-id", BASE, *extra, "--realtime", check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "fixed-rate loop every 1000 us" in r.stdout
    want, got = _answer_lines(sim), _answer_lines(rt)
    parts = 1 if fd else 2
    assert len(want) > 250 * parts
    assert [f for _, f in got] == [f for _, f in want] + [f for _, f in got[len(want):]]
    tail = [f for _, f in got[len(want):]]
    assert len(tail) == parts and all(set(f.split("#")[-1][6:]) <= {"0"} for f in tail), tail
    # Each answer within one period of the replay's, which stamps it with
    # its state's arrival; the replay's stale holds, answered only when the
    # next frame arrives, are the only answers the loop sends earlier.
    lag = [g - w for (g, _), (w, _) in zip(got, want)]
    assert max(lag) <= 1000, max(lag)
    zeros_early = [f for (l, (_, f)) in zip(lag, want) if l < 0]
    assert len(zeros_early) <= _counters(r_sim.stderr)["stale_input"] * parts, zeros_early
    assert all(set(f.split("#")[-1][6:]) <= {"0"} for f in zeros_early)
    c_sim, c_rt = _counters(r_sim.stderr), _counters(r.stdout)
    assert c_rt.pop("stale_input") == c_sim.pop("stale_input") + 1
    assert c_rt == c_sim, (c_rt, c_sim)
    assert c_rt["deadline_misses"] == 0 and c_rt["bad_frames"] == 4
    # The idle rest of each period is spent asleep (`wfi`), not spinning:
    # the control step takes about a tenth of a period here.
    m = re.search(r"asleep (\d+) us of the (\d+) us to the trace's end", r.stdout)
    assert m and int(m[1]) > 0.7 * int(m[2]), r.stdout


def test_a_reload_in_the_fixed_rate_loop_restarts_it_on_the_same_model(out):
    """A `reload` command in the middle of the host's states: the loop
    sends the booting STATUS, as at boot, and goes on with
    the same model id and the counters it had; every state is answered
    as the replay answers it."""
    model = HIL / "fixture-Sshape.ncds"
    name = "loop-reload"
    trace = make_trace(model, "Sshape", out, name, faults=False)
    lines = trace.read_text().splitlines()
    at = lines[len(lines) // 2].split()[0]  # between two states (2 parts each)
    assert lines[len(lines) // 2 - 1].split()[0] != at
    lines.insert(len(lines) // 2, f"{at} can0 120#03")
    trace.write_text("\n".join(lines) + "\n")
    sim, rt = out / f"{name}-sim.log", out / f"{name}-rt.log"
    r_sim = run(BIN / "firmware-sim", "--replay", trace, "-o", sim, "--image", model, "--base-id", BASE)
    r = run(REPO / "tests/mcu/run", model, trace, "-o", rt, "--base-id", BASE, "--realtime", check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    want, got = _answer_lines(sim), _answer_lines(rt)
    assert [f for _, f in got[: len(want)]] == [f for _, f in want] and len(got) == len(want) + 2
    # STATUS page 0 (`123#00` state detail heartbeat model_id): booting with
    # model id 0 twice, first at boot, before any other frame, then at the
    # reload; running otherwise.
    sent = rt.read_text().splitlines()
    assert " 123#00" in sent[0] and bytes.fromhex(sent[0].split("#")[1])[1] == 0, sent[0]
    status = [l.split() for l in sent if " 123#00" in l]
    pages = [(ts, bytes.fromhex(f.split("#")[1])) for ts, _, f in status]
    booting = [(ts, p) for ts, p in pages if p[1] == 0]
    assert len(booting) == 2 and all(p[4:8] == bytes(4) for _, p in booting), booting
    assert float(booting[1][0].strip("()")) >= float(at.strip("()"))
    model_id = {p[4:8] for _, p in pages if p[1] != 0}
    assert len(model_id) == 1 and model_id != {bytes(4)}
    c_sim, c_rt = _counters(r_sim.stderr), _counters(r.stdout)
    assert c_rt.pop("stale_input") == c_sim.pop("stale_input") + 1
    assert c_rt == c_sim, (c_rt, c_sim)


def test_the_watchdog_resets_a_stalled_loop(out):
    """--hang-test stops the fixed-rate loop after 100 periods: it never
    comes back to its wait, so the watchdog is not fed, its interrupt (NMI)
    fires a second later, and the handler says so and resets the core
    (QEMU, run with -no-reboot, exits on the reset). What the loop sent
    before the stall is what the replay sends."""
    model = HIL / "fixture-Sshape.ncds"
    trace = make_trace(model, "Sshape", out, "hang", faults=False)
    sim, rt = out / "hang-sim.log", out / "hang-rt.log"
    run(BIN / "firmware-sim", "--replay", trace, "-o", sim, "--image", model, "--base-id", BASE)
    r = run(REPO / "tests/mcu/run", model, trace, "-o", rt, "--base-id", BASE, "--realtime", "--hang-test",
            check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "firmware: watchdog: the loop has not reached its wait for 1000 ms; resetting" in r.stderr
    assert "fixed-rate loop every" not in r.stdout, "the loop never returned"
    # The output is written in blocks: the reset loses the last one.
    lines = rt.read_text().splitlines()
    complete = lines if rt.read_text().endswith("\n") else lines[:-1]
    got = [l.split()[-1] for l in complete if " 122#" in l]
    want = [f for _, f in _answer_lines(sim)]
    assert 40 <= len(got) < len(want) and got == [f.split()[-1] for f in want[: len(got)]], (len(got), len(want))


def test_the_watchdog_resets_the_core_itself_when_its_handler_stalls(out):
    """--lockup-test stalls the loop and then the watchdog's handler too, as
    a fault inside it would: the watchdog's second timeout resets the core
    through its reset output, and the run ends (without it, it would run
    until the timeout, exit 124)."""
    model = HIL / "fixture-Sshape.ncds"
    trace = out / "hang.log"
    if not trace.exists():
        trace = make_trace(model, "Sshape", out, "hang", faults=False)
    r = subprocess.run([str(REPO / "tests/mcu/run"), str(model), str(trace), "-o", str(out / "lockup-rt.log"),
                        "--base-id", BASE, "--realtime", "--lockup-test"], capture_output=True, text=True,
                       env={**os.environ, "NCDS_MCU_TIMEOUT": "30"})
    assert r.returncode == 0, r.stdout + r.stderr
    assert "firmware: watchdog: the loop has not reached its wait for 1000 ms; resetting" in r.stderr
    assert "fixed-rate loop every" not in r.stdout


def test_a_thread_stack_that_overflows_faults_in_its_guard_and_resets(out):
    """--overflow-test recurses without end on the thread stack (1 KiB a
    level) at boot: its first access below the stack's bottom faults in the
    MPU's guard, the MemManage handler (on the main stack) says so and resets
    the core (QEMU, run with -no-reboot, exits on the reset), and the image
    never gets past the recursion."""
    model = HIL / "fixture-Sshape.ncds"
    trace = out / "hang.log"
    if not trace.exists():
        trace = make_trace(model, "Sshape", out, "hang", faults=False)
    r = run(REPO / "tests/mcu/run", model, trace, "-o", out / "overflow.log", "--base-id", BASE,
            "--overflow-test", check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    size = int(re.search(r"recursing on the thread stack \((\d+) bytes\)", r.stdout).group(1))
    m = re.search(r"firmware: stack overflow: the thread stack's (\d+) bytes are exhausted "
                  r"\(an access at 0x([0-9a-f]{8}), below its bottom at 0x20000000\); resetting", r.stderr)
    assert m, r.stdout + r.stderr
    assert int(m.group(1)) == size
    # Within the last level's frame below the bottom: nothing was written
    # further down, and nothing above it was overwritten.
    assert 0x20000000 - 2048 <= int(m.group(2), 16) < 0x20000000, m.group(2)
    assert "returned (no guard?)" not in r.stdout
    # The handler ran on the main stack, well inside it.
    used, total = map(int, re.search(r"handler stack high-water mark (\d+) bytes of (\d+)", r.stderr).groups())
    assert 0 < used < total // 4, (used, total)
    assert "flash image at" not in r.stdout, "the image went on after the overflow"


def test_hardfault_exits_nonzero(out):
    model = HIL / "fixture-Sshape.ncds"
    trace = out / "empty.log"
    trace.write_text("")
    r = run(REPO / "tests/mcu/run", model, trace, "-o", out / "hf.log", "--fault-test", check=False)
    assert r.returncode == 101, r.stdout + r.stderr
    assert "HardFault" in r.stderr


def test_two_obstacles_set_over_can_on_the_same_image(out):
    # Two circles across the first start's path, set over CAN at the start
    # of the trace; obstacle 1 moved after 100 states, obstacle 0 removed
    # after 120, a bad obstacle frame after 130: frame for frame as
    # firmware-sim, and the first 100 answers as `ncds-train query
    # --obstacles`. The image reports the instructions the modulation adds.
    model = HIL / "fixture-Sshape.ncds"
    name = "obstacles"
    dbc = out / f"{name}.dbc"
    run(BIN / "firmware-sim", "dbc", "--image", model, "--base-id", BASE, "-o", dbc)
    ref = out / f"{name}-rollout.csv"
    run(BIN / "ncds-train", "rollout", model, "--lasa", "Sshape", "--steps", "150", "-o", ref)
    with open(ref) as f:
        first = [r for r in csv.DictReader(f) if r["start"] == "0"]
    obstacles = out / f"{name}.csv"
    with open(obstacles, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x1", "x2", "r1", "r2", "margin"])
        for k in (40, 90):
            w.writerow([first[k]["x1"], first[k]["x2"], 2.0, 2.0, 0.5])
    trace = out / f"{name}.log"
    run(sys.executable, REPO / "tests/mcu/make_trace.py", "--dbc", dbc, "--reference", ref,
        "--starts", 1, "--steps", 150, "--obstacles", obstacles, "-o", trace)
    r_sim, r_mcu, sim, mcu = both(model, trace, out, name)
    assert r_sim.returncode == 0, r_sim.stderr
    assert r_mcu.returncode == 0, r_mcu.stdout + r_mcu.stderr
    assert sim.read_bytes() == mcu.read_bytes()
    assert "bad_frames=1" in r_mcu.stdout and "obstacle_refused=0" in r_mcu.stdout, r_mcu.stdout
    got = _velocities(mcu, 2, 2, fd=False)
    assert len(got) == 150
    pts = out / f"{name}-points.csv"
    pts.write_text("x1,x2\n" + "\n".join(f"{r['x1']},{r['x2']}" for r in first[:100]) + "\n")
    q = out / f"{name}-query.csv"
    run(BIN / "ncds-train", "query", model, pts, "--obstacles", obstacles, "-o", q)
    with open(q) as f:
        want = [[float(r["v1"]), float(r["v2"])] for r in csv.DictReader(f)]
    plain = out / f"{name}-plain.csv"
    run(BIN / "ncds-train", "query", model, pts, "-o", plain)
    with open(plain) as f:
        nominal = [[float(r["v1"]), float(r["v2"])] for r in csv.DictReader(f)]
    assert [v for _, v in got[:100]] == want
    assert want != nominal, "the obstacles changed no answer"
    for n in ("1 obstacle near", "2 obstacles near", "8 obstacles near", "8 obstacles beyond the cutoff"):
        assert f"obstacle modulation, {n}: " in r_mcu.stdout, r_mcu.stdout
    print(r_mcu.stdout)
