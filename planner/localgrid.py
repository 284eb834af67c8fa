"""Map queries over an observation's local window, for the expert planners.

The window is only 1 m tall (±0.5 m about the vehicle) and the worlds' obstacles stand on the ground, so the
experts plan in the horizontal plane at the reference altitude: a column of the window that holds any occupied
cell blocks the plane. Distance fields are computed once per observation and cached.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy import ndimage

from planner.observation import Observation


class LocalGrid:
    """2D view of the local occupancy window with world ↔ cell conversion and clearance queries."""

    def __init__(self, o_map: np.ndarray, origin_ned_m: np.ndarray, res_m: float, o_known: np.ndarray | None = None):
        self.o_map = o_map
        self.o_known = o_known
        self.origin = np.asarray(origin_ned_m, dtype=float)
        self.res = float(res_m)
        self.shape2d = o_map.shape[:2]

    @classmethod
    def from_observation(cls, obs: Observation) -> LocalGrid:
        """The grid of an observation; the same observation again gets the same grid (its distance fields are
        computed once per plan step, whoever asks: the planner, its retries, the gate and the fallback)."""
        grid = obs.derived.get("grid")
        if grid is None:
            grid = cls(obs.o_map, obs.map_origin_ned_m, obs.map_res_m, obs.o_known)
            obs.derived["grid"] = grid
        return grid

    @staticmethod
    def carry_over(old: Observation, new: Observation) -> None:
        """``new`` is ``old`` with another target (the same map arrays): it shares ``old``'s grid rather than
        computing its distance fields again."""
        if new.o_map is old.o_map and new.o_known is old.o_known and "grid" in old.derived:
            new.derived["grid"] = old.derived["grid"]

    # -- geometry ----------------------------------------------------------------------------------------------
    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Integer cell (i, j) of each horizontal point (n, 2), unclipped."""
        return np.floor((np.atleast_2d(xy)[:, :2] - self.origin[:2]) / self.res).astype(int)

    def to_xy(self, cells: np.ndarray) -> np.ndarray:
        """Centre (m) of each cell (n, 2)."""
        return self.origin[:2] + (np.atleast_2d(cells)[:, :2] + 0.5) * self.res

    def inside(self, xy: np.ndarray) -> np.ndarray:
        c = self.to_cell(xy)
        return (c >= 0).all(axis=1) & (c[:, 0] < self.shape2d[0]) & (c[:, 1] < self.shape2d[1])

    # -- fields ------------------------------------------------------------------------------------------------
    @cached_property
    def occupied(self) -> np.ndarray:
        """(nx, ny) bool: the column holds an occupied cell."""
        return _any_column(self.o_map)

    @cached_property
    def clearance(self) -> np.ndarray:
        """(nx, ny) lower bound (m) on the distance from each cell centre to an obstacle surface: the distance to
        the nearest occupied cell centre less half a cell diagonal, since an obstacle can reach that far into a
        cell whose centre it does not cover. Window edges are not obstacles (unknown beyond them counts as free,
        as the experts' local maps do)."""
        if not self.occupied.any():
            return np.full(self.shape2d, 1e3)
        edt = ndimage.distance_transform_edt(~self.occupied) * self.res
        return np.maximum(edt - self.res * np.sqrt(0.5), 0.0)

    @cached_property
    def unseen_clearance(self) -> np.ndarray | None:
        """(nx, ny) lower bound (m) on the distance from each cell centre to a column of the window that holds no
        observed cell (the camera has neither a return in it nor a ray through it); None where every cell is
        known (no ``o_known``, the oracle). An obstacle can hide there."""
        if self.o_known is None:
            return None
        seen = _any_column(self.o_known) | self.occupied
        if seen.all():
            return np.full(self.shape2d, 1e3)
        edt = ndimage.distance_transform_edt(seen) * self.res
        return np.maximum(edt - self.res * np.sqrt(0.5), 0.0)

    def unseen_distance(self, xy: np.ndarray) -> np.ndarray | None:
        """:attr:`unseen_clearance` at horizontal points (n, 2), bilinear; None where every cell is known."""
        field = self.unseen_clearance
        return None if field is None else self._bilinear(field, xy)

    @cached_property
    def clearance_bordered(self) -> np.ndarray:
        """Like :attr:`clearance`, but the window border counts as an obstacle (for the medial axis)."""
        padded = np.pad(~self.occupied, 1, constant_values=False)
        edt = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * self.res
        return np.maximum(edt - self.res * np.sqrt(0.5), 0.0)

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Clearance (m) at horizontal points (n, 2), bilinear; outside the window: the nearest edge cell's."""
        return self._bilinear(self.clearance, xy)

    def _bilinear(self, field: np.ndarray, xy: np.ndarray) -> np.ndarray:
        f = (np.atleast_2d(xy)[:, :2] - self.origin[:2]) / self.res - 0.5
        nx, ny = self.shape2d
        # np.minimum/np.maximum rather than np.clip: the same values (NaN stays NaN), without clip's overhead.
        fx = np.minimum(np.maximum(f[:, 0], 0.0), nx - 1.000001)
        fy = np.minimum(np.maximum(f[:, 1], 0.0), ny - 1.000001)
        i, j = np.floor(fx).astype(int), np.floor(fy).astype(int)
        wx, wy = fx - i, fy - j
        # The four corners through one flat index (row-major (nx, ny)).
        flat = field.reshape(-1) if field.flags.c_contiguous else field.ravel()
        k = i * field.shape[1] + j
        f00, f10, f01, f11 = flat[k], flat[k + field.shape[1]], flat[k + 1], flat[k + field.shape[1] + 1]
        return ((1 - wx) * (1 - wy) * f00 + wx * (1 - wy) * f10
                + (1 - wx) * wy * f01 + wx * wy * f11)

    def nearest_free(self, xy: np.ndarray, clearance_m: float) -> np.ndarray | None:
        """The cell centre nearest to ``xy`` with at least ``clearance_m`` clearance, or None if none."""
        ok = self.clearance >= clearance_m
        if not ok.any():
            return None
        cells = np.argwhere(ok)
        centres = self.to_xy(cells)
        return centres[np.argmin(np.sum((centres - np.asarray(xy)[:2]) ** 2, axis=1))]


def _any_column(cells: np.ndarray) -> np.ndarray:
    """``cells.any(axis=2)`` for an (nx, ny, nz) bool or integer array, as an OR over the z slices (a reduction
    over the short last axis is ~3× slower)."""
    if cells.dtype != bool and not np.issubdtype(cells.dtype, np.integer):
        return cells.any(axis=2)
    acc = cells[:, :, 0].copy()
    for k in range(1, cells.shape[2]):
        np.bitwise_or(acc, cells[:, :, k], out=acc)
    return acc.astype(bool, copy=False)
