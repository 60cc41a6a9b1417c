"""A model of another dimension flashed in place of the running one: after
`reload` the same firmware serves the new blob's dimension and layout, and
says so in STATUS (`model_id`, the number the new DBC names), as a flashed
device does on a field update. Frames of the old layout are counted, never
answered as a state of the new one, except where the protocol cannot tell:
on classic CAN the first D parts of a larger model's state are a whole
D-vector, and a host that has not checked `model_id` gets an answer its
own assembler never completes (tested here); on CAN FD between dimensions
of one frame length every answer completes, as a wrong velocity
(docs/can-protocol.md, "Changing the model", and the native test it
names)."""

from __future__ import annotations

import shutil

from conftest import write_dbc
from ncds_can import Client, query


def test_a_model_of_another_dimension_flashed_in_place_is_served_after_a_reload(
    model, model_5d, bus, firmware, out_dir
):
    image = out_dir / "reflash.ncds"
    shutil.copy(model, image)
    dbc2 = write_dbc(model, out_dir / "reflash-2d.dbc", fd=False)
    dbc5 = write_dbc(model_5d, out_dir / "reflash-5d.dbc", fd=False)
    host2 = Client(bus, str(dbc2))
    host5_probe = Client(bus, str(dbc5))
    id2, id5 = host2.model_id, host5_probe.model_id
    assert id2 != id5
    # A 5-D state whose first two components are also a valid 2-D state.
    x5 = []
    for k, (lo, hi) in enumerate(host5_probe.bounds):
        if k < 2:
            lo, hi = max(lo, host2.bounds[k][0]), min(hi, host2.bounds[k][1])
            assert lo < hi, f"the 2-D and 5-D bounds of x{k + 1} do not overlap"
        x5.append(lo + 0.4 * (hi - lo))
    x2 = [-20.0, 15.0]
    with firmware(image, host2, timeout_ms=60_000) as fw:
        assert host2.status().model_id == id2
        host2.send_state(1, x2)
        assert host2.velocity(1) == query(model, [x2], out_dir, "reflash-2d")[0]

        # The 5-D model flashed in place: the controller serves it after the
        # reload, and STATUS names it.
        shutil.copy(model_5d, image)
        host2.command("reload")
        host5 = Client(bus, str(dbc5))
        host5.wait_status(lambda s: s.state == "running" and s.model_id == id5, timeout=30,
                          what=f"running model {id5:#010x}")
        # A host still on the 2-D layout: its two parts never make a 5-D state.
        host2.send_state(2, x2)
        host5.expect_silence(0.3)
        host5.send_state(3, x5)
        assert host5.velocity(3) == query(model_5d, [x5], out_dir, "reflash-5d")[0]
        st = host5.status()
        assert (st.counters["incomplete_vectors"], st.counters["bad_frames"]) == (1, 0), st.counters

        # Back to the 2-D model, the host still on the 5-D layout: the first
        # two of its five parts are a whole 2-D state, answered by a 2-D
        # VELOCITY that the 5-D host never completes; the other three parts
        # are bad frames.
        shutil.copy(model, image)
        host5.command("reload")
        host5.wait_status(lambda s: s.model_id == id2 and s.state == "running", timeout=30,
                          what=f"running model {id2:#010x}")
        host5.capture = True
        host5.send_state(4, x5)
        host5.expect_silence(0.3)
        velocity_id = host5.vel_msg.msg.frame_id
        answered = [host5.vel_msg.msg.decode(m.data) for m in host5.captured if m.arbitration_id == velocity_id]
        assert [(a["seq"], a["part"]) for a in answered] == [(4, 0), (4, 1)], answered
        host2 = Client(bus, str(dbc2))
        st = host2.status()
        assert st.model_id == id2
        assert (st.counters["incomplete_vectors"], st.counters["bad_frames"]) == (1, 3), st.counters
        # A host that checked model_id and took the 2-D DBC is answered as before.
        host2.send_state(5, x2)
        assert host2.velocity(5) == query(model, [x2], out_dir, "reflash-2d-again")[0]
        st = host2.status()
    assert "reload" in fw.stderr()
    c = dict(st.counters)
    c.pop("deadline_misses")  # timing on a shared emulated CPU: reported, not asserted
    assert (c.pop("incomplete_vectors"), c.pop("bad_frames")) == (1, 3), st.counters
    assert c == {k: 0 for k in c}, st.counters
