"""The companion's parameters and operator commands for QGroundControl.

Parameters (PX4 style, ≤ 16 chars) are served by MAVSDK's ParamServer on the onboard-computer server component
(MAVLink component 191, MAV_COMP_ID_ONBOARD_COMPUTER): QGC lists them under that component. MAVSDK's ParamServer
cannot refuse a PARAM_SET — it stores the value and echoes it before telling us — so a refused value is put back
(provide_param_* with the old value, which MAVSDK echoes as a fresh PARAM_VALUE) and the reason goes out as a
STATUSTEXT for QGC to show.

Operator commands MAV_CMD_USER_1..3 (start / abort-hold / land), addressed to the companion's component, arrive
through MAVSDK's MavlinkDirectServer ``subscribe_command`` (while subscribed MAVSDK does not ack them itself) and
are answered with a COMMAND_ACK. ``config/qgc_custom_actions.json`` puts them on QGC's Fly View.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import struct
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

from mavsdk.plugins.mavlink_direct_server import MavlinkMessage

from control.rc_knob import KnobReading, KnobStatus, knob_to_rtg
from core.aio import cancel_all
from planner.dt.card import RTGKnob

log = logging.getLogger(__name__)

COMPANION_COMPONENT_ID = 191
"""MAV_COMP_ID_ONBOARD_COMPUTER: where MAVSDK 4's COMPANION_COMPUTER server component answers."""
NAME_MAX = 16
"""MAVLink's param_id length."""
MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32 = 6, 9


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    min: float
    max: float
    integer: bool = False
    """An INT32 parameter (else REAL32)."""
    unit: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= NAME_MAX or not self.name.isascii():
            raise ValueError(f"param {self.name!r}: names are 1..{NAME_MAX} ASCII characters")
        if not self.min <= self.default <= self.max:
            raise ValueError(f"param {self.name}: default {self.default} outside [{self.min}, {self.max}]")


@dataclass(frozen=True)
class ParamChange:
    """The verdict on one PARAM_SET."""

    name: str
    accepted: bool
    value: float
    """The value the table holds now (the new one, or the old one kept)."""
    old: float
    reason: str = ""
    """Why it was refused, short enough for a STATUSTEXT (≤ 50 chars)."""


class ParamTable:
    """The pure core: typed, bounded parameters; a bad value is refused with a reason and the old one kept."""

    def __init__(self, specs: Sequence[ParamSpec]) -> None:
        self.specs = {s.name: s for s in specs}
        if len(self.specs) != len(specs):
            raise ValueError("duplicate parameter names")
        self._values: dict[str, float] = {s.name: (int(s.default) if s.integer else float(s.default)) for s in specs}

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def values(self) -> dict[str, float]:
        return dict(self._values)

    def set(self, name: str, value: Any) -> ParamChange:
        spec = self.specs.get(name)
        if spec is None:
            return ParamChange(name, False, math.nan, math.nan, f"{name[:20]}: no such parameter")
        old = self._values[name]
        reason = _check(spec, value)
        if reason:
            return ParamChange(name, False, old, old, reason)
        new = round(float(value)) if spec.integer else float(value)
        self._values[name] = new
        return ParamChange(name, True, new, old)


def _f32(v: float) -> float:
    """``v`` as a REAL32 parameter holds it."""
    return struct.unpack("<f", struct.pack("<f", float(v)))[0] if math.isfinite(v) else v


def _check(spec: ParamSpec, value: Any) -> str:
    """Empty if ``value`` may be set, else the reason (≤ 50 chars for a STATUSTEXT)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{spec.name}: not a number"
    v = float(value)
    if not math.isfinite(v):
        return f"{spec.name}: {v} refused (not finite)"
    if spec.integer and v != round(v):
        return f"{spec.name}: {v:g} refused (integer)"
    if not spec.min <= v <= spec.max:
        return f"{spec.name} {v:g} out of [{spec.min:g}, {spec.max:g}]"
    return ""


class RTGSource(int, Enum):
    PARAM = 0
    RC = 1


def companion_params(knob: RTGKnob, rtg_range: tuple[float, float], speed_default_m_s: float = 1.2,
                     speed_limit_m_s: float = 2.0) -> list[ParamSpec]:
    """The companion's parameters, the RTG bounded by the model card's range (``ModelCard.rtg_range``) and
    defaulting to its knob's default."""
    lo, hi = sorted(float(x) for x in rtg_range)
    return [
        ParamSpec("FS_RTG", min(max(knob.default, lo), hi), lo, hi, unit="",
                  description="Return-to-go the planner is conditioned on (FS_RTG_SRC 0)"),
        ParamSpec("FS_RTG_SRC", RTGSource.PARAM, 0, 1, integer=True,
                  description="Where the RTG comes from: 0 = FS_RTG, 1 = the RC knob"),
        ParamSpec("FS_RTG_CHAN", 6, 1, 18, integer=True, description="RC channel of the RTG knob"),
        ParamSpec("FS_SPEED_MAX", min(speed_default_m_s, speed_limit_m_s), 0.1, speed_limit_m_s, unit="m/s",
                  description="Most speed the planner may command"),
    ]


@dataclass(frozen=True)
class RTGChoice:
    stamp_s: float
    rtg: float
    source: RTGSource
    reason: str
    """Why this RTG: "param", "rc", or why the RC knob read safe ("rc stale", ...)."""


def choose_rtg(params: ParamTable, knob: RTGKnob, reading: KnobReading | None) -> RTGChoice:
    """The RTG now: FS_RTG, or the RC knob mapped through the card's knob (its safe end when RC is not OK)."""
    if int(params["FS_RTG_SRC"]) != RTGSource.RC:
        stamp = reading.stamp_s if reading is not None else math.nan
        return RTGChoice(stamp, float(params["FS_RTG"]), RTGSource.PARAM, "param")
    if reading is None:
        return RTGChoice(math.nan, knob.safe, RTGSource.RC, "rc never read")
    why = "rc" if reading.status is KnobStatus.OK else f"rc {reading.status.value}"
    return RTGChoice(reading.stamp_s, knob_to_rtg(knob, reading.position), RTGSource.RC, why)


Notify = Callable[[str, str], Awaitable[None]]
"""``notify(severity, text)``: a STATUSTEXT to the ground station; severity "info" | "warning" | "error"."""


class ParamService:
    """The MAVSDK adapter: provides the table through a ``ParamServerAsync``, watches changes, refuses bad ones.

    ``direct_server`` (a ``MavlinkDirectServerAsync`` on the same component), when given, also watches the raw
    PARAM_SETs: MAVSDK's ParamServer drops one of the wrong type (REAL32 for an INT32 parameter) without a word,
    which QGC would see as a timeout; it is answered as any refusal, the value re-announced and the reason said."""

    def __init__(self, table: ParamTable, param_server: Any, notify: Notify,
                 on_change: Callable[[ParamChange], None] | None = None, direct_server: Any = None) -> None:
        self.table, self._server, self._notify, self._on_change = table, param_server, notify, on_change
        self._direct = direct_server
        self._tasks: list[asyncio.Task] = []

    async def start(self) -> None:
        """Provide every parameter, then follow PARAM_SETs (idempotent)."""
        if self._tasks:
            return
        for name, value in self.table.values().items():
            await self._provide(name, value)
        self._tasks = [asyncio.create_task(self._follow(self._server.subscribe_changed_param_float()),
                                           name="params-float"),
                       asyncio.create_task(self._follow(self._server.subscribe_changed_param_int()),
                                           name="params-int")]
        if self._direct is not None:
            self._tasks.append(asyncio.create_task(self._refuse_wrong_types(self._direct.subscribe_message(
                "PARAM_SET")), name="params-types"))

    async def close(self) -> None:
        tasks, self._tasks = self._tasks, []
        await cancel_all(tasks)

    async def _provide(self, name: str, value: float) -> None:
        if self.table.specs[name].integer:
            await self._server.provide_param_int(name, int(value))
        else:
            await self._server.provide_param_float(name, float(value))

    async def _follow(self, changes: Any) -> None:
        async for p in changes:
            try:
                await self.apply(p.name, p.value)
            except Exception:  # one bad PARAM_SET must not end the subscription
                log.exception("param %s: handling the change failed", p.name)

    async def _refuse_wrong_types(self, sets: Any) -> None:
        async for msg in sets:
            try:
                f = json.loads(msg.fields_json)
                spec = self.table.specs.get(str(f.get("param_id", "")).rstrip("\x00"))
                if spec is None or int(f.get("target_component", -1)) != COMPANION_COMPONENT_ID:
                    continue
                want = MAV_PARAM_TYPE_INT32 if spec.integer else MAV_PARAM_TYPE_REAL32
                if int(f.get("param_type", want)) != want:
                    log.warning("param refused: %s sent as type %s", spec.name, f.get("param_type"))
                    await self._provide(spec.name, self.table[spec.name])
                    await self._notify("warning", f"{spec.name}: refused (not {'INT32' if spec.integer else 'REAL32'})")
            except Exception:  # one odd PARAM_SET must not end the watch
                log.exception("param type watch: %r", msg)

    async def apply(self, name: str, value: float) -> ParamChange:
        """Judge one change the server already stored: keep it, or put the old value back and say why."""
        if name not in self.table.specs:
            return ParamChange(name, False, math.nan, math.nan, "not ours")
        if _f32(value) == _f32(self.table[name]):  # our own provide (a restore) echoes back through the subscription
            return ParamChange(name, True, value, value)
        change = self.table.set(name, value)
        if change.accepted:
            log.info("param %s: %s -> %s", name, change.old, change.value)
            if self._on_change is not None:
                self._on_change(change)
        else:
            log.warning("param refused: %s", change.reason)
            await self._provide(name, change.value)
            await self._notify("warning", change.reason[:50])
        return change


class OperatorCommand(str, Enum):
    START = "start"
    ABORT_HOLD = "abort_hold"
    LAND = "land"


MAV_CMD_USER = {31010: OperatorCommand.START, 31011: OperatorCommand.ABORT_HOLD, 31012: OperatorCommand.LAND}
"""MAV_CMD_USER_1..3 and what they ask of the companion."""
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED, MAV_RESULT_FAILED = 0, 1, 2, 4


@dataclass(frozen=True)
class CommandRequest:
    stamp_s: float
    command: OperatorCommand
    sender_system: int
    sender_component: int
    params: tuple[float, ...]
    """param1..param7 as sent."""


@dataclass(frozen=True)
class CommandVerdict:
    accepted: bool
    reason: str = ""
    """Why refused (sent as a STATUSTEXT); ≤ 50 chars."""


CommandHandler = Callable[[CommandRequest], Awaitable[CommandVerdict]]


def _command_param(value: Any) -> float:
    """One COMMAND_LONG param from MAVSDK's ``fields_json``: NaN and ±inf arrive as null (JSON has neither)."""
    return math.nan if value is None else float(value)


class OperatorCommands:
    """The MAVSDK adapter for MAV_CMD_USER_1..3: one ``subscribe_command`` per command on a
    ``MavlinkDirectServerAsync``, the handler's verdict acked to the sender. A retransmission (same command, same
    sender, same params within ``repeat_s``, as when an ack was lost) is acked again without calling the handler
    twice."""

    def __init__(self, direct_server: Any, handler: CommandHandler, notify: Notify,
                 clock: Callable[[], float] = time.monotonic, repeat_s: float = 1.0) -> None:
        self._server, self._handler, self._notify, self._clock = direct_server, handler, notify, clock
        self._repeat_s = repeat_s
        self._last: dict[tuple[int, int, int], tuple[float, tuple[Any, ...], CommandVerdict]] = {}
        self._tasks: list[asyncio.Task] = []

    async def start(self) -> None:
        if not self._tasks:
            self._tasks = [asyncio.create_task(self._follow(cmd_id), name=f"operator-cmd-{cmd_id}")
                           for cmd_id in MAV_CMD_USER]

    async def close(self) -> None:
        tasks, self._tasks = self._tasks, []
        await cancel_all(tasks)

    async def _follow(self, cmd_id: int) -> None:
        async for msg in self._server.subscribe_command(cmd_id):
            try:
                await self.handle(cmd_id, msg.system_id, msg.component_id, json.loads(msg.fields_json))
            except Exception:  # a failed command must not end the subscription
                log.exception("operator command %d failed", cmd_id)

    async def handle(self, cmd_id: int, sender_system: int, sender_component: int, fields: dict) -> CommandVerdict:
        now = self._clock()
        key = (cmd_id, sender_system, sender_component)
        raw = tuple(fields.get(f"param{i}", 0.0) for i in range(1, 8))  # as sent: a NaN is None, equal to itself
        seen = self._last.get(key)
        if seen is not None and now - seen[0] < self._repeat_s and seen[1] == raw:
            verdict = seen[2]
        else:
            req = CommandRequest(now, MAV_CMD_USER[cmd_id], sender_system, sender_component,
                                 tuple(_command_param(v) for v in raw))
            try:
                verdict = await self._handler(req)
            except Exception as exc:
                log.exception("operator command %s: handler failed", req.command.value)
                verdict = CommandVerdict(False, f"{req.command.value} failed: {exc}"[:50])
            self._last[key] = (now, raw, verdict)
            if not verdict.accepted:
                await self._notify("warning", verdict.reason[:50] or f"{req.command.value} refused")
        await self._ack(cmd_id, sender_system, sender_component,
                        MAV_RESULT_ACCEPTED if verdict.accepted else MAV_RESULT_DENIED)
        return verdict

    async def _ack(self, cmd_id: int, system: int, component: int, result: int) -> None:
        fields = {"command": cmd_id, "result": result, "progress": 0, "result_param2": 0,
                  "target_system": system, "target_component": component}
        await self._server.send_message(MavlinkMessage(message_name="COMMAND_ACK", system_id=0, component_id=0,
                                                       target_system_id=system, target_component_id=component,
                                                       fields_json=json.dumps(fields)))
