"""One flight as a rerun recording (.rrd file): the cloud, the map, the plan, the flown path, the setpoints, the RTG
and the state machine's events, all on one timeline, ``flight_time`` (seconds of the application's clock).

Headless: the view only writes a file (``rerun FILE.rrd`` opens it anywhere). Each view owns its own
``rr.RecordingStream``, never rerun's global one, so two views can live in one process.

Entities (NED metres; ``world`` is marked FRD, which is NED: x north, y east, z down):

==================  ===============  ==========================================================
``world/cloud``     Points3D         the latest depth cloud, at most ``MAX_CLOUD`` points
``world/map``       Boxes3D          occupied voxels (half size ``res_m / 2``), at most ``MAX_MAP``
``world/plan``      LineStrips3D     the planned quintic as the caller sampled it
``world/path``      LineStrips3D     the path flown so far, re-logged at most every ``PATH_EVERY_S``
``world/vehicle``   Points3D         the current position
``world/setpoint``  Points3D         the position setpoint sent to PX4
``setpoint/speed_m_s``, ``planner/rtg``   Scalars
``events/mode``, ``events/gate``          TextLog: mode transitions with their cause, refused plans
``state/mode``      TextDocument     the current mode
==================  ===============  ==========================================================
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

# A flight recorder phones nobody. The project's switch is RERUN_ANALYTICS=0 (the Makefile exports it), set before
# rerun is imported; rerun-sdk 0.46's own binaries obey `rerun analytics disable` (a per-user config) and CI=1.
os.environ["RERUN_ANALYTICS"] = "0"

import rerun as rr
import rerun.blueprint as rrb

TIMELINE = "flight_time"
MAX_CLOUD = 20_000
MAX_MAP = 50_000
PATH_EVERY_S = 0.2
"""The flown path is re-logged whole at most this often (seconds of ``t_s``): each re-log costs the whole strip."""
PATH_MIN_STEP_M = 0.05
"""A pose closer than this to the last kept one adds nothing to the drawn path (hovering would fill it)."""
MAX_PATH = 4_000
"""Past this many kept poses the path drops every other one: a long flight costs a bounded strip per re-log
(≤ 48 kB) instead of one that grows with the flight."""


def _style() -> dict[str, rr.AsComponents]:
    """How each entity is drawn, logged once as static: every row then carries only its data (a row costs less
    to build and to store, and a pose is logged at the telemetry rate)."""
    return {
        "world/cloud": rr.Points3D.from_fields(radii=0.02, colors=(150, 150, 160)),
        "world/map": rr.Boxes3D.from_fields(colors=(214, 140, 60), fill_mode="solid"),
        "world/plan": rr.LineStrips3D.from_fields(radii=0.03, colors=(40, 200, 90)),
        "world/path": rr.LineStrips3D.from_fields(radii=0.04, colors=(60, 140, 255)),
        "world/vehicle": rr.Points3D.from_fields(radii=0.15, colors=(255, 60, 60)),
        "world/setpoint": rr.Points3D.from_fields(radii=0.1, colors=(255, 220, 0)),
    }


def _rows(a: np.ndarray, what: str) -> np.ndarray:
    """``a`` as (N, 3) float32 with every row that holds a NaN or an infinity dropped."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 3), np.float32)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{what} must be (N, 3) NED metres, got shape {arr.shape}")
    return arr[np.isfinite(arr).all(axis=1)].astype(np.float32)


def _thin(a: np.ndarray, limit: int) -> np.ndarray:
    """At most ``limit`` rows, evenly spread over ``a`` (deterministic: the same input gives the same rows)."""
    if len(a) <= limit:
        return a
    return a[np.linspace(0, len(a) - 1, limit).round().astype(np.int64)]


def default_blueprint(time_panel: rrb.TimePanel | None = None, eye: rrb.EyeControls3D | None = None) -> rrb.Blueprint:
    """The layout the viewer opens with: the 3D world beside the RTG, the speed, the mode and the events. A
    script that takes a screenshot passes where the camera looks (``eye``) and how the time panel plays."""
    camera = {} if eye is None else {"eye_controls": eye}  # an older viewer's Spatial3DView may lack the argument
    world = rrb.Spatial3DView(origin="world", name="world (NED)", **camera)
    layout = rrb.Horizontal(
        world,
        rrb.Vertical(
            rrb.TimeSeriesView(origin="planner", name="RTG"),
            rrb.TimeSeriesView(origin="setpoint", name="setpoint speed (m/s)"),
            rrb.TextDocumentView(origin="state", name="mode"),
            rrb.TextLogView(origin="events", name="events"),
            row_shares=[2, 2, 1, 3],
        ),
        column_shares=[3, 2],
    )
    parts = (layout,) if time_panel is None else (layout, time_panel)
    return rrb.Blueprint(*parts, collapse_panels=True)


class RerunView:
    """One flight written to one .rrd file. Every ``log_*`` takes the application's clock ``t_s`` (seconds since
    start) first; after :meth:`close` they do nothing. Arrays are NED metres; rows with NaN are dropped, and an
    array left empty logs nothing (the viewer keeps showing the last one)."""

    def __init__(self, path: str | Path, app_id: str = "flightstack"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rec: rr.RecordingStream | None = rr.RecordingStream(app_id)
        self._rec.save(self.path, default_blueprint=default_blueprint())
        self._rec.log("world", rr.ViewCoordinates.FRD, static=True)  # FRD on a world frame is NED
        for entity, style in _style().items():
            self._rec.log(entity, style, static=True)
        self._path = np.empty((256, 3), np.float32)
        self._n_path = 0
        self._path_logged_s: float | None = None
        self._path_dirty = False
        """The path holds poses that no logged strip has yet."""
        self._pose_s = 0.0

    @property
    def closed(self) -> bool:
        return self._rec is None

    def _at(self, t_s: float) -> rr.RecordingStream:
        """The open stream with its clock at ``t_s`` (callers have checked it is open)."""
        self._rec.set_time(TIMELINE, duration=float(t_s))
        return self._rec

    def log_cloud(self, t_s: float, points_ned_m: np.ndarray) -> None:
        """The depth cloud in the world frame, thinned to ``MAX_CLOUD`` points."""
        if self._rec is None:
            return
        pts = _thin(_rows(points_ned_m, "points_ned_m"), MAX_CLOUD)
        if len(pts):
            self._at(t_s).log("world/cloud", rr.Points3D(pts))

    def log_map(self, t_s: float, occupied_centres_ned_m: np.ndarray, res_m: float = 0.1) -> None:
        """Occupied voxels by their centres (``VoxelMap.occupied_centers()``), cubes of ``res_m``."""
        if self._rec is None:
            return
        centres = _thin(_rows(occupied_centres_ned_m, "occupied_centres_ned_m"), MAX_MAP)
        if len(centres):
            half = np.full((1, 3), res_m / 2.0, np.float32)
            self._at(t_s).log("world/map", rr.Boxes3D(centers=centres, half_sizes=half))

    def log_plan(self, t_s: float, points_ned_m: np.ndarray) -> None:
        """The planned trajectory, as points the caller sampled along it."""
        if self._rec is None:
            return
        pts = _rows(points_ned_m, "points_ned_m")
        if len(pts) >= 2:
            self._at(t_s).log("world/plan", rr.LineStrips3D([pts]))

    def log_pose(self, t_s: float, pos_ned_m: np.ndarray) -> None:
        """The vehicle's position: ``world/vehicle`` now, and one more pose on the flown path ``world/path``."""
        if self._rec is None:
            return
        pos = _rows(pos_ned_m, "pos_ned_m")
        if len(pos) != 1:
            return
        rec = self._at(t_s)
        rec.log("world/vehicle", rr.Points3D(pos))
        self._pose_s = float(t_s)
        n = self._n_path
        if n == 0 or np.linalg.norm(pos[0] - self._path[n - 1]) >= PATH_MIN_STEP_M:
            if n == MAX_PATH:  # every other pose, the newest kept
                kept = self._path[n - 1::-2][::-1].copy()
                n = len(kept)
                self._path[:n] = kept
            elif n == len(self._path):
                self._path = np.concatenate([self._path, np.empty_like(self._path)])
            self._path[n] = pos[0]
            self._n_path = n + 1
            self._path_dirty = True
        if self._path_dirty and (self._path_logged_s is None or t_s - self._path_logged_s >= PATH_EVERY_S):
            self._log_path(t_s)

    def _log_path(self, t_s: float) -> None:
        if self._n_path >= 2:
            self._at(t_s).log("world/path", rr.LineStrips3D([self._path[:self._n_path]]))
            self._path_logged_s = float(t_s)
            self._path_dirty = False

    def log_setpoint(self, t_s: float, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray) -> None:
        """The setpoint sent to PX4: its position in the world and its speed as a scalar."""
        if self._rec is None:
            return
        pos, vel = _rows(pos_ned_m, "pos_ned_m"), _rows(vel_ned_m_s, "vel_ned_m_s")
        rec = self._at(t_s)
        if len(pos) == 1:
            rec.log("world/setpoint", rr.Points3D(pos))
        if len(vel) == 1:
            rec.log("setpoint/speed_m_s", rr.Scalars(float(np.linalg.norm(vel[0]))))

    def log_rtg(self, t_s: float, rtg: float) -> None:
        """The return-to-go the planner was conditioned on."""
        if self._rec is None or not np.isfinite(rtg):
            return
        self._at(t_s).log("planner/rtg", rr.Scalars(float(rtg)))

    def log_mode(self, t_s: float, src: str, dst: str, cause: str) -> None:
        """A state-machine transition: an event line, and ``state/mode`` shows ``dst`` from now on."""
        if self._rec is None:
            return
        rec = self._at(t_s)
        text = f"{src} -> {dst}: {cause}" if cause else f"{src} -> {dst}"
        rec.log("events/mode", rr.TextLog(text, level=rr.TextLogLevel.INFO))
        rec.log("state/mode", rr.TextDocument(dst))

    def log_gate(self, t_s: float, reason: str | None) -> None:
        """The safety gate's verdict on a plan: a refusal (``reason``) is an event; a pass (None) logs nothing."""
        if self._rec is None or reason is None:
            return
        self._at(t_s).log("events/gate", rr.TextLog(f"plan refused: {reason}", level=rr.TextLogLevel.WARN))

    def close(self) -> None:
        """Log the rest of the path, flush and finish the file. Idempotent."""
        if self._rec is None:
            return
        if self._path_dirty:
            self._log_path(self._pose_s)
        rec, self._rec = self._rec, None
        rec.flush()
        rec.disconnect()  # closes the file sink: the footer is written and the file is complete

    def __enter__(self) -> RerunView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
