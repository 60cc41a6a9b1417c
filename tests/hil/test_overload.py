"""Overload: a burst of states arrives while the controller cannot run
(its process is stopped with SIGSTOP, as a descheduled or stalled loop
would be), so the whole burst waits in the driver's receive queue when the
loop resumes. The loop drains it in one period and answers exactly the
newest `ANSWERS_PER_PERIOD` states, in the order sent, bit for bit equal
to `ncds-train query`; every other state is counted in `overload_dropped`
(or, had the kernel's queue overflowed, as a sequence gap). Stopping the
process makes the overload certain however fast the emulated CPU runs, so
the test asserts counts, not timings."""

from __future__ import annotations

import signal
import time

import can

from ncds_can import Client, query

BURSTS = 10
BURST = 120  # < 256: a seq names one state of a burst
IDLE_S = 1.0
#: firmware-sim/src/controller.rs `ANSWERS_PER_PERIOD`: states answered per loop period at most.
ANSWERS_PER_PERIOD = 4


def send_retrying(client: Client, msg: can.Message):
    """Sends through a full transmit queue by waiting for room."""
    for _ in range(2000):
        try:
            client.send(msg)
            return
        except can.CanOperationError:
            time.sleep(0.001)
    raise AssertionError("the transmit queue never drained")


def test_bursts_answer_the_newest_states_in_order_and_count_every_other(model, dbc_fd, bus, firmware, out_dir):
    client = Client(bus, str(dbc_fd))
    assert len(client.state_msg.parts) == 1
    answered, sent_total = [], 0
    with firmware(model, client, fd=True, timeout_ms=60_000) as fw:
        n = 0
        for b in range(BURSTS):
            states = []
            for _ in range(BURST):
                x = [-20.0 + 0.001 * n, 15.0 - 0.0005 * n]
                states.append((n % 256, x))
                n += 1
            # Encoded first, so the burst itself is only sends.
            frames = [client.state_msg.frames(seq, x)[0] for seq, x in states]
            fw.proc.send_signal(signal.SIGSTOP)
            try:
                for f in frames:
                    send_retrying(client, f)
            finally:
                fw.proc.send_signal(signal.SIGCONT)
            sent_total += BURST
            # Collect this burst's answers until the bus has been quiet.
            by_seq = {seq: (k, x) for k, (seq, x) in enumerate(states)}
            got, quiet_since = [], time.monotonic()
            while time.monotonic() - quiet_since < IDLE_S:
                a = client.poll(0.05)
                if a is not None:
                    got.append(a)
                    quiet_since = time.monotonic()
            order = [by_seq[seq][0] for seq, _ in got]
            assert order == sorted(set(order)), f"burst {b}: answers out of order or repeated: {order}"
            assert order and order[-1] == BURST - 1, f"burst {b}: the burst's last state unanswered: {order[-5:]}"
            newest = list(range(BURST - ANSWERS_PER_PERIOD, BURST))
            assert order == newest, f"burst {b}: answered {order}, not the newest {ANSWERS_PER_PERIOD}"
            answered += [(by_seq[seq][1], v) for seq, v in got]
        st = client.status()
    c = dict(st.counters)
    c.pop("deadline_misses")  # timing on a shared emulated CPU: reported, not asserted
    dropped, gaps = c.pop("overload_dropped"), c.pop("sequence_gaps")
    print(f"{sent_total} states in {BURSTS} bursts: {len(answered)} answered, "
          f"{dropped} dropped by overload, {gaps} lost before the controller (socket queue)")
    assert c == {k: 0 for k in c}, c
    # Every state exactly once: answered, dropped for a newer one, or never
    # received (a sequence gap: the driver's queue overflowed).
    assert len(answered) + dropped + gaps == sent_total, (len(answered), dropped, gaps)
    assert len(answered) == BURSTS * ANSWERS_PER_PERIOD, len(answered)
    assert gaps == 0, f"{gaps} states lost in the kernel's receive queue (it holds a burst of {BURST})"
    xs = [x for x, _ in answered]
    assert [v for _, v in answered] == query(model, xs, out_dir, "overload"), "answers differ from ncds-train query"
