"""The trajectory message every planner emits: a chain of quintic segments starting at a stamp."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner import quintic


@dataclass(frozen=True, eq=False)
class Segment:
    """One quintic piece: coefficients (3, 6) per NED axis, valid for τ in [0, duration_s]."""

    coeffs: np.ndarray
    duration_s: float


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A piecewise-quintic reference in local NED. After its end it holds the final position at rest."""

    stamp_s: float
    """Time (stack clock, s) at which the first segment starts."""
    segments: tuple[Segment, ...]
    planner: str = ""
    """Name of the planner that made it (for logs and recordings)."""

    @staticmethod
    def single(stamp_s: float, coeffs: np.ndarray, duration_s: float, planner: str = "") -> Trajectory:
        return Trajectory(stamp_s, (Segment(np.asarray(coeffs, float), float(duration_s)),), planner)

    @staticmethod
    def hold(stamp_s: float, pos_ned_m: np.ndarray, planner: str = "hold") -> Trajectory:
        """Stay at ``pos_ned_m`` at rest."""
        c = np.zeros((3, 6))
        c[:, 0] = pos_ned_m
        return Trajectory.single(stamp_s, c, 1.0, planner)

    def to_json(self) -> dict:
        """The trajectory as JSON-able lists (recordings: ``recorder.topics``'s traj)."""
        return {"stamp_s": float(self.stamp_s), "planner": self.planner,
                "segments": [{"duration_s": float(s.duration_s), "coeffs": np.asarray(s.coeffs, float).tolist()}
                             for s in self.segments]}

    @staticmethod
    def from_json(d: dict) -> Trajectory:
        """What :meth:`to_json` wrote (JSON's null in a coefficient reads back as NaN)."""
        segs = tuple(Segment(np.array(s["coeffs"], dtype=float).reshape(3, 6), float(s["duration_s"]))
                     for s in d["segments"])
        return Trajectory(float(d["stamp_s"]), segs, str(d.get("planner", "")))

    @property
    def duration_s(self) -> float:
        return float(sum(s.duration_s for s in self.segments))

    @property
    def end_s(self) -> float:
        return self.stamp_s + self.duration_s

    def is_finite(self) -> bool:
        return all(np.all(np.isfinite(s.coeffs)) and np.isfinite(s.duration_s) for s in self.segments)

    def sample(self, t_s: np.ndarray | float, deriv: int = 0) -> np.ndarray:
        """Derivative ``deriv`` at absolute times ``t_s``: shape (n, 3). Before the start it is the start state;
        after the end, position holds the end point and higher derivatives are zero."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float)) - self.stamp_s
        if len(self.segments) == 1:  # every plan: one segment, no lookup of which one holds each time
            seg = self.segments[0]
            out = quintic.evaluate(seg.coeffs, np.clip(t, 0.0, seg.duration_s), deriv)
            if deriv > 0:
                out[t > seg.duration_s] = 0.0
            return out
        out = np.zeros((len(t), 3))
        starts = np.cumsum([0.0] + [s.duration_s for s in self.segments])
        t_clamped = np.clip(t, 0.0, starts[-1])
        idx = np.clip(np.searchsorted(starts, t_clamped, side="right") - 1, 0, len(self.segments) - 1)
        for i, seg in enumerate(self.segments):
            m = idx == i
            if m.any():
                out[m] = quintic.evaluate(seg.coeffs, t_clamped[m] - starts[i], deriv)
        if deriv > 0:
            out[t > starts[-1]] = 0.0
        return out

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``t_s``."""
        return self.sample(t_s, 0)[0], self.sample(t_s, 1)[0], self.sample(t_s, 2)[0]
