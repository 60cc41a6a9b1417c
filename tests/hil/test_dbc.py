"""The DBC `firmware-sim dbc` writes decodes captured traffic with cantools,
for classic CAN and CAN FD, at the base id the controller runs on."""

from __future__ import annotations

import cantools

from conftest import BASE
from ncds_can import Client, closed_loop


def _capture_and_decode(model, dbc_path, bus, firmware, reference, fd):
    trajs, dt = reference
    client = Client(bus, str(dbc_path))
    client.capture = True
    with firmware(model, client, fd=fd, timeout_ms=1000):
        closed_loop(client, trajs[0][0], dt, 40)
        client.command("hold")
        client.send_state(41, trajs[0][0])
        client.velocity(41)
        client.status()
        client.capture = False
    db = cantools.database.load_file(str(dbc_path))
    names = {}
    for m in client.captured:
        msg = db.get_message_by_frame_id(m.arbitration_id)
        assert msg.frame_id - BASE in (0, 1, 2, 3)
        assert len(m.data) == msg.length, (msg.name, len(m.data))
        assert msg.is_fd == (fd and msg.name in ("STATE", "VELOCITY"))
        sig = db.decode_message(m.arbitration_id, m.data, decode_choices=True)
        names.setdefault(msg.name, []).append(sig)
    assert set(names) == {"COMMAND", "STATE", "VELOCITY", "STATUS"}
    assert str(names["COMMAND"][0]["command"]) == "hold"
    assert {str(s["state"]) for s in names["STATUS"] if s["page"] == 0} >= {"booting", "running", "holding"}
    dim = client.dim
    for s in names["STATE"] + names["VELOCITY"]:
        assert 0 <= s["seq"] <= 255 and 0 <= s["part"] < len(client.state_msg.parts)
    units = {sig.name: sig.unit for sig in db.get_message_by_name("STATE").signals if sig.name.startswith("x")}
    assert sorted(units) == [f"x{k + 1}" for k in range(dim)] and set(units.values()) == {"mm"}


def test_dbc_decodes_classic_traffic(model, dbc, bus, firmware, reference):
    _capture_and_decode(model, dbc, bus, firmware, reference, fd=False)


def test_dbc_decodes_fd_traffic(model, dbc_fd, bus, firmware, reference):
    _capture_and_decode(model, dbc_fd, bus, firmware, reference, fd=True)
