"""Faults a bus and a host inflict: lost, corrupted and reordered frames,
CAN error frames, an interface that goes down and comes back, an adapter
unplugged and plugged back in, a slow bus with a short queue, bad states,
a silent host, commands and a bad flash image. The controller never dies
and every status counter equals what was injected."""

from __future__ import annotations

import errno
import random
import re
import shutil
import subprocess
import time

import can
import pytest

from conftest import BASE
from ncds_can import Client, Status, open_bus

X = [-20.0, 15.0]  # a state well inside the bounds of any LASA model


def zero_counters(**nonzero):
    from ncds_can import COUNTERS

    out = {k: 0 for k in COUNTERS}
    out.update(nonzero)
    out.pop("deadline_misses")
    return out


def counters(status):
    c = dict(status.counters)
    c.pop("deadline_misses")  # timing-dependent on a shared emulated CPU: reported, not asserted
    return c


def raw(id_, data, fd=False, remote=False, ext=False):
    return can.Message(arbitration_id=id_, data=data, is_fd=fd, is_remote_frame=remote, is_extended_id=ext)


def test_ten_percent_of_state_frames_dropped(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    rng = random.Random(7)
    parts = len(client.state_msg.parts)
    incomplete = gaps = answered = 0
    last_complete = None
    with firmware(model, client, timeout_ms=2000):
        for n in range(600):
            seq = n % 256
            drop = {p for p in range(parts) if rng.random() < 0.10}
            client.send_state(seq, X, drop=drop)
            if len(drop) == 0:
                client.velocity(seq)
                answered += 1
                if last_complete is not None:
                    gaps += (n - last_complete - 1)
                last_complete = n
            elif len(drop) < parts:
                incomplete += 1  # abandoned when the next seq's first frame arrives
        # The last vector may still be pending: one more complete one closes it.
        client.send_state(600 % 256, X)
        client.velocity(600 % 256)
        gaps += 600 - last_complete - 1
        st = client.status()
    assert incomplete > 20 and gaps >= incomplete
    assert counters(st) == zero_counters(incomplete_vectors=incomplete, sequence_gaps=gaps)


def test_corrupted_frames_are_counted_and_ignored(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    state_id = BASE + 1
    good = client.state_msg.frames(3, X)
    length = len(good[0].data)
    corrupt = [
        raw(state_id, bytes(good[0].data[: length - 1])),          # bad length
        raw(state_id, bytes([3, 9]) + bytes(good[0].data[2:])),     # bad part index
        raw(BASE + 5, b"\x00" * 8),                                 # OBSTACLE_MOVE of a wrong length
        raw(BASE + 7, b"\x01"),                                     # reserved id of the block
        raw(BASE + 2, b"\x00" * length),                            # VELOCITY sent to the controller
        raw(state_id, b"", remote=True),                            # remote frame
        raw(BASE, b"\x2a"),                                         # unknown command
        raw(BASE, b"\x01\x00"),                                     # command with bad length
    ]
    foreign = [
        raw(BASE - 1, b"\x00" * 8),  # other nodes' ids: ignored, not counted
        raw(BASE + 8, b"\x01"),
        raw(0x1FFFF, b"\x01" * 6, ext=True),
        # An FD frame never reaches a classic-CAN controller (SocketCAN does
        # not deliver it to a classic socket; on a classic bus it is an error frame).
        raw(state_id, bytes(good[0].data) + b"\x00" * 6, fd=True),
    ]
    with firmware(model, client):
        for m in corrupt + foreign:
            client.send(m)
        client.send_state(3, X)
        client.velocity(3)
        st = client.status()
    assert st.state == "running"
    assert counters(st) == zero_counters(bad_frames=len(corrupt))


def test_can_error_frames_are_counted_and_the_loop_goes_on(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    # Error frames as a CAN driver reports them (linux/can/error.h classes):
    # missing acknowledgement, bus-off, controller error-passive; on vcan
    # the host injects them, and the controller's socket takes every class.
    kinds = [(0x020, bytes(8)), (0x040, bytes(8)), (0x004, bytes([0, 0x30]) + bytes(6))]
    errors = [kinds[k % 3] for k in range(25)]
    with firmware(model, client):
        client.send_state(0, X)
        v = client.velocity(0)
        for cls, data in errors:
            client.send(can.Message(arbitration_id=cls, data=data, is_error_frame=True, is_extended_id=False))
        client.send_state(1, X)
        assert client.velocity(1) == v
        st = client.status()
    assert st.state == "running"
    assert counters(st) == zero_counters(rx_errors=len(errors))


def ip_link(state: str):
    subprocess.run(["ip", "link", "set", "vcan0", state], check=True)


def holds_then_answers_as_before(dbc, v) -> Status:
    """After a gap in the bus, on a fresh socket (the old one took the
    gap's errors; a host's driver reopens too): the controller's heartbeats
    report `holding` (its input timed out), the next state is answered as
    `v` was, and it runs again. Returns that STATUS."""
    fresh = open_bus(BASE)
    try:
        again = Client(fresh, str(dbc))
        held = again.wait_state("holding", timeout=10)
        assert held.detail == 2  # HOLD_STALE
        again.send_state(1, X)
        assert again.velocity(1) == v, "the next state after the gap is answered as before"
        return again.wait_state("running")
    finally:
        fresh.shutdown()


def gap_counts(st) -> tuple[int, int]:
    """`tx_dropped` and `rx_errors` after a gap: at least one send was
    refused, and no other counter moved but the one stale hold."""
    c = counters(st)
    dropped, rx = c.pop("tx_dropped"), c.pop("rx_errors")
    expected = zero_counters(stale_input=1)
    del expected["tx_dropped"], expected["rx_errors"]
    assert c == expected
    assert dropped >= 1, "no send was refused in the gap"
    return dropped, rx


def test_an_interface_that_goes_down_and_comes_back(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    with firmware(model, client, timeout_ms=200):
        client.send_state(0, X)
        v = client.velocity(0)
        # A cable pulled or a bus-off restart: every send fails (ENETDOWN)
        # while the input times out and heartbeats fall due. 2 s is ten
        # timeouts and twenty heartbeats: the firmware's loop wakes in it.
        ip_link("down")
        try:
            time.sleep(2.0)
        finally:
            ip_link("up")
        st = holds_then_answers_as_before(dbc, v)
    dropped, rx = gap_counts(st)
    print(f"outage of 2 s: {dropped} frames not sent, {rx} receive errors")
    # The socket's one ENETDOWN goes to the first call after the change,
    # a send or a receive.
    assert rx <= 1, rx


def test_an_adapter_unplugged_and_plugged_back_in(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    with firmware(model, client, timeout_ms=200) as fw:
        client.send_state(0, X)
        v = client.velocity(0)
        # A USB adapter unplugged: the interface is deleted, which unbinds
        # every socket on it for good (ENODEV, then ENXIO on each send);
        # plugged back in, an interface of the same name appears. The
        # firmware opens its socket again: its heartbeats come back.
        subprocess.run(["ip", "link", "del", "vcan0"], check=True)
        try:
            time.sleep(1.0)
        finally:
            subprocess.run(["ip", "link", "add", "dev", "vcan0", "type", "vcan"], check=True)
            subprocess.run(["ip", "link", "set", "vcan0", "mtu", "72"], check=True)
            ip_link("up")
        st = holds_then_answers_as_before(dbc, v)
        log = fw.stderr()
    assert "vcan0 is gone" in log and "vcan0 is back: socket opened again" in log, log
    # The receive errors (the deletion's ENETDOWN and ENODEV, and whatever
    # the reopened socket met while the new interface came up, in the
    # kernel's order of events) are reported, not asserted.
    dropped, rx = gap_counts(st)
    print(f"unplugged for 1 s: {dropped} frames not sent, {rx} receive errors")


class WaitingBus:
    """A python-can bus whose `send` waits out a full transmit queue
    (ENOBUFS), as a host's driver must on a slow bus."""

    def __init__(self, bus):
        self.bus = bus

    def send(self, msg):
        deadline = time.monotonic() + 10
        while True:
            try:
                return self.bus.send(msg)
            except can.CanOperationError as e:
                if e.error_code != errno.ENOBUFS or time.monotonic() > deadline:
                    raise
                time.sleep(0.001)

    def __getattr__(self, name):
        return getattr(self.bus, name)


def qdisc_drops() -> int:
    """Frames vcan0's root qdisc refused (each one an ENOBUFS to its sender)."""
    out = subprocess.run(["tc", "-s", "qdisc", "show", "dev", "vcan0"], capture_output=True, text=True, check=True)
    return int(re.search(r"dropped (\d+)", out.stdout).group(1))


def test_a_slow_bus_with_a_short_queue_delays_frames_and_loses_none(model, dbc, bus, firmware):
    client = Client(WaitingBus(bus), str(dbc))
    # vcan0 as a bus that carries a frame every 2 ms behind a queue of two
    # frames (SocketCAN's default is 10): each STATUS burst of 6 pages
    # overfills it, and SocketCAN refuses the sends past it with ENOBUFS
    # until it drains. At 10 Hz the loop has a 100 ms period to wait in.
    subprocess.run(["tc", "qdisc", "replace", "dev", "vcan0", "root", "tbf",
                    "rate", "64kbit", "burst", "80", "limit", "32"], check=True)
    try:
        with firmware(model, client, rate_hz=10):
            answers = []
            for seq in range(20):
                client.send_state(seq, X)
                answers.append(client.velocity(seq))
            st = client.status()
        drops = qdisc_drops()
    finally:
        subprocess.run(["tc", "qdisc", "del", "dev", "vcan0", "root"], check=True)
    print(f"{drops} sends refused by the full queue (firmware and host)")
    assert drops > 0, "the queue never overfilled: nothing was tested"
    assert all(a == answers[0] for a in answers)
    # Every frame the queue refused was sent once it drained: none dropped.
    assert counters(st) == zero_counters()


def test_parts_out_of_order_and_interleaved_bad_frames(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    parts = len(client.state_msg.parts)
    with firmware(model, client):
        for seq in range(50):
            client.send_state(seq, X, order=list(reversed(range(parts))))
            assert client.velocity(seq) is not None
        st = client.status()
    assert counters(st) == zero_counters()


def test_non_finite_and_out_of_bounds_states(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    bad = [
        ([float("nan"), 0.0], "non_finite_input"),
        ([0.0, float("inf")], "non_finite_input"),
        ([float("-inf"), float("nan")], "non_finite_input"),
        ([1e6, 0.0], "out_of_bounds_input"),
        ([0.0, -1e6], "out_of_bounds_input"),
    ]
    with firmware(model, client):
        for seq, (x, _) in enumerate(bad):
            client.send_state(seq, x)
        client.expect_silence(0.3)
        client.send_state(len(bad), X)
        client.velocity(len(bad))
        st = client.status()
    assert st.state == "running"
    assert counters(st) == zero_counters(non_finite_input=3, out_of_bounds_input=2)


def test_silent_host_holds_with_zero_velocity_then_resumes(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    timeout_ms = 200
    with firmware(model, client, timeout_ms=timeout_ms):
        # The firmware times out from when it took the state in, which is
        # after this send on the same CLOCK_MONOTONIC (one VM kernel): timed
        # from here, an early hold is a firmware fault, whatever the latency
        # of the first answer under the emulated CPU (it was 22 ms in CI,
        # which made a bound timed from that answer fail).
        sent = time.monotonic()
        client.send_state(10, X)
        v = client.velocity(10)
        assert any(c != 0 for c in v)
        zero = client.velocity(10, timeout=10)  # the hold answer names the last state
        waited = time.monotonic() - sent
        assert zero == [0.0] * client.dim
        st = client.wait_state("holding")
        assert st.detail == 2  # HOLD_STALE
        assert waited >= timeout_ms / 1000, f"held {waited:.3f} s after the state was sent"
        client.send_state(11, X)
        assert client.velocity(11) == v
        st = client.wait_state("running")
    assert counters(st) == zero_counters(stale_input=1)
    print(f"zero velocity {waited * 1000:.0f} ms after the last state (timeout {timeout_ms} ms)")


def test_hold_resume_and_stop_commands(model, dbc, bus, firmware):
    client = Client(bus, str(dbc))
    with firmware(model, client, expect_exit=0):
        client.send_state(0, X)
        v = client.velocity(0)
        client.command("hold")
        client.send_state(1, X)
        assert client.velocity(1) == [0.0] * client.dim
        assert client.wait_state("holding").detail == 1  # HOLD_COMMANDED
        client.command("resume")
        client.send_state(2, X)
        assert client.velocity(2) == v
        client.command("stop")


@pytest.mark.parametrize("defect", ["payload-crc", "truncated", "missing"])
def test_bad_flash_image_is_refused_and_reported(model, dbc, bus, firmware, out_dir, defect):
    client = Client(bus, str(dbc))
    image = out_dir / f"bad-{defect}.ncds"
    blob = bytearray(model.read_bytes())
    if defect == "payload-crc":
        blob[-3] ^= 0x40
        image.write_bytes(blob)
        detail, words = 10, "CRC"
    elif defect == "truncated":
        image.write_bytes(blob[: len(blob) // 2])
        detail, words = 1, "truncated"
    else:
        image.unlink(missing_ok=True)
        detail, words = 100, "cannot read"
    with firmware(image, client, expect_exit=0) as fw:
        st = client.wait_state("fault")
        assert (st.detail, st.model_id) == (detail, 0)
        client.send_state(0, X)
        client.expect_silence(0.3)
        # A good image flashed in place and a reload bring it up.
        shutil.copy(model, image)
        client.command("reload")
        st = client.wait_state("running", timeout=20)
        assert st.model_id != 0
        client.send_state(1, X)
        client.velocity(1)
        client.command("stop")
    log = fw.stderr()
    assert str(image) in log and words in log, log
