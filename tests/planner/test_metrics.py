import numpy as np

from planner import metrics
from sim.world import World, WorldSpec, cylinder


def test_distance_time_and_speed_of_a_known_path():
    t = np.arange(0, 11) * 0.5
    pos = np.stack([np.arange(11) * 0.4, np.zeros(11), np.full(11, -1.5)], axis=1)
    assert metrics.flight_distance(pos) == 4.0
    assert metrics.flight_time(t) == 5.0


def test_dtw_is_zero_for_the_same_path_at_any_speed_and_the_offset_otherwise():
    s = np.linspace(0, 10, 101)
    a = np.stack([s, np.zeros_like(s), np.full_like(s, -1.5)], axis=1)
    slow = np.stack([np.linspace(0, 10, 400), np.zeros(400), np.full(400, -1.5)], axis=1)
    assert metrics.dtw_error(a, slow) < 1e-9
    shifted = a + np.array([0.0, 0.3, 0.0])
    np.testing.assert_allclose(metrics.dtw_error(a, shifted), 0.3, atol=1e-9)


def test_obstacle_count_and_clearance():
    w = World(WorldSpec("t", 0, {}, (0, 0, -1.5), (10, 0, -1.5), ((0, 10), (-2, 2)),
                        (cylinder((3.0, 0.6), 0.2, 4.0), cylinder((6.0, -1.0), 0.2, 4.0))))
    pos = np.stack([np.linspace(0, 10, 500), np.zeros(500), np.full(500, -1.5)], axis=1)
    assert metrics.obstacle_count(w, pos) == 1  # 0.4 m from the first, 0.8 m from the second
    np.testing.assert_allclose(metrics.min_clearance(w, pos), 0.4, atol=1e-3)
