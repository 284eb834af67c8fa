"""The flight application's side of the flight recorder: what it records once at the start (the resolved config
and the model's digests), each depth frame fused into the map, and what it does when a recorder fails."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from typing import Any

import numpy as np

from flightstack import __version__
from flightstack.onboard_config import repo_path

log = logging.getLogger("flightstack")


def as_json(obj: Any) -> Any:
    """A dataclass (or anything nested in one) as JSON-able values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: as_json(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): as_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [as_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


class RecordingMixin:
    """What :class:`flightstack.app.FlightApp` records beyond its events (its state lives there)."""

    def _record_config(self) -> None:
        if not self.flog.active:
            return
        cfg, model = self.cfg, None
        planners = None
        with contextlib.suppress(Exception):
            from planner.registry import load_planners_config

            planners = as_json(load_planners_config(repo_path(cfg.planner.planners_config)))
        if cfg.planner.planner == "dt":
            model = {"dir": cfg.planner.model, "sha256": self._model_hashes}
        perception = as_json(self._perception) if getattr(self, "_perception", None) is not None else None
        self.flog.config(self.clock(), as_json(cfg), perception, planners, model, __version__)

    def _on_fused(self, seq: int, frame: Any, pose: Any, cloud: Any) -> None:
        """On the map thread: the frame's pixels as the cloud used them (the strided ones, unless the open3d
        backend reads them all), so that a replay rebuilds the same map."""
        rcfg = self.record_cfg
        to_cloud = self.map.to_cloud
        stride = int(to_cloud.cfg.stride_px)
        units, layout = None, "off"
        if rcfg.depth != "off":
            if rcfg.depth == "sampled" and to_cloud.cfg.backend != "open3d":
                grid = to_cloud.grid(frame.intrinsics)
                units, layout = frame.depth[::grid.stride_px, ::grid.stride_px], "sampled"
            else:
                units, layout, stride = frame.depth, "full", 1
        self.flog.fused(self.clock(), seq, frame, pose, units, layout, stride, cloud.points_ned_m)

    def _recorder_failed(self, text: str) -> None:
        """From the recorder's thread: the recording stopped (disk full, I/O error, the size cap); the flight goes
        on and the ground station hears of it."""
        log.error("%s", text)
        self.report.recorder_errors.append(text)
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(lambda: self._spawn(self._say("warning", text), "recorder-text", False))

    def _rtg_now(self) -> float | None:
        return getattr(self._planner, "rtg", None) if hasattr(self._planner, "set_rtg") else None
