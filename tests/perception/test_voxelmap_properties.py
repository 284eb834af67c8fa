"""Properties of the rolling voxel map (Hypothesis): under any sequence of moves, a world cell keeps what it held while
it stays in the window and is unknown after it left; the distance query always answers from the current window;
the occupied cells' centres are where the hits were."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.voxelmap import RollingVoxelMap, VoxelMapConfig

CFG = VoxelMapConfig(shape=(20, 20, 8), res_m=0.1)
START = np.array([0.05, 0.05, -1.05])
moves = st.lists(st.one_of(st.tuples(st.integers(-12, 12), st.integers(-12, 12), st.integers(-5, 5)),
                           st.sampled_from([(1, 1, 1), (20, 0, 0), (0, -20, 0), (19, 0, 0), (0, 0, 8)])),
                 min_size=1, max_size=6)
"""Moves of the window in cells: any, plus one cell along every axis and jumps of exactly the window's size."""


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
    assert m.occupied().any() and m.known().any() and np.isfinite(m.distance(START[None]))[0]  # a tree built
    m.reset()
    assert m.corner_cell is None and m.frames == 0
    m.move_to(START)
    assert not m.occupied().any() and not m.known().any() and not m.struck().any()
    assert np.all(m.log_odds() == 0.0)  # unknown, not a little occupied
    assert np.all(np.isinf(m.distance(START[None])))


@settings(max_examples=80, deadline=None)
@given(centre=st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-1.6, -0.6)),
       radius=st.floats(0.05, 0.6), path=moves)
def test_mark_known_marks_exactly_the_cells_whose_centres_lie_within_the_radius(centre, radius, path):
    m = RollingVoxelMap(CFG)
    m.move_to(START)
    for step in path:
        m.move_to(m.origin_ned_m + 0.5 * CFG.res_m * np.array(CFG.shape) + np.array(step) * CFG.res_m)
    c = np.array(centre)
    m.mark_known(c, radius)
    lo = m.corner_cell
    cells = np.argwhere(np.ones(CFG.shape, bool)) + lo
    centres = (cells + 0.5) * CFG.res_m
    expect = {tuple(x) for x in cells[np.linalg.norm(centres - c, axis=1) <= radius]}
    assert _world_cells(m, m.known()) == expect
    assert not m.occupied().any()  # known free, not occupied


def test_mark_known_before_any_move_and_with_no_radius_marks_nothing():
    m = RollingVoxelMap(CFG)
    m.mark_known(START, 0.3)  # no window yet: nothing to mark, no error
    assert m.corner_cell is None
    m.move_to(START)
    m.mark_known(START, 0.0)  # START is a cell centre: a zero radius still marks nothing
    assert not m.known().any()


def test_a_cell_that_entered_the_window_starts_unknown_like_any_other():
    m = RollingVoxelMap(CFG)
    m.move_to(START)
    m.move_to(START + np.array([0.5, 0.0, 0.0]))  # five rows entered
    entering = START + np.array([1.4, 0.0, 0.0])  # a cell in the rows that just entered
    for k in range(3):
        assert not m.occupied().any(), k  # three hits make occupied, as for a fresh cell
        m.integrate_points(entering[None], m.origin_ned_m + 0.5 * CFG.res_m * np.array(CFG.shape))
    assert m.occupied().any()


def test_a_new_map_answers_distances_and_its_distance_field():
    m = RollingVoxelMap(CFG)
    assert np.all(np.isinf(m.distance(START[None])))  # no window yet
    m.move_to(START)
    field = m.distance_field()
    assert field.shape == CFG.shape and np.all(np.isinf(field))
    _hit(m, START[None])
    field = m.distance_field()
    (cell,) = np.argwhere(m.occupied())
    assert field[tuple(cell)] == 0.0
    assert abs(field[tuple(cell + np.array([1, 0, 0]))] - CFG.res_m) < 1e-9
    assert abs(field[tuple(cell + np.array([2, 2, 0]))] - np.hypot(2, 2) * CFG.res_m) < 1e-9


def test_the_config_needs_p_min_under_p_occ_and_allows_p_occ_at_p_max():
    assert VoxelMapConfig(p_occ=0.9, p_max=0.9).p_occ == 0.9
    with pytest.raises(ValueError) as exc:
        VoxelMapConfig(p_min=0.3, p_occ=0.3)
    assert str(exc.value) == "need p_min < p_occ <= p_max, got 0.3, 0.3, 0.9"


@settings(max_examples=40, deadline=None)
@given(offsets=st.lists(st.tuples(st.integers(-14, 14), st.integers(-14, 14), st.integers(-6, 6)), min_size=1,
                        max_size=8, unique=True))
def test_hits_seen_from_outside_the_window_are_kept_where_they_fall_and_the_rest_ignored(offsets):
    m = RollingVoxelMap(CFG)
    m.move_to(START)
    pts = START + np.array(offsets, float) * CFG.res_m
    outside_origin = START + np.array([5.0, 0.0, 0.0])  # the sensor 5 m away: nothing traced, hits kept
    for _ in range(3):
        m.integrate_points(pts, outside_origin)
    lo, n = m.corner_cell, np.array(CFG.shape)
    cells = {tuple(np.floor(p / CFG.res_m).astype(int)) for p in pts}
    inside = {c for c in cells if np.all(np.array(c) >= lo) and np.all(np.array(c) < lo + n)}
    assert _world_cells(m, m.occupied()) == inside
    assert m.frames == 3


def test_move_to_refuses_a_position_it_cannot_place():
    m = RollingVoxelMap(CFG)
    for bad in ([0.0, float("nan"), -1.0], [0.0, 0.0]):
        with pytest.raises(ValueError, match=r"^move_to needs a finite NED position \(3,\), got "):
            m.move_to(np.array(bad))
    assert m.corner_cell is None and m.frames == 0
