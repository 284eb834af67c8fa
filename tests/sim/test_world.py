import json

import numpy as np
import pytest

from sim.world import World, WorldSpec, box, cylinder


def _world(obstacles):
    return World(WorldSpec("test", 0, {}, (0.0, 0.0, -1.5), (10.0, 0.0, -1.5), ((0, 10), (-5, 5)),
                           tuple(obstacles)))


def test_cylinder_distance_is_exact():
    w = _world([cylinder((5.0, 0.0), 0.5, 4.0)])
    d = w.distance(np.array([[5.0, 2.0, -1.5], [5.0, 0.25, -1.0], [3.0, 0.0, -2.0]]))
    np.testing.assert_allclose(d, [1.5, -0.25, 1.5], atol=1e-12)


def test_box_distance_respects_yaw():
    # A 2 m x 0.5 m box rotated 90 degrees: its long side now runs along y (east).
    w = _world([box((5.0, 0.0), (1.0, 0.25), np.pi / 2, 4.0)])
    d = w.distance(np.array([[5.0, 1.5, -1.0], [6.0, 0.0, -1.0]]))
    np.testing.assert_allclose(d, [0.5, 0.75], atol=1e-9)


def test_distance_above_a_short_obstacle_counts_height():
    w = _world([cylinder((5.0, 0.0), 0.5, 1.0)])  # spans z in [-1, 0]
    np.testing.assert_allclose(w.distance(np.array([[5.0, 0.0, -3.0]])), [2.0])


def test_nearest_reports_the_obstacle_id_and_within_counts_distinct():
    w = _world([cylinder((3.0, 0.0), 0.3, 4.0), cylinder((7.0, 1.0), 0.3, 4.0)])
    d, ids = w.nearest(np.array([[3.0, 0.8, -1.5], [7.0, 0.2, -1.5]]))
    assert ids.tolist() == [0, 1]
    np.testing.assert_allclose(d, [0.5, 0.5], atol=1e-12)
    path = np.stack([np.linspace(0, 10, 200), np.full(200, 0.7), np.full(200, -1.5)], axis=1)
    assert w.obstacles_within(path, 0.5) == {0, 1}
    assert w.obstacles_within(path, 0.2) == {1}  # obstacle 0 is 0.4 m away, obstacle 1 touches


def test_collision_uses_vehicle_radius_and_ground():
    w = _world([cylinder((5.0, 0.0), 0.5, 4.0)])
    hits = w.collides(np.array([[5.0, 0.7, -1.5], [5.0, 0.8, -1.5], [0.0, 0.0, -0.1]]), radius_m=0.25)
    assert hits.tolist() == [True, False, True]


def test_occupancy_marks_every_cell_an_obstacle_reaches_into():
    w = _world([cylinder((5.03, 0.02), 0.5, 2.0), box((2.0, 2.0), (0.6, 0.3), 0.4, 3.0)])
    rng = np.random.default_rng(0)
    for res in (0.1, 0.25):
        origin = np.array([0.0, -2.5, -3.0])
        shape = (int(8 / res), int(6 / res), int(3 / res))
        occ = w.occupancy(origin, shape, res)
        # Points inside the obstacles, the surface included: each lies in a marked cell.
        pts = origin + rng.uniform(0, 1, (40000, 3)) * np.array(shape) * res
        inside = pts[w.distance(pts) <= 0.0]
        cells = np.floor((inside - origin) / res).astype(int)
        assert len(cells) > 100 and occ[tuple(cells.T)].all()
        # A marked cell's centre is no farther than half a cell diagonal from an obstacle (horizontally).
        idx = np.argwhere(occ)
        centres = origin + (idx + 0.5) * res
        assert w._sdf2d(centres[:, :2], np.arange(w.n_obstacles)).min(axis=1).max() <= res * np.sqrt(0.5) + 1e-9


def test_local_clearance_never_overstates_the_true_distance():
    """The clearance a planner reads off the oracle's window is a lower bound at every cell centre (it used to
    overstate by up to 7 cm when only cells with their centre inside were marked)."""
    from planner.localgrid import LocalGrid

    w = _world([cylinder((5.03, 0.02), 0.5, 4.0), box((2.0, 2.0), (0.6, 0.3), 0.4, 3.0),
                box((7.46, -2.04), (0.44, 0.26), 0.0, 3.0)])
    origin = np.array([0.0, -4.0, -2.0])
    grid = LocalGrid(w.occupancy(origin, (100, 80, 10), 0.1).astype(np.uint8), origin, 0.1)
    centres = grid.to_xy(np.argwhere(np.ones(grid.shape2d, bool)))
    true = w.distance(np.c_[centres, np.full(len(centres), -1.5)])
    free = true > 0
    assert (grid.clearance.ravel()[free] <= true[free] + 1e-9).all()
    assert (grid.clearance.ravel()[free] >= true[free] - 0.15).all()  # and not by much


def test_spec_roundtrips_through_json():
    spec = WorldSpec("test", 3, {"a": 1}, (0.0, 0.0, -1.5), (10.0, 0.0, -1.5), ((0.0, 10.0), (-5.0, 5.0)),
                     (cylinder((5.0, 0.0), 0.5, 4.0), box((2.0, 2.0), (0.6, 0.3), 0.4, 3.0)))
    again = WorldSpec.from_json(json.loads(spec.dumps()))
    assert again == spec


def test_unknown_obstacle_type_is_rejected():
    with pytest.raises(ValueError, match="unknown type 'sphere'"):
        _world([{"type": "sphere", "center_m": [0, 0], "height_m": 1.0}])
