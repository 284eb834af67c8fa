import asyncio
import json
import math
import socket
import struct
import threading
import time

import pytest

from control.params import (
    COMPANION_COMPONENT_ID,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    CommandVerdict,
    OperatorCommand,
    OperatorCommands,
    ParamService,
    ParamSpec,
    ParamTable,
    RTGSource,
    choose_rtg,
    companion_params,
)
from control.rc_knob import KnobReading, KnobStatus
from planner.dt.card import RTGKnob

KNOB = RTGKnob(safe=2.0, efficient=8.0, default=5.0)


def _table() -> ParamTable:
    return ParamTable(companion_params(KNOB, (1.0, 9.0)))


def test_defaults_and_names():
    t = _table()
    assert t.values() == {"FS_RTG": 5.0, "FS_RTG_SRC": 0, "FS_RTG_CHAN": 6, "FS_SPEED_MAX": 1.2}
    assert all(len(n) <= 16 for n in t.specs)
    with pytest.raises(ValueError, match=r"1\.\.16"):
        ParamSpec("FS_A_NAME_TOO_LONG", 0, 0, 1)
    with pytest.raises(ValueError, match="outside"):
        ParamSpec("FS_X", 5, 0, 1)


def test_in_range_values_are_taken():
    t = _table()
    c = t.set("FS_RTG", 8.5)
    assert c.accepted and c.old == 5.0 and t["FS_RTG"] == 8.5
    assert t.set("FS_RTG_CHAN", 18).accepted and t["FS_RTG_CHAN"] == 18
    assert t.set("FS_RTG_SRC", 1.0).accepted and t["FS_RTG_SRC"] == 1 and isinstance(t["FS_RTG_SRC"], int)


@pytest.mark.parametrize("name,value,why", [
    ("FS_RTG", 9.5, "out of [1, 9]"),
    ("FS_RTG", math.nan, "not finite"),
    ("FS_RTG", math.inf, "not finite"),
    ("FS_RTG", "5", "not a number"),
    ("FS_RTG", True, "not a number"),
    ("FS_RTG_CHAN", 0, "out of [1, 18]"),
    ("FS_RTG_CHAN", 19, "out of [1, 18]"),
    ("FS_RTG_CHAN", 2.5, "integer"),
    ("FS_RTG_SRC", 2, "out of [0, 1]"),
    ("FS_SPEED_MAX", 0.0, "out of [0.1, 2]"),
    ("FS_SPEED_MAX", 5.0, "out of [0.1, 2]"),
    ("FS_NOPE", 1.0, "no such parameter"),
])
def test_bad_values_are_refused_with_a_short_reason_and_the_old_value_kept(name, value, why):
    t = _table()
    before = t.values()
    c = t.set(name, value)
    assert not c.accepted and why in c.reason and len(c.reason) <= 50
    assert t.values() == before


def test_the_rtg_comes_from_the_param_or_the_knob():
    t = _table()
    ok = KnobReading(1.0, 0.5, KnobStatus.OK, 1500, 0.02)
    assert choose_rtg(t, KNOB, ok) == choose_rtg(t, KNOB, ok).__class__(1.0, 5.0, RTGSource.PARAM, "param")
    t.set("FS_RTG_SRC", 1)
    c = choose_rtg(t, KNOB, ok)
    assert (c.rtg, c.source, c.reason) == (5.0, RTGSource.RC, "rc")
    stale = KnobReading(2.0, 0.0, KnobStatus.STALE, 1500, 0.9)
    c = choose_rtg(t, KNOB, stale)
    assert (c.rtg, c.reason) == (KNOB.safe, "rc stale")
    assert choose_rtg(t, KNOB, None).rtg == KNOB.safe


class _FakeParamServer:
    def __init__(self):
        self.provided = {}

    async def provide_param_float(self, name, value):
        self.provided[name] = float(value)

    async def provide_param_int(self, name, value):
        assert isinstance(value, int)
        self.provided[name] = value


def test_param_service_restores_a_refused_value_and_says_why():
    server, notes, changes = _FakeParamServer(), [], []

    async def notify(sev, text):
        notes.append((sev, text))

    async def main():
        svc = ParamService(_table(), server, notify, changes.append)
        for name, value in _table().values().items():
            await svc._provide(name, value)
        server.provided["FS_RTG"] = 42.0  # what MAVSDK stored from the PARAM_SET before asking us
        c = await svc.apply("FS_RTG", 42.0)
        assert not c.accepted and server.provided["FS_RTG"] == 5.0
        assert (await svc.apply("FS_RTG_CHAN", 7)).accepted
        assert (await svc.apply("SOMEONE_ELSE", 1)).reason == "not ours"

    asyncio.run(main())
    assert notes == [("warning", "FS_RTG 42 out of [1, 9]")]
    assert [c.name for c in changes] == ["FS_RTG_CHAN"]


class _FakeDirectServer:
    def __init__(self):
        self.sent = []

    async def send_message(self, msg):
        self.sent.append(msg)


def test_operator_commands_are_acked_and_retransmissions_not_run_twice():
    server, calls, notes = _FakeDirectServer(), [], []
    now = [0.0]

    async def handler(req):
        calls.append(req)
        if req.command is OperatorCommand.LAND:
            return CommandVerdict(False, "land refused: not flying")
        return CommandVerdict(True)

    async def notify(sev, text):
        notes.append(text)

    async def main():
        cmds = OperatorCommands(server, handler, notify, clock=lambda: now[0])
        await cmds.handle(31010, 255, 190, {"param1": 1.0})
        await cmds.handle(31010, 255, 190, {"param1": 1.0})  # retransmitted
        now[0] = 2.0
        await cmds.handle(31010, 255, 190, {})
        await cmds.handle(31012, 255, 190, {})

    asyncio.run(main())
    assert [c.command for c in calls] == [OperatorCommand.START, OperatorCommand.START, OperatorCommand.LAND]
    assert calls[0].params[0] == 1.0 and calls[0].sender_system == 255
    acks = [json.loads(m.fields_json) for m in server.sent]
    assert [a["result"] for a in acks] == [MAV_RESULT_ACCEPTED] * 3 + [MAV_RESULT_DENIED]
    assert all(m.message_name == "COMMAND_ACK" and m.target_system_id == 255 and m.target_component_id == 190
               for m in server.sent)
    assert notes == ["land refused: not flying"]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _int_on_wire(v: int) -> float:
    """INT32 params travel bytewise in PARAM_SET's float (PX4's and QGC's convention, which MAVSDK reads)."""
    return struct.unpack("<f", struct.pack("<i", v))[0]


def test_over_mavlink_a_ground_station_sees_params_refusals_and_command_acks():
    """MAVSDK's ParamServer and MavlinkDirectServer on the companion component, driven by a pymavlink GCS."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync
    from mavsdk.asyncio.plugins.param_server import ParamServerAsync
    from pymavlink import mavutil

    port = _free_udp_port()
    got, stop = [], threading.Event()

    def gcs():
        m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        n = 0
        while not stop.is_set():
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if n == 5:
                m.mav.param_set_send(1, COMPANION_COMPONENT_ID, b"FS_RTG", 42.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            if n == 8:
                m.mav.param_set_send(1, COMPANION_COMPONENT_ID, b"FS_RTG_CHAN", _int_on_wire(9),
                                     mavutil.mavlink.MAV_PARAM_TYPE_INT32)
            if n == 11:
                m.mav.command_long_send(1, COMPANION_COMPONENT_ID, 31011, 0, 0, 0, 0, 0, 0, 0, 0)
            while (msg := m.recv_match(blocking=False)) is not None:
                got.append(msg)
            time.sleep(0.05)
            n += 1

    async def main():
        mv = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        try:
            await mv.add_any_connection(f"udpin://127.0.0.1:{port}")
            comp = await mv.server_component_by_type(ComponentType.COMPANION_COMPUTER)
            notes, handled = [], []

            async def notify(sev, text):
                notes.append(text)

            async def handler(req):
                handled.append(req.command)
                return CommandVerdict(True)

            table = _table()
            params = ParamService(table, ParamServerAsync(comp), notify)
            cmds = OperatorCommands(MavlinkDirectServerAsync(comp), handler, notify)
            await params.start()
            await cmds.start()
            th = threading.Thread(target=gcs, daemon=True)
            th.start()
            try:
                for _ in range(160):  # up to 8 s
                    if handled and table["FS_RTG_CHAN"] == 9 and notes:
                        break
                    await asyncio.sleep(0.05)
                await asyncio.sleep(0.3)
            finally:
                stop.set()
                th.join(2.0)
                await params.close()
                await cmds.close()
            return table, notes, handled
        finally:
            mv.destroy()

    table, notes, handled = asyncio.run(main())
    assert handled == [OperatorCommand.ABORT_HOLD]
    assert table["FS_RTG"] == 5.0 and table["FS_RTG_CHAN"] == 9
    assert notes == ["FS_RTG 42 out of [1, 9]"]
    rtg_values = [m.param_value for m in got if m.get_type() == "PARAM_VALUE" and m.param_id == "FS_RTG"]
    assert rtg_values[-1] == 5.0 and 42.0 in rtg_values  # echoed as stored, then put back
    assert all(m.get_srcComponent() == COMPANION_COMPONENT_ID for m in got if m.get_type() == "PARAM_VALUE")
    acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
    assert acks and acks[0].command == 31011 and acks[0].result == 0
