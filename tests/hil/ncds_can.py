"""A host-side client of the NCDS controller, written from
docs/can-protocol.md and the DBC that `firmware-sim dbc` generates: every
frame is encoded and decoded through the DBC with cantools."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import time
from dataclasses import dataclass, field

import can
import cantools

#: Ids a controller owns, from its base id (docs/can-protocol.md).
ID_BLOCK = 8
STATUS_PAGES = 6
#: OBSTACLE_REMOVE with this id removes every obstacle.
REMOVE_ALL = 255
COUNTERS = (
    "bad_frames",
    "incomplete_vectors",
    "sequence_gaps",
    "non_finite_output",
    "stale_input",
    "non_finite_input",
    "out_of_bounds_input",
    "deadline_misses",
    "overload_dropped",
    "obstacle_refused",
    "tx_dropped",
    "rx_errors",
)


@dataclass
class Status:
    """One consistent STATUS burst (pages 0..5)."""

    state: str
    detail: int
    heartbeat: int
    model_id: int
    counters: dict = field(default_factory=dict)
    compute_us_last: int = 0
    compute_us_max: int = 0
    #: Ids of the obstacles in the controller's table.
    obstacle_ids: list = field(default_factory=list)
    #: The last obstacle message's result (`ok`, `full`, …) and the id it named.
    obstacle_result: str = "none"
    obstacle_result_id: int = 0


class VectorMessage:
    """STATE or VELOCITY (or OBSTACLE_SET, OBSTACLE_MOVE): the parts and
    their components, from the DBC. The components are every signal but
    the header (`seq` or `obstacle`, and `part`), in the layout's order (by
    part, then by position in the frame): `x1..xD` / `v1..vD`, a pose
    model's `x,y,z,qw,qx,qy,qz` / `vx,vy,vz,wx,wy,wz`, an obstacle's
    `x1..xD,r1..rD,margin,yaw_deg,v1..vD` / `x1..xD,v1..vD`."""

    def __init__(self, msg: cantools.database.Message):
        self.msg = msg
        self.parts: dict[int, list[str]] = {}
        names = {s.name for s in msg.signals}
        self.key = "obstacle" if "obstacle" in names else "seq"
        comps = [s for s in msg.signals if s.name not in ("seq", "obstacle", "part")]
        comps.sort(key=lambda s: (s.multiplexer_ids[0], s.start))
        for sig in comps:
            (part,) = sig.multiplexer_ids
            self.parts.setdefault(part, []).append(sig.name)
        self.names = [s.name for s in comps]
        self.index = {n: k for k, n in enumerate(self.names)}
        self.dim = len(self.names)

    def frames(self, seq: int, values) -> list[can.Message]:
        out = []
        for part in sorted(self.parts):
            sig = {self.key: seq, "part": part}
            for name in self.parts[part]:
                sig[name] = float(values[self.index[name]])
            data = self.msg.encode(sig, strict=False, padding=True)
            out.append(
                can.Message(
                    arbitration_id=self.msg.frame_id,
                    data=data,
                    is_extended_id=False,
                    is_fd=self.msg.is_fd,
                )
            )
        return out


class Client:
    """Talks to one controller on `bus` as described by the DBC `dbc_path`."""

    def __init__(self, bus: can.BusABC, dbc_path: str):
        self.bus = bus
        self.db = cantools.database.load_file(dbc_path)
        self.state_msg = VectorMessage(self.db.get_message_by_name("STATE"))
        self.vel_msg = VectorMessage(self.db.get_message_by_name("VELOCITY"))
        self.status_msg = self.db.get_message_by_name("STATUS")
        self.command_msg = self.db.get_message_by_name("COMMAND")
        # The obstacle messages; a DBC without them: a model whose obstacles
        # CAN does not carry (above 20-D).
        names = {m.name for m in self.db.messages}
        if "OBSTACLE_SET" in names:
            self.obstacle_set = VectorMessage(self.db.get_message_by_name("OBSTACLE_SET"))
            self.obstacle_move = VectorMessage(self.db.get_message_by_name("OBSTACLE_MOVE"))
            self.obstacle_remove = self.db.get_message_by_name("OBSTACLE_REMOVE")
        else:
            self.obstacle_set = self.obstacle_move = self.obstacle_remove = None
        self.base = self.command_msg.frame_id
        self.dim = self.state_msg.dim
        #: The model the DBC was written for: the id STATUS reports while
        #: that model runs (docs/can-protocol.md, "Changing the model").
        with open(dbc_path) as f:
            found = re.search(r"model id (0x[0-9a-fA-F]{8})", f.read())
        if not found:
            raise ValueError(f"{dbc_path}: no model id in its comment")
        self.model_id = int(found.group(1), 16)
        sigs = {s.name: s for s in self.state_msg.msg.signals}
        #: State bounds from the DBC's signal ranges (the controller rejects states outside).
        self.bounds = [(sigs[n].minimum, sigs[n].maximum) for n in self.state_msg.names]
        self.pending: dict[int, dict] = {}
        self.pages: dict[int, dict] = {}
        self.last_status: Status | None = None
        self.statuses_seen = 0
        self.captured: list[can.Message] = []
        self.capture = False
        self.received_at: dict[int, float] = {}

    # -- sending ---------------------------------------------------------
    def send(self, msg: can.Message):
        if self.capture:
            self.captured.append(msg)
        self.bus.send(msg)

    def send_state(self, seq: int, x, order=None, drop=()):
        frames = self.state_msg.frames(seq, x)
        idx = list(range(len(frames))) if order is None else order
        for i in idx:
            if i not in drop:
                self.send(frames[i])

    def command(self, name: str):
        data = self.command_msg.encode({"command": name})
        self.send(can.Message(arbitration_id=self.base, data=data, is_extended_id=False))

    def set_obstacle(self, oid: int, centre, semi_axes, margin: float, velocity=None, yaw_deg: float = 0.0,
                     quaternion=(1.0, 0.0, 0.0, 0.0)):
        """OBSTACLE_SET: adds obstacle `oid` (0..15) or replaces it; rotated
        by `yaw_deg` (2-D) or the unit `quaternion` (w, x, y, z; 3-D)."""
        d = len(centre)
        v = [0.0] * d if velocity is None else list(velocity)
        rotation = {2: [yaw_deg], 3: list(quaternion)}.get(d, [])
        values = list(centre) + list(semi_axes) + [margin] + rotation + v
        assert len(values) == self.obstacle_set.dim, (len(values), self.obstacle_set.dim)
        for f in self.obstacle_set.frames(oid, values):
            self.send(f)

    def move_obstacle(self, oid: int, centre, velocity):
        """OBSTACLE_MOVE: obstacle `oid`'s new centre and velocity."""
        for f in self.obstacle_move.frames(oid, list(centre) + list(velocity)):
            self.send(f)

    def remove_obstacle(self, oid: int = REMOVE_ALL):
        """OBSTACLE_REMOVE: one obstacle, or all of them."""
        data = self.obstacle_remove.encode({"obstacle": oid})
        self.send(can.Message(arbitration_id=self.obstacle_remove.frame_id, data=data, is_extended_id=False))

    # -- receiving -------------------------------------------------------
    def _absorb(self, m: can.Message):
        """Folds one received frame into the client's view; returns a
        completed velocity `(seq, [v...])` or None."""
        if self.capture:
            self.captured.append(m)
        if m.arbitration_id == self.status_msg.frame_id:
            sig = self.status_msg.decode(m.data, decode_choices=False)
            page = sig["page"]
            if page == 0:
                self.pages = {0: sig}
            elif page - 1 in self.pages:
                self.pages[page] = sig
            if len(self.pages) == STATUS_PAGES:
                p = self.pages
                names = {0: "booting", 1: "running", 2: "holding", 3: "fault"}
                results = self.status_msg.get_signal_by_name("obstacle_result").choices
                ids = int(p[5]["obstacle_ids"])
                self.last_status = Status(
                    state=names[p[0]["state"]],
                    detail=p[0]["detail"],
                    heartbeat=p[0]["heartbeat"],
                    model_id=p[0]["model_id"],
                    counters={k: int(v) for pg in (1, 2, 3, 4, 5) for k, v in p[pg].items() if k in COUNTERS},
                    compute_us_last=int(p[3]["compute_us_last"]),
                    compute_us_max=int(p[3]["compute_us_max"]),
                    obstacle_ids=[k for k in range(16) if ids >> k & 1],
                    obstacle_result=str(results[int(p[5]["obstacle_result"])]),
                    obstacle_result_id=int(p[5]["obstacle_result_id"]),
                )
                assert len(self.last_status.obstacle_ids) == int(p[5]["obstacle_count"])
                self.statuses_seen += 1
                self.pages = {}
            return None
        if m.arbitration_id == self.vel_msg.msg.frame_id:
            sig = self.vel_msg.msg.decode(m.data, decode_choices=False)
            seq = sig["seq"]
            got = self.pending.setdefault(seq, {})
            for name in self.vel_msg.parts[sig["part"]]:
                got[name] = sig[name]
            if len(got) == self.vel_msg.dim:
                del self.pending[seq]
                return seq, [got[n] for n in self.vel_msg.names]
        return None

    def poll(self, timeout: float):
        """Receives one frame (or none within `timeout`); returns a completed velocity or None."""
        m = self.bus.recv(timeout)
        if m is None:
            return None
        return self._absorb(m)

    def velocity(self, seq: int, timeout: float = 5.0):
        """Waits for the complete VELOCITY answering `seq`."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            got = self.poll(left)
            if got is not None and got[0] == seq:
                return got[1]
        raise TimeoutError(f"no VELOCITY for seq {seq} within {timeout} s")

    def expect_silence(self, seconds: float):
        """Asserts that no VELOCITY completes for `seconds`."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            got = self.poll(left)
            assert got is None, f"unexpected VELOCITY {got}"

    def status(self, timeout: float = 5.0, bursts: int = 2) -> Status:
        """A status burst begun after this call: waits for `bursts` new ones."""
        target = self.statuses_seen + bursts
        deadline = time.monotonic() + timeout
        while self.statuses_seen < target:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no STATUS burst")
            self.poll(left)
        return self.last_status

    def wait_status(self, pred, timeout: float = 5.0, what: str = "as expected") -> Status:
        """Waits for a STATUS burst that satisfies `pred(status)` (e.g. the
        result of an obstacle message) and returns it."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no STATUS burst {what}; last {self.last_status}")
            seen = self.statuses_seen
            self.poll(left)
            if self.statuses_seen > seen and pred(self.last_status):
                return self.last_status

    def wait_state(self, state: str, timeout: float = 5.0) -> Status:
        """Waits for a STATUS burst reporting `state`."""
        return self.wait_status(lambda s: s.state == state, timeout, f"reporting {state}")


def open_bus(base: int, channel: str = "vcan0") -> can.BusABC:
    """A bus that only receives what the controller at `base` sends
    (VELOCITY = base+2, STATUS = base+3), so other traffic cannot fill its
    receive buffer."""
    ids = (base + 2, base + 3)
    return can.Bus(
        interface="socketcan",
        channel=channel,
        fd=True,
        receive_own_messages=False,
        can_filters=[{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids],
    )


def closed_loop(client: Client, x0, dt: float, steps: int, seq0: int = 0, push=None, before_step=None):
    """Plays the robot in lock-step: send the f32 state, wait for the
    velocity, integrate `x += dt * v` in f64 (the integrator of
    `ncds-train rollout`). `push = (step, fn)` replaces the state by
    `fn(x)` before that step; `before_step(k, x)` runs before each step
    is sent (e.g. to move obstacles). Returns (trajectory, [(state, velocity)])."""
    x = [float(c) for c in x0]
    traj = [list(x)]
    pairs = []
    for k in range(steps):
        if push is not None and k == push[0]:
            x = push[1](x)
        if before_step is not None:
            before_step(k, x)
        seq = (seq0 + k) % 256
        client.send_state(seq, x)
        v = client.velocity(seq)
        pairs.append((list(x), v))
        x = [a + dt * b for a, b in zip(x, v)]
        traj.append(list(x))
    return traj, pairs


def read_rollout(path) -> tuple[dict[int, list[list[float]]], float]:
    """A `start,t,x1..xD` CSV (`ncds-train rollout`; a pose model's
    `start,t,x,y,z,qw,qx,qy,qz`): the states per start, and the step dt."""
    trajs: dict[int, list[list[float]]] = {}
    times: dict[int, list[float]] = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            s = int(row["start"])
            trajs.setdefault(s, []).append([float(v) for k, v in row.items() if k not in ("start", "t")])
            times.setdefault(s, []).append(float(row["t"]))
    first = times[min(times)]
    return trajs, first[1] - first[0]


def write_trajectories(path, trajs: dict[int, list[list[float]]], dt: float):
    """Writes trajectories as `start,t,x1..xD` (the format of `ncds-train
    rollout`, exact `repr` floats), through a temporary file and a rename."""
    tmp = f"{path}.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        dim = len(next(iter(trajs.values()))[0])
        w.writerow(["start", "t"] + [f"x{k + 1}" for k in range(dim)])
        for s in sorted(trajs):
            for k, x in enumerate(trajs[s]):
                w.writerow([s, repr(k * dt)] + [repr(c) for c in x])
    os.replace(tmp, path)


def query(model, states, out_dir, name):
    """`ncds-train query` of `model` at `states`: the velocities, one list per state."""
    pts = out_dir / f"{name}-states.csv"
    res = out_dir / f"{name}-query.csv"
    with open(pts, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([f"x{k + 1}" for k in range(len(states[0]))])
        w.writerows([[repr(c) for c in x] for x in states])
    subprocess.run(["ncds-train", "query", str(model), str(pts), "-o", str(res)], check=True)
    with open(res) as f:
        return [[float(v) for v in row.values()] for row in csv.DictReader(f)]
