"""What the flight application tells its recorders: one call per event, fanned out to the MCAP flight recorder
(``recorder.writer.Recorder``) and a rerun view (``viz.rerun_sink.RerunSink``), either or both or none.

Each method builds the recorded message once (``recorder.topics`` says its fields) from values the application
already has; the sinks must never block or raise into the application (the recorder queues for its own thread,
and stops itself with a status text on an I/O error). A message is stamped ``t`` on the application's clock.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from planner.trajectory import Trajectory

log = logging.getLogger("flightstack")


def traj_json(plan: Trajectory | None) -> dict | None:
    return None if plan is None else plan.to_json()


def vec(v: Any) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=float).reshape(-1)]


class FlightLog:
    """The application's recorders; ``FlightLog()`` with none records nothing (every call returns at once)."""

    def __init__(self, *sinks: Any) -> None:
        self.sinks = [s for s in sinks if s is not None]
        self.failures = 0
        """Sink calls that raised (logged once each kind; the flight goes on)."""

    @property
    def active(self) -> bool:
        return bool(self.sinks)

    def _emit(self, topic: str, msg: dict) -> None:
        for sink in self.sinks:
            try:
                sink.log(topic, msg)
            except Exception as exc:  # a recorder's fault must not become the flight's
                self.failures += 1
                if self.failures == 1:
                    log.error("recorder: %s on %s: %s", type(exc).__name__, topic, exc)

    def config(self, t: float, onboard: dict, perception: dict | None, planners: dict | None, model: dict | None,
               version: str) -> None:
        self._emit("/config", {"t": t, "onboard": onboard, "perception": perception, "planners": planners,
                               "model": model, "version": version})

    def mode(self, t: float, t_s: float, src: str, dst: str, cause: str) -> None:
        self._emit("/mode", {"t": t, "t_s": t_s, "from": src, "to": dst, "cause": cause})

    def state(self, t: float, s: Any) -> None:
        if not self.sinks:
            return
        self._emit("/vehicle/state", {
            "t": t, "pos_stamp_s": s.pos_stamp_s, "pos_ned_m": vec(s.pos_ned_m), "vel_ned_m_s": vec(s.vel_ned_m_s),
            "acc_ned_m_s2": vec(s.acc_ned_m_s2), "yaw_rad": s.yaw_rad, "flight_mode": s.flight_mode,
            "armed": bool(s.armed), "landed_state": s.landed_state, "fix": getattr(s.fix, "value", str(s.fix))})

    def fused(self, t: float, seq: int, frame: Any, pose: Any, units: np.ndarray | None, layout: str,
              stride_px: int, points_ned_m: np.ndarray | None = None) -> None:
        """One depth frame fused into the map (on the map thread): its pixels as the cloud used them, where."""
        if not self.sinks:
            return
        k = frame.intrinsics
        self._emit("/map/fused", {
            "t": t, "seq": seq, "stamp_s": frame.stamp_s, "frame_index": int(frame.frame_index),
            "pose": {"pos_ned_m": vec(pose.pos_ned_m), "q_ned_frd": vec(pose.q_ned_frd)},
            "depth_scale_m": float(frame.depth_scale_m),
            "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
            "layout": layout, "shape": [] if units is None else list(units.shape), "stride_px": stride_px})
        for sink in self.sinks:
            try:
                if units is not None and hasattr(sink, "log_depth"):
                    sink.log_depth(t, seq, units)
                if points_ned_m is not None and hasattr(sink, "cloud"):
                    sink.cloud(t, points_ned_m)
            except Exception as exc:
                self.failures += 1
                if self.failures == 1:
                    log.error("recorder: %s on a depth frame: %s", type(exc).__name__, exc)

    def step(self, t: float, msg: dict) -> None:
        """One plan step (``/planner/step``; the caller builds it: see :func:`step_message`)."""
        self._emit("/planner/step", msg)

    def map_window(self, t: float, o_map: np.ndarray, origin_ned_m: np.ndarray, res_m: float) -> None:
        """The planner's map window (rerun only: the recording rebuilds it from the frames)."""
        for sink in self.sinks:
            if hasattr(sink, "map_window"):
                try:
                    sink.map_window(t, o_map, origin_ned_m, res_m)
                except Exception:
                    self.failures += 1

    def setpoint(self, t: float, sp: Any) -> None:
        if not self.sinks:
            return
        self._emit("/setpoint", {"t": t, "pos_ned_m": vec(sp.pos_ned_m), "vel_ned_m_s": vec(sp.vel_ned_m_s),
                                 "acc_ned_m_s2": vec(sp.acc_ned_m_s2), "yaw_rad": float(sp.yaw_rad),
                                 "planner": sp.planner})

    def watchdog(self, t: float, v: Any) -> None:
        self._emit("/safety/watchdog", {"t": t, "name": v.name, "age_s": v.age_s, "max_age_s": v.max_age_s,
                                        "action": v.action, "new": bool(v.new)})

    def geofence(self, t: float, home_ned_m: np.ndarray, config: dict) -> None:
        self._emit("/safety/geofence", {"t": t, "home_ned_m": vec(home_ned_m), "config": config})

    def rc(self, t: float, pulse_us: float | None, valid: bool, rtg: float | None, source: str) -> None:
        self._emit("/rc", {"t": t, "pulse_us": pulse_us, "valid": bool(valid), "rtg": rtg, "source": source})

    def command(self, t: float, command: str, params: dict, result: str) -> None:
        self._emit("/gcs/command", {"t": t, "command": command, "params": params, "result": result})

    def param(self, t: float, name: str, value: float) -> None:
        self._emit("/gcs/param", {"t": t, "name": name, "value": float(value)})

    def close(self) -> list[Any]:
        """Close every sink; what each close returned (the recorder's stats)."""
        out = []
        for sink in self.sinks:
            try:
                out.append(sink.close())
            except Exception as exc:
                log.error("recorder: closing %s: %s", type(sink).__name__, exc)
        self.sinks = []
        return out


def step_message(t: float, step: int, frames_fused: int, s_pos: np.ndarray, yaw_rad: float, ref: tuple,
                 goal_ned_m: np.ndarray, rtg: float | None, held: bool, current: Trajectory, result: Any,
                 decision: Any, latency_ms: float) -> dict:
    """The ``/planner/step`` message: every input the step's plan came from, the planner's answer, what flew."""
    return {
        "t": t, "step": step, "frames_fused": frames_fused, "pos_ned_m": vec(s_pos), "yaw_rad": float(yaw_rad),
        "ref_pos_ned_m": vec(ref[0]), "ref_vel_ned_m_s": vec(ref[1]), "ref_acc_ned_m_s2": vec(ref[2]),
        "goal_ned_m": vec(goal_ned_m), "rtg": None if rtg is None else float(rtg), "held": bool(held),
        "current": traj_json(current),
        "result": {"planner": result.planner, "reasons": list(result.reasons), "plan": traj_json(result.trajectory),
                   "meta": {"source": result.source, "guided": result.guided, "timings_ms": dict(result.timings_ms)}},
        "decision": {"flown": traj_json(decision.flown), "new": decision.new is not None, "gated": decision.gated,
                     "reason": decision.reason},
        "latency_ms": float(latency_ms)}
