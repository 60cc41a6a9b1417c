"""Load: states at 1 kHz for 10 s while a second sender floods the bus with
unrelated frames. No answer may be lost: every state is answered, in
order, or (where the emulated VM's loop falls more than three periods
behind) dropped for newer ones and counted in `overload_dropped`.
Round-trip times, drops and the firmware's compute time are reported
(printed and written to load-report.json), not asserted.

Python in the emulated VM cannot keep a 1 ms grid itself, so both senders
are kernel-timed by the SocketCAN broadcast manager (BCM): the states as
one CAN FD frame each (seq 0..255 cycling, exactly 10 000 frames), the
flood as classic frames on ids outside the controller's block. Traffic is
recorded by `candump` (kernel timestamps) and analysed afterwards. In the
emulated VM candump can lag the bus by a second or more: it is left to
drain its socket and exits on its own once states and answers (the only
ids it records; the periodic status would keep it awake) have been idle
for `CAPTURE_IDLE_MS` (killing it at a fixed time once cut the log short by
1 094 state/answer pairs while the firmware had answered all 10 000). It
also reports socket drops, so a loss of the capture is told apart from a
lost answer. The VM has two vCPUs, and candump's socket receives each
frame from the backlog of the vCPU that sent it: its log can list a frame
before an older one from the other vCPU (95 adjacent pairs of 19 994 in
one run, up to 3 ms apart). The kernel timestamps frames as they enter
that backlog, so the analysis orders the capture by timestamp first."""

from __future__ import annotations

import json
import socket
import statistics
import struct
import subprocess
import time

from conftest import BASE
from ncds_can import Client

RATE_HZ = 1000
SECONDS = 10
FLOOD_HZ = 2000
FLOOD_IDS = (0x050, 0x7FF)  # below and above the block 0x120..0x127
X = [-20.0, 15.0]
CAPTURE_IDLE_MS = 2000
CAPTURE_RCVBUF = 32 * 1024 * 1024
CAPTURE_WAIT_S = 300
#: The firmware's input timeout: longer than anything the test waits for
#: after the last state (1 s, candump's exit, up to `CAPTURE_WAIT_S`, the
#: status), so no hold answer follows the last state. A hold answer repeats
#: the last seq, which the order check cannot match to a state. On a
#: loaded host candump in the emulated VM can take over a minute to exit.
INPUT_TIMEOUT_MS = 600_000

TX_SETUP, SETTIMER, STARTTIMER, TX_COUNTEVT, CAN_FD_FRAME = 1, 0x0001, 0x0002, 0x0004, 0x0800
TX_EXPIRED = 9


def bcm_task(frames, interval_us: int, count: int, fd: bool):
    """Starts a kernel-timed cyclic send of `frames` (one per interval,
    cycling) for `count` frames; returns the socket (close to stop). The
    socket receives TX_EXPIRED when the last frame has gone out."""
    s = socket.socket(socket.AF_CAN, socket.SOCK_DGRAM, socket.CAN_BCM)
    s.connect(("vcan0",))
    flags = SETTIMER | STARTTIMER | TX_COUNTEVT | (CAN_FD_FRAME if fd else 0)
    head = struct.pack("=IIIxxxxqqqqII", TX_SETUP, flags, count, 0, interval_us, 0, 0, frames[0][0], len(frames))
    body = b""
    for can_id, data in frames:
        if fd:
            body += struct.pack("=IBBxx64s", can_id, len(data), 0, data)
        else:
            body += struct.pack("=IBxxx8s", can_id, len(data), data)
    s.send(head + body)
    return s


def parse_candump(path):
    """(frames, drops, reordered) of a `candump -L -d` log: (timestamp, id,
    data) of every frame in timestamp order (stable: ties keep the log's
    order), the socket drops candump reported (DROPCOUNT lines), and how
    many adjacent pairs the log itself listed out of timestamp order."""
    frames, drops = [], 0
    for line in open(path):
        if line.startswith("DROPCOUNT"):
            drops += int(line.split("dropped ")[1].split()[0])
            continue
        ts, _iface, frame = line.split()[:3]
        if "##" in frame:
            cid, rest = frame.split("##")
            data = bytes.fromhex(rest[1:])
        else:
            cid, rest = frame.split("#")
            data = bytes.fromhex(rest)
        frames.append((float(ts.strip("()")), int(cid, 16), data))
    reordered = sum(a[0] > b[0] for a, b in zip(frames, frames[1:]))
    frames.sort(key=lambda f: f[0])
    return frames, drops, reordered


def test_1khz_states_under_flood_lose_no_answer(load_model, bus, firmware, out_dir):
    dbc = out_dir / "load-tiny-fd.dbc"
    subprocess.run(
        ["firmware-sim", "dbc", "--image", str(load_model), "--base-id", hex(BASE), "--fd", "-o", str(dbc)],
        check=True,
    )
    client = Client(bus, str(dbc))
    assert len(client.state_msg.parts) == 1
    total = RATE_HZ * SECONDS
    states = [(BASE + 1, bytes(client.state_msg.frames(seq, [X[0] + 0.01 * seq, X[1]])[0].data)) for seq in range(256)]
    flood = [(FLOOD_IDS[i % 2], i.to_bytes(8, "little")) for i in range(256)]
    log = out_dir / "load-capture.log"
    with firmware(load_model, client, fd=True, timeout_ms=INPUT_TIMEOUT_MS) as fw:
        with open(log, "w") as f:
            dump = subprocess.Popen(
                ["candump", "-L", "-d", "-T", str(CAPTURE_IDLE_MS), "-r", str(CAPTURE_RCVBUF), f"vcan0,{BASE + 1:03X}:7FF,{BASE + 2:03X}:7FF"],
                stdout=f,
            )
        time.sleep(0.5)
        flooder = bcm_task(flood, 1_000_000 // FLOOD_HZ, FLOOD_HZ * SECONDS * 10, fd=False)
        t_send = time.monotonic()
        sender = bcm_task(states, 1_000_000 // RATE_HZ, total, fd=True)
        # The emulated VM's timers can fall behind: wait for the BCM to report
        # that all states went out (not a fixed time), then for the last answers.
        sender.settimeout(SECONDS * 10)
        head = sender.recv(4096)
        assert struct.unpack_from("=I", head)[0] == TX_EXPIRED
        send_s = time.monotonic() - t_send
        time.sleep(1.0)
        sender.close()
        flooder.close()
        # candump exits by itself once its backlog is written and the bus idle.
        try:
            dump.wait(timeout=CAPTURE_WAIT_S)
        except subprocess.TimeoutExpired:
            dump.terminate()
            dump.wait()
            raise AssertionError("candump never saw the bus go idle") from None
        while client.bus.recv(0) is not None:
            pass  # drop the backlog: the status below must be a fresh burst
        st = client.status()
        stderr = fw.stderr
    frames, capture_drops, capture_reordered = parse_candump(log)
    sent = [(t, d[0]) for t, i, d in frames if i == BASE + 1]
    answers = [(t, d[0]) for t, i, d in frames if i == BASE + 2]
    # The BCM sends seq 0..255 cycling: anything else is the capture's fault.
    sent_in_order = all(s == k % 256 for k, (_, s) in enumerate(sent))
    # Each answer to the next state sent with its seq: the answers are in
    # the order sent (a subsequence of the states) if this walk finds them all.
    rtts, k = [], 0
    for ta, sa in answers:
        while k < len(sent) and sent[k][1] != sa:
            k += 1
        if k == len(sent):
            break
        rtts.append((ta - sent[k][0]) * 1000)
        k += 1
    in_order = len(rtts) == len(answers)
    rtts.sort()
    report = {
        "states_sent": len(sent),
        "answers": len(answers),
        "answers_in_order": in_order,
        "overload_dropped": st.counters["overload_dropped"],
        "state_rate_hz": RATE_HZ,
        "states_took_s": round(send_s, 2),
        "flood_rate_hz": FLOOD_HZ,
        "flood_ids": [hex(i) for i in FLOOD_IDS],
        "rtt_ms_p50": round(statistics.median(rtts), 3) if rtts else None,
        "rtt_ms_p99": round(rtts[int(0.99 * (len(rtts) - 1))], 3) if rtts else None,
        "rtt_ms_max": round(rtts[-1], 3) if rtts else None,
        "firmware_compute_us_last": st.compute_us_last,
        "firmware_compute_us_max": st.compute_us_max,
        "counters": st.counters,
        "capture_drops": capture_drops,
        "capture_reordered_pairs": capture_reordered,
        "first_answer_out_of_order": None if in_order else len(rtts),
    }
    (out_dir / "load-report.json").write_text(json.dumps(report, indent=2))
    print(json.dumps(report, indent=2))
    print(stderr())
    assert capture_drops == 0, f"candump's socket dropped {capture_drops} frames: the capture, not the firmware"
    assert len(sent) == total, f"the BCM sent {len(sent)} states"
    assert sent_in_order, "the captured states are not seq 0..255 cycling in timestamp order"
    assert st.counters["stale_input"] == 0, (
        f"the firmware's {INPUT_TIMEOUT_MS} ms input timeout fired {st.counters['stale_input']} times: "
        "the run outlasted it, and a hold answer repeats the last seq"
    )
    c = dict(st.counters)
    c.pop("deadline_misses")
    dropped = c.pop("overload_dropped")
    assert in_order, (
        f"answers out of the order the states were sent: answer {len(rtts)} of {len(answers)} "
        f"(seq {answers[min(len(rtts), len(answers) - 1)][1]}) follows no later state"
    )
    # Every state answered or, where the emulated VM's loop fell more than
    # three periods behind, dropped for newer ones and counted: none lost.
    assert len(answers) + dropped == total, f"{total - len(answers) - dropped} answers lost"
    assert answers[-1][1] == sent[-1][1], "the last state unanswered"
    assert c == {k: 0 for k in c}, c
