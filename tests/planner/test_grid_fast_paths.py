"""The local grid's and the guide's fast paths equal the plain computations they replace."""

import numpy as np

from planner.dt import guide
from planner.localgrid import LocalGrid, _any_column


def _grid(rng: np.random.Generator, known: bool = True) -> LocalGrid:
    o_map = (rng.random((100, 100, 10)) < 0.004).astype(np.uint8)
    o_known = rng.random((100, 100, 10)) < 0.5 if known else None
    return LocalGrid(o_map, np.array([-5.0, -5.0, -2.0]), 0.1, o_known)


def test_any_column_equals_any_over_z():
    rng = np.random.default_rng(0)
    for dtype in (np.uint8, bool, np.int32, np.float32):
        cells = (rng.random((7, 9, 5)) < 0.1).astype(dtype)
        got = _any_column(cells)
        assert got.dtype == bool and np.array_equal(got, cells.any(axis=2))


def test_bilinear_equals_the_four_corner_formula():
    rng = np.random.default_rng(1)
    grid = _grid(rng)
    field = grid.clearance
    xy = rng.uniform(-7.0, 7.0, (500, 2))
    f = (xy - grid.origin[:2]) / grid.res - 0.5
    f[:, 0] = np.clip(f[:, 0], 0.0, 100 - 1.000001)
    f[:, 1] = np.clip(f[:, 1], 0.0, 100 - 1.000001)
    i0 = np.floor(f).astype(int)
    w = f - i0
    i, j, wx, wy = i0[:, 0], i0[:, 1], w[:, 0], w[:, 1]
    expected = ((1 - wx) * (1 - wy) * field[i, j] + wx * (1 - wy) * field[i + 1, j]
                + (1 - wx) * wy * field[i, j + 1] + wx * wy * field[i + 1, j + 1])
    assert np.array_equal(grid.distance(xy), expected)


def _first_in_sight_by_line(grid, a_xy, cands, clearance_m):
    """One sight line at a time, each from ``np.linspace``."""
    for i, b_xy in enumerate(cands):
        n = max(int(np.ceil(np.linalg.norm(b_xy - a_xy) / guide._STEP_M)), 1)
        d = grid.distance(a_xy + np.linspace(0.0, 1.0, n + 1)[:, None] * (b_xy - a_xy))
        if np.all(d >= min(clearance_m, d[0]) - 1e-6):
            return i
    return None


def test_first_in_sight_equals_judging_one_line_at_a_time():
    rng = np.random.default_rng(2)
    found = 0
    for _ in range(30):
        grid = _grid(rng, known=False)
        a = rng.uniform(-2.0, 2.0, 2)
        for _ in range(5):
            cands = a + rng.uniform(-4.0, 4.0, (int(rng.integers(1, 40)), 2))
            for clearance in (0.2, 0.5):
                want = _first_in_sight_by_line(grid, a, cands, clearance)
                assert guide._first_in_sight(grid, a, cands, clearance) == want
                found += want is not None
    assert found > 0


def test_sight_lines_are_linspace_lines():
    rng = np.random.default_rng(3)
    a = rng.uniform(-1, 1, 2)
    diff = rng.uniform(-3, 3, (6, 2))
    n = np.array([max(int(np.ceil(np.linalg.norm(v) / guide._STEP_M)), 1) for v in diff])
    pts, first = guide._sight_lines(a, diff, n)
    for i, v in enumerate(diff):
        line = a + np.linspace(0.0, 1.0, n[i] + 1)[:, None] * v
        assert np.array_equal(pts[first[i]:first[i] + n[i] + 1], line)


def test_steps_equal_the_norm_of_each_line():
    rng = np.random.default_rng(4)
    diff = rng.uniform(-4.0, 4.0, (300, 2))
    diff[:20] = np.round(diff[:20] / guide._STEP_M) * guide._STEP_M  # lengths on whole steps
    diff[20:30] = [[0.0, 0.0], [0.05, 0.0], [0.0, -0.1], [0.03, 0.04], [0.3, 0.4],
                   [1e-12, 0.0], [3.0, 4.0], [0.6, 0.8], [-0.15, 0.2], [2.4, 0.7]]
    want = [max(int(np.ceil(np.linalg.norm(v) / guide._STEP_M)), 1) for v in diff]
    assert guide._steps(diff).tolist() == want
