"""The flight application's ground station and RC: the RTG it flies, the companion's parameters and the operator's
commands (mixed into ``flightstack.app.FlightApp``)."""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any

from control.params import (
    CommandRequest,
    CommandVerdict,
    OperatorCommand,
    OperatorCommands,
    ParamChange,
    ParamService,
    ParamTable,
    RTGSource,
    choose_rtg,
    companion_params,
)
from control.rc_knob import follow_rc_channels
from flightstack.app_state import Mode

log = logging.getLogger("flightstack")


class GroundStationMixin:
    """QGroundControl and the RC knob, for :class:`flightstack.app.FlightApp` (its state lives there)."""

    def _apply_rtg(self, now: float) -> None:
        set_rtg = getattr(self._planner, "set_rtg", None)
        if set_rtg is None or self.params is None:
            return
        reading = self.knob.read(now)
        choice = choose_rtg(self.params, self._card_knob(), reading)
        if not self.report.rtg or abs(self.report.rtg[-1][1] - round(float(choice.rtg), 4)) > 1e-6:
            rtg = set_rtg(choice.rtg)
            self.report.rtg.append((round(self.now_s(), 3), round(float(rtg), 4), choice.reason))
        self.flog.rc(now, reading.pulse_us, reading.status.value == "ok", self.report.rtg[-1][1], choice.reason)

    def _card_knob(self) -> Any:
        return self._planner.knob  # the DT's card knob (only a DT has set_rtg)

    # ---- ground station and RC --------------------------------------------------------------------------------

    async def _ground_station(self) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync
        from mavsdk.asyncio.plugins.param_server import ParamServerAsync

        cfg = self.cfg
        knob = getattr(self._planner, "knob", None)
        if knob is not None:
            lo, hi = sorted((knob.safe, knob.efficient))
            rtg_knob = knob
        else:  # an expert reads no RTG; the parameters still exist so that QGC shows the same set
            from planner.dt.card import RTGKnob

            rtg_knob, lo, hi = RTGKnob(0.0, 0.0, 0.0), 0.0, 0.0
        specs = companion_params(rtg_knob, (lo, hi), cfg.planner.speed_max_m_s, 2.0)
        self.params = ParamTable(specs)
        if cfg.planner.rtg is not None and knob is not None:
            self.params.set("FS_RTG", min(max(cfg.planner.rtg, lo), hi))
        self.params.set("FS_RTG_SRC", int(RTGSource.RC if cfg.planner.rtg_source == "rc" else RTGSource.PARAM))
        self.params.set("FS_RTG_CHAN", cfg.rc.channel)
        comp = await self.link.server_component()
        direct = MavlinkDirectServerAsync(comp)
        params = ParamService(self.params, ParamServerAsync(comp), self._say, self._on_param, direct)
        commands = OperatorCommands(direct, self._on_command, self._say, self.clock)
        await params.start()
        await commands.start()
        self._services += [params, commands]
        self._spawn(follow_rc_channels(self.link.mavlink_direct, self.knob, self.clock,
                                       lambda r: self.rc_reading.put(r, r.stamp_s)), "rc-knob")

    def _on_param(self, change: ParamChange) -> None:
        if change.accepted:
            self.flog.param(self.clock(), change.name, change.value)
        if change.name == "FS_RTG_CHAN":
            self.knob.set_channel(int(change.value))
        elif change.name == "FS_SPEED_MAX":
            self.gate.cfg = dataclasses.replace(self.gate.cfg, max_speed_m_s=min(self.cfg.gate.max_speed_m_s,
                                                                                 float(change.value)))
        if change.name in ("FS_RTG", "FS_RTG_SRC") and self.streamer is not None:
            self._apply_rtg(self.clock())  # at once, not only at the next plan step

    async def _on_command(self, req: CommandRequest) -> CommandVerdict:
        verdict = await self._command_verdict(req)
        self.flog.command(self.clock(), req.command.value, {"params": list(req.params), "system": req.sender_system},
                          "accepted" if verdict.accepted else f"refused: {verdict.reason}")
        return verdict

    async def _command_verdict(self, req: CommandRequest) -> CommandVerdict:
        if req.sender_system not in self.cfg.link.gcs_system_ids:  # forwarding puts every peer's traffic here
            return CommandVerdict(False, f"{req.command.value} from system {req.sender_system} ignored")
        if req.command is OperatorCommand.START:
            if self.mode is not Mode.READY and not (self.mode is Mode.DONE and not self.cfg.mission.exit_when_done):
                return CommandVerdict(False, f"start refused: {self.mode.value}")
            lat, lon = req.params[4], req.params[5]
            if not ((lat == 0 and lon == 0) or (math.isnan(lat) and math.isnan(lon))):  # 0/0 or NaN/NaN: none
                if not (abs(lat) <= 90 and abs(lon) <= 180):  # NaN fails too
                    return CommandVerdict(False, f"start refused: bad goal lat/lon {lat:g}, {lon:g}"[:50])
                self.goal_ned = self._goal_from(lat, lon, self.link.snapshot().home)
            if self.goal_ned is None:
                return CommandVerdict(False, "start refused: no goal (param5/6 lat/lon)")
            self._start_asked.set()
            return CommandVerdict(True)
        if req.command is OperatorCommand.ABORT_HOLD:
            if self.mode is not Mode.PLANNING and not self._held:
                return CommandVerdict(False, f"abort: nothing to abort in {self.mode.value}")
            self._abort = True
            self.streamer.hold_at_reference()
            return CommandVerdict(True)
        if req.command is OperatorCommand.LAND:
            if self.mode not in (Mode.PLANNING, Mode.HOLD):
                return CommandVerdict(False, f"land refused: {self.mode.value}")
            self._land = True
            return CommandVerdict(True)
        return CommandVerdict(False, "unknown command")
