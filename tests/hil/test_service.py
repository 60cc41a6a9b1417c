"""`firmware-sim` as a Linux service: what a service manager hears over
`NOTIFY_SOCKET` (systemd's `sd_notify` protocol; the test plays the
manager), through a reload, a refused image and an unplugged adapter, and `--rt-priority N`: the loop under SCHED_FIFO with its memory
locked, or a start refused with the reason when the privilege is missing."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from ncds_can import Client, query

X = [-20.0, 15.0]
#: The watchdog the manager asks for: WATCHDOG_USEC, fed every quarter.
WATCHDOG_S = 2.0
#: An unprivileged user and group (nobody, nogroup).
NOBODY = 65534


class Manager:
    """A service manager's notify socket: every datagram it receives, in order."""

    def __init__(self):
        self.dir = Path(tempfile.mkdtemp(prefix="ncds-notify-"))
        self.path = self.dir / "notify.sock"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(self.path))
        self.sock.settimeout(0.2)
        self.messages: list[str] = []
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()

    def _receive(self):
        while not self._done.is_set():
            try:
                self.messages.append(self.sock.recv(4096).decode())
            except socket.timeout:
                continue

    def env(self) -> dict[str, str]:
        return {"NOTIFY_SOCKET": str(self.path), "WATCHDOG_USEC": str(int(WATCHDOG_S * 1e6))}

    def wait_for(self, prefix: str, after: int = 0, timeout: float = 30.0) -> int:
        """Index of the first message from `after` on that starts with `prefix`."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for i, m in enumerate(self.messages[after:], start=after):
                if m.startswith(prefix):
                    return i
            time.sleep(0.02)
        raise AssertionError(f"no {prefix!r} after message {after}: {self.messages}")

    def close(self) -> list[str]:
        self._done.set()
        self._thread.join()
        # What arrived after the receiving thread's last look.
        self.sock.setblocking(False)
        while True:
            try:
                self.messages.append(self.sock.recv(4096).decode())
            except BlockingIOError:
                break
        self.sock.close()
        shutil.rmtree(self.dir, ignore_errors=True)
        return self.messages


def test_a_service_manager_hears_ready_watchdog_feeds_a_reload_and_stopping(model, dbc, bus, firmware, out_dir):
    client = Client(bus, str(dbc))
    manager = Manager()
    try:
        with firmware(model, client, env=manager.env()) as fw:
            ready = manager.wait_for("READY=1\n")
            client.send_state(1, X)
            assert client.velocity(1) == query(model, [X], out_dir, "service")[0]
            # Two feeds while the loop serves, a quarter of the timeout apart.
            first_feed = manager.wait_for("WATCHDOG=1", after=ready)
            manager.wait_for("WATCHDOG=1", after=first_feed + 1)
            client.command("reload")
            reloading = manager.wait_for("RELOADING=1\n", after=ready)
            ready_again = manager.wait_for("READY=1\n", after=reloading)
            client.wait_state("running", timeout=20)
            client.send_state(2, X)
            assert client.velocity(2) == query(model, [X], out_dir, "service")[0]
            manager.wait_for("WATCHDOG=1", after=ready_again)
    finally:
        messages = manager.close()
    assert messages[0].startswith("READY=1\nSTATUS=serving, "), messages[0]
    assert f"model id {client.model_id:#010x}, kind metric, dim 2\n" in messages[0], messages[0]
    assert "\nMONOTONIC_USEC=" in messages[reloading], messages[reloading]
    assert messages[ready_again] == messages[0], (messages[ready_again], messages[0])
    assert messages[-1] == "STOPPING=1\nSTATUS=signal\n", messages[-1]
    # Nothing but these: READY, feeds, RELOADING, READY, feeds, STOPPING.
    kinds = [m.split("=", 1)[0] for m in messages]
    assert set(kinds) == {"READY", "WATCHDOG", "RELOADING", "STOPPING"}, messages
    assert (kinds.count("READY"), kinds.count("RELOADING"), kinds.count("STOPPING")) == (2, 1, 1), kinds
    assert f"service watchdog {int(WATCHDOG_S * 1000)} ms" in fw.stderr(), fw.stderr()


def test_a_refused_image_is_ready_in_fault_and_says_so(model, dbc, bus, firmware, out_dir):
    client = Client(bus, str(dbc))
    image = out_dir / "service-bad.ncds"
    blob = bytearray(model.read_bytes())
    blob[-3] ^= 0x40  # payload CRC
    image.write_bytes(blob)
    manager = Manager()
    try:
        with firmware(image, client, env=manager.env()):
            client.wait_state("fault")
            manager.wait_for("WATCHDOG=1")
    finally:
        messages = manager.close()
    assert messages[0] == "READY=1\nSTATUS=fault: the flash image is refused (detail 10)\n", messages[0]
    assert messages[-1] == "STOPPING=1\nSTATUS=signal\n", messages[-1]


def test_an_unplugged_adapter_is_no_stall_the_watchdog_is_fed_through_it(model, dbc, bus, firmware):
    """A bus that goes away is the controller's to handle (it reopens its
    socket), not the service manager's: the loop keeps reaching its wait,
    so the watchdog is fed while the interface is gone."""
    from test_faults import holds_then_answers_as_before, ip_link

    client = Client(bus, str(dbc))
    manager = Manager()
    try:
        with firmware(model, client, timeout_ms=200, env=manager.env()) as fw:
            manager.wait_for("READY=1\n")
            client.send_state(0, X)
            v = client.velocity(0)
            subprocess.run(["ip", "link", "del", "vcan0"], check=True)
            try:
                before = len(manager.messages)
                time.sleep(1.5)
                during = manager.messages[before:]
            finally:
                subprocess.run(["ip", "link", "add", "dev", "vcan0", "type", "vcan"], check=True)
                subprocess.run(["ip", "link", "set", "vcan0", "mtu", "72"], check=True)
                ip_link("up")
            holds_then_answers_as_before(dbc, v)
            log = fw.stderr()
    finally:
        messages = manager.close()
    assert "vcan0 is gone" in log and "vcan0 is back: socket opened again" in log, log
    feeds = during.count("WATCHDOG=1\n")
    print(f"{feeds} watchdog feeds in the 1.5 s the interface was gone")
    assert feeds >= 1 and set(during) == {"WATCHDOG=1\n"}, during
    assert messages[-1] == "STOPPING=1\nSTATUS=signal\n", messages[-1]


def test_rt_priority_runs_the_loop_under_sched_fifo_with_its_memory_locked(model, dbc, bus, firmware, out_dir):
    client = Client(bus, str(dbc))
    with firmware(model, client, args=("--rt-priority", "10")) as fw:
        pid = fw.proc.pid
        assert os.sched_getscheduler(pid) == os.SCHED_FIFO
        assert os.sched_getparam(pid).sched_priority == 10
        status = Path(f"/proc/{pid}/status").read_text()
        locked_kb = int(next(line for line in status.splitlines() if line.startswith("VmLck:")).split()[1])
        resident_kb = int(next(line for line in status.splitlines() if line.startswith("VmRSS:")).split()[1])
        # Without mlockall VmLck is 0; with it every mapping but the
        # kernel's own (the vDSO's pages) is locked.
        assert locked_kb > 0.9 * resident_kb > 0, (locked_kb, resident_kb)
        client.send_state(1, X)
        assert client.velocity(1) == query(model, [X], out_dir, "rt-priority")[0]
    assert "SCHED_FIFO priority 10, memory locked" in fw.stderr(), fw.stderr()


def _as_nobody():
    os.setgroups([])
    os.setgid(NOBODY)
    os.setuid(NOBODY)


def test_rt_priority_without_the_privilege_refuses_to_start_and_says_why(model, out_dir):
    run = subprocess.run(
        ["firmware-sim", "--can", "vcan0", "--image", str(model), "--rt-priority", "10"],
        capture_output=True, text=True, timeout=60, preexec_fn=_as_nobody,
    )
    assert run.returncode == 2, (run.returncode, run.stderr)
    assert "--rt-priority 10: SCHED_FIFO refused" in run.stderr, run.stderr
    assert "CAP_SYS_NICE" in run.stderr and "LimitRTPRIO=10" in run.stderr, run.stderr
