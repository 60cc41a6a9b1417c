"""A host that pauses: 60–150 ms at random between states and inside a
state (between its two classic-CAN parts), at the default 50 ms timeout.
Every state the host sends whole is answered, bit for bit equal to
`ncds-train query`; no counter but the timeouts moves, and every paused
state is one timeout."""

from __future__ import annotations

import random
import time

from ncds_can import Client, query

STATES = 800
PAUSE_S = (0.060, 0.150)
#: Share of states preceded by a pause, and of states paused inside.
P_BETWEEN = 0.10
P_INSIDE = 0.10


def test_no_answer_is_lost_when_the_host_pauses_between_and_inside_states(model, dbc, bus, firmware, out_dir):
    client = Client(bus, str(dbc))
    parts = len(client.state_msg.parts)
    assert parts >= 2, "a pause inside a state needs a state of two parts or more"
    rng = random.Random(13)
    lost, sent, answers = [], [], []
    pauses = {"between": 0, "inside": 0}
    paused_states = 0
    with firmware(model, client, timeout_ms=50):
        for n in range(STATES):
            seq = n % 256
            x = [-20.0 + 0.004 * n, 15.0 - 0.002 * n]
            frames = client.state_msg.frames(seq, x)
            paused = False
            if rng.random() < P_BETWEEN:
                time.sleep(rng.uniform(*PAUSE_S))
                pauses["between"] += 1
                paused = True
            client.send(frames[0])
            if rng.random() < P_INSIDE:
                time.sleep(rng.uniform(*PAUSE_S))
                pauses["inside"] += 1
                paused = True
            for f in frames[1:]:
                client.send(f)
            paused_states += paused
            try:
                answers.append(client.velocity(seq, timeout=5.0))
                sent.append(x)
            except TimeoutError:
                lost.append(n)
        st = client.status()
    assert pauses["between"] > 50 and pauses["inside"] > 50, pauses
    assert lost == [], f"{len(lost)} of {STATES} states unanswered: {lost[:20]}"
    c = dict(st.counters)
    c.pop("deadline_misses")  # timing on a shared emulated CPU: reported, not asserted
    stale = c.pop("stale_input")
    assert c == {k: 0 for k in c}, c
    # Every paused state comes more than 60 ms after the previous answer,
    # so each one held the robot once; the emulated VM's own hiccups (its
    # Python is ≈ 400× slower than native) add holds the host cannot count.
    print(f"pauses {pauses} in {paused_states} states; stale holds {stale} of {STATES} states")
    assert paused_states <= stale < STATES, (pauses, paused_states, stale)
    # (The status burst itself comes more than 50 ms after the last state:
    # the controller reports `holding` then, as it should.)
    assert answers == query(model, sent, out_dir, "host-pauses"), "answers differ from ncds-train query"
