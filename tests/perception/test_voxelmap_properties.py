"""Properties of the rolling voxel map (Hypothesis): under any sequence of moves, a world cell keeps what it held while
it stays in the window and is unknown after it left; the distance query always answers from the current window;
the occupied cells' centres are where the hits were."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.voxelmap import RollingVoxelMap, VoxelMapConfig

CFG = VoxelMapConfig(shape=(20, 20, 8), res_m=0.1)
START = np.array([0.05, 0.05, -1.05])
moves = st.lists(st.tuples(st.integers(-12, 12), st.integers(-12, 12), st.integers(-5, 5)), min_size=1, max_size=6)


def _hit(m: RollingVoxelMap, points: np.ndarray, times: int = 4) -> None:
    for _ in range(times):  # enough hits to pass p_occ
        m.integrate_points(points, m.origin_ned_m + 0.5 * CFG.res_m * np.array(CFG.shape))


def _world_cells(m: RollingVoxelMap, layer: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(c) for c in np.argwhere(layer) + m.corner_cell}


@settings(max_examples=80, deadline=None)
@given(offsets=st.lists(st.tuples(st.integers(-8, 8), st.integers(-8, 8), st.integers(-3, 3)), min_size=1,
                        max_size=5, unique=True), path=moves)
def test_world_cells_keep_their_state_while_inside_and_are_forgotten_once_they_left(offsets, path):
    m = RollingVoxelMap(CFG)
    m.move_to(START)
    pts = START + np.array(offsets, float) * CFG.res_m  # cell centres about the start (a centre itself)
    _hit(m, pts)
    occupied = _world_cells(m, m.occupied())
    expected = {tuple(np.floor(p / CFG.res_m).astype(int)) for p in pts}
    assert occupied == expected  # each hit lands in its own world cell
    left: set[tuple[int, ...]] = set()
    pos = START.copy()
    n = np.array(CFG.shape)
    for step in path:
        pos = pos + np.array(step, float) * CFG.res_m
        m.move_to(pos)
        lo = m.corner_cell
        inside = {c for c in expected if np.all(np.array(c) >= lo) and np.all(np.array(c) < lo + n)}
        left |= expected - inside
        now = _world_cells(m, m.occupied())
        assert now == inside - left  # kept while inside; a cell that left and came back is unknown
        known = _world_cells(m, m.known())
        assert not (known & left)
        # the distance query answers from this window: zero at a held cell, inf when none is held
        d = m.distance(np.array([(np.array(c) + 0.5) * CFG.res_m for c in expected]))
        for c, dist in zip(expected, d):
            if c in now:
                assert dist < 1e-9
            else:  # a cell that left answers from what is held now, at least a cell away
                assert dist >= CFG.res_m - 1e-9
        if not now:
            assert np.all(np.isinf(d))
        centres = {tuple(np.floor(x / CFG.res_m + 1e-9).astype(int)) for x in m.occupied_centers()}
        assert centres == now  # centres inside their own cells


@settings(max_examples=40, deadline=None)
@given(offsets=st.lists(st.tuples(st.integers(-8, 8), st.integers(-8, 8), st.integers(-3, 3)), min_size=1,
                        max_size=5, unique=True))
def test_reset_forgets_every_cell_and_the_window(offsets):
    m = RollingVoxelMap(CFG)
    m.move_to(START)
    _hit(m, START + np.array(offsets, float) * CFG.res_m)
    assert m.occupied().any() and m.known().any()
    m.reset()
    assert m.corner_cell is None and m.frames == 0
    m.move_to(START)
    assert not m.occupied().any() and not m.known().any() and not m.struck().any()
    assert np.all(np.isinf(m.distance(START[None])))
