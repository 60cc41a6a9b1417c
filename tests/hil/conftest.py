"""Fixtures of the hardware-in-the-loop suite: the trained model, its DBC,
the firmware process on vcan0 and a client on the bus.

Run inside the vcan VM: `tests/hil/run` (or `tests/vcan/run python3 -m
pytest tests/hil`), with NCDS_HIL_MODEL naming a trained blob and
NCDS_HIL_SHAPE its LASA shape."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from ncds_can import Client, open_bus, read_rollout  # noqa: E402

BASE = 0x120


def pytest_configure(config):
    if not os.environ.get("NCDS_IN_VM"):
        raise pytest.UsageError("the HIL suite needs vcan0: run it through tests/hil/run")


def env_file(var: str) -> Path:
    """The existing file the environment variable `var` names (tests/hil/run sets them)."""
    path = os.environ.get(var)
    if not path or not Path(path).is_file():
        raise pytest.UsageError(f"{var} must name an existing file (got {path!r})")
    return Path(path).resolve()


@pytest.fixture(scope="session")
def model() -> Path:
    return env_file("NCDS_HIL_MODEL")


@pytest.fixture(scope="session")
def load_model() -> Path:
    return env_file("NCDS_HIL_LOAD_MODEL")


@pytest.fixture(scope="session")
def model_spline() -> Path:
    """A 2-D Sshape model whose flow has spline couplings."""
    return env_file("NCDS_HIL_MODEL_SPLINE")


@pytest.fixture(scope="session")
def model_5d() -> Path:
    """A 5-D model (tests/make_demos.py data): a dimension no LASA set has."""
    return env_file("NCDS_HIL_MODEL_5D")


@pytest.fixture(scope="session")
def model_latent7() -> Path:
    """A latent 7-DoF model (d = 2) on Panda joint-space demos."""
    return env_file("NCDS_HIL_MODEL_LATENT7")


@pytest.fixture(scope="session")
def model_latent44() -> Path:
    """A latent 44-D model (d = 2) on the 44-D lift of Sshape."""
    return env_file("NCDS_HIL_MODEL_LATENT44")


@pytest.fixture(scope="session")
def model_pose() -> Path:
    """A pose model (R³ × SO(3)) on the synthetic pose set."""
    return env_file("NCDS_HIL_MODEL_POSE")


@pytest.fixture(scope="session")
def shape() -> str:
    return os.environ.get("NCDS_HIL_SHAPE", "Sshape")


@pytest.fixture(scope="session")
def out_dir() -> Path:
    d = Path(os.environ.get("NCDS_HIL_OUT", "hil-out")).resolve()
    d.mkdir(parents=True, exist_ok=True)
    return d


def write_dbc(model: Path, out: Path, fd: bool) -> Path:
    """Writes the DBC of `model` on the rig's base id (CAN FD if `fd`) to
    `out` (`firmware-sim dbc`); returns `out`."""
    args = ["firmware-sim", "dbc", "--image", str(model), "--base-id", hex(BASE), "-o", str(out)]
    if fd:
        args.append("--fd")
    subprocess.run(args, check=True)
    return out


@pytest.fixture(scope="session")
def dbc(model, out_dir) -> Path:
    return write_dbc(model, out_dir / "ncds-classic.dbc", fd=False)


@pytest.fixture(scope="session")
def dbc_fd(model, out_dir) -> Path:
    return write_dbc(model, out_dir / "ncds-fd.dbc", fd=True)


@pytest.fixture(scope="session")
def reference(model, shape, out_dir):
    """`ncds-train rollout` from the demo starts: {start: [[x...], ...]} and
    dt, over two durations of the longest demo (the first two thirds of the
    rollout's default three: a rollout's step k does not depend on later
    steps, and a closed-loop step in the emulated VM costs 4–9 ms, alone
    and beside the host checks)."""
    path = out_dir / "rollout-reference.csv"
    dt = 0.02
    subprocess.run(
        ["ncds-train", "rollout", str(model), "--lasa", shape, "--dt", str(dt), "-o", str(path)],
        check=True,
    )
    trajs, dt = read_rollout(path)
    return {s: t[: 2 * (len(t) - 1) // 3 + 1] for s, t in trajs.items()}, dt


@pytest.fixture
def bus():
    b = open_bus(BASE)
    yield b
    b.shutdown()


class Firmware:
    """A running `firmware-sim` process and its stderr log."""

    def __init__(self, proc: subprocess.Popen, log: Path):
        self.proc, self.log = proc, log

    def stderr(self) -> str:
        return self.log.read_text()


@pytest.fixture
def firmware(out_dir, request):
    """Factory: `with firmware(image, client, fd=False, timeout_ms=2000, rate_hz=None) as fw:` starts
    the controller on vcan0 and checks on exit that it is still alive and
    shuts down cleanly on SIGTERM. `args` are added to its command line,
    `env` to its environment."""

    @contextmanager
    def start(image: Path, client: Client, fd: bool = False, timeout_ms: int = 2000, expect_exit=None,
              rate_hz: int | None = None, args: tuple[str, ...] = (), env: dict[str, str] | None = None):
        log = out_dir / f"firmware-{request.node.name}.log"
        argv = [
            "firmware-sim", "--can", "vcan0", "--image", str(image),
            "--base-id", hex(BASE), "--timeout-ms", str(timeout_ms), *args,
        ]
        if fd:
            argv.append("--fd")
        if rate_hz is not None:
            argv += ["--rate-hz", str(rate_hz)]
        with open(log, "w") as err:
            proc = subprocess.Popen(argv, stderr=err, env=None if env is None else {**os.environ, **env})
        fw = Firmware(proc, log)
        try:
            # Booted and past validation: its first STATUS after `booting`
            # is on the bus.
            st = client.wait_status(lambda s: s.state != "booting", timeout=30, what="after booting")
            # The host's check before it sends states: the controller runs
            # the model the client's DBC was written for.
            if st.state != "fault":
                assert st.model_id == client.model_id, (
                    f"the controller runs model {st.model_id:#010x}, the DBC is of {client.model_id:#010x}")
            yield fw
            if expect_exit is None:
                assert proc.poll() is None, f"firmware died:\n{fw.stderr()}"
                proc.send_signal(signal.SIGTERM)
                assert proc.wait(timeout=20) == 0, fw.stderr()
            else:
                assert proc.wait(timeout=20) == expect_exit, fw.stderr()
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        time.sleep(0.05)

    return start
