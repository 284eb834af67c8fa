"""The flight recorder's events into a rerun view (``--rerun FILE.rrd`` on ``run``, ``sim`` and ``replay``): the
same calls the MCAP recorder gets (``flightstack.flight_log.FlightLog``), drawn on one timeline that starts at the
first event. rerun's SDK batches and writes on its own thread; what is drawn here is thinned so that the event
loop pays little (the map once per plan step, the path at most every 0.2 s inside the view)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from viz.rerun_view import RerunView

PLAN_SAMPLES = 41
"""Points along each drawn plan."""
CLOUD_EVERY_S = 0.5
CLOUD_POINTS = 5000
"""A depth frame's cloud is drawn at most this often, thinned to this many points (the file stays ~10 MB a
minute; the map shows what the clouds built)."""


def occupied_centres(o_map: np.ndarray, origin_ned_m: np.ndarray, res_m: float) -> np.ndarray:
    """(n, 3) NED centres of the occupied cells of a window."""
    idx = np.argwhere(np.asarray(o_map) > 0)
    return np.asarray(origin_ned_m, float) + (idx + 0.5) * res_m


def plan_points(traj: dict | Any | None) -> np.ndarray | None:
    from planner.trajectory import Trajectory

    if traj is None:
        return None
    plan = Trajectory.from_json(traj) if isinstance(traj, dict) else traj
    return plan.sample(np.linspace(plan.stamp_s, plan.end_s, PLAN_SAMPLES))


class RerunSink:
    def __init__(self, path: str | Path) -> None:
        self.view = RerunView(path)
        self._t0: float | None = None
        self._cloud_t = -float("inf")

    def _t(self, t: float) -> float:
        if self._t0 is None:
            self._t0 = float(t)
        return float(t) - self._t0

    # ---- the recorder's topics --------------------------------------------------------------------------------

    def log(self, topic: str, msg: dict) -> None:
        t = msg.get("t")
        if t is None:
            return
        v, ts = self.view, self._t(t)
        if topic == "/vehicle/state":
            v.log_pose(ts, np.asarray(msg["pos_ned_m"], float))
        elif topic == "/setpoint":
            v.log_setpoint(ts, np.asarray(msg["pos_ned_m"], float), np.asarray(msg["vel_ned_m_s"], float))
        elif topic == "/mode":
            v.log_mode(ts, msg["from"], msg["to"], msg["cause"])
        elif topic == "/planner/step":
            self._step(ts, msg["decision"]["flown"], msg.get("rtg"),
                       msg["decision"]["reason"] if msg["decision"]["gated"] else None)

    def _step(self, ts: float, flown: Any, rtg: float | None, refused: str | None) -> None:
        pts = plan_points(flown)
        if pts is not None:
            self.view.log_plan(ts, pts)
        if rtg is not None:
            self.view.log_rtg(ts, float(rtg))
        if refused is not None:
            self.view.log_gate(ts, refused)

    def cloud(self, t: float, points_ned_m: np.ndarray) -> None:
        ts = self._t(t)
        if ts - self._cloud_t < CLOUD_EVERY_S:
            return
        self._cloud_t = ts
        pts = np.asarray(points_ned_m, float)
        if len(pts) > CLOUD_POINTS:
            pts = pts[np.linspace(0, len(pts) - 1, CLOUD_POINTS).astype(int)]
        self.view.log_cloud(ts, pts)

    def map_window(self, t: float, o_map: np.ndarray, origin_ned_m: np.ndarray, res_m: float) -> None:
        self.view.log_map(self._t(t), occupied_centres(o_map, origin_ned_m, res_m), res_m)

    def pose(self, t: float, pos_ned_m: np.ndarray) -> None:
        self.view.log_pose(self._t(t), np.asarray(pos_ned_m, float))

    def replayed_step(self, t: float, msg: dict, result: Any, decision: Any, o_map: np.ndarray,
                      origin_ned_m: np.ndarray, res_m: float) -> None:
        """A step made again by ``flightstack replay``: the replayed decision and its map window."""
        ts = self._t(t)
        self.view.log_map(ts, occupied_centres(o_map, origin_ned_m, res_m), res_m)
        self._step(ts, decision.flown, msg.get("rtg"), decision.reason if decision.gated else None)

    def close(self) -> None:
        self.view.close()
