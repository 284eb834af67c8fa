import numpy as np

from sim import metrics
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


def test_near_time_is_the_share_of_time_within_half_a_metre_of_a_surface():
    w = World(WorldSpec("t", 0, {}, (0, 0, -1.5), (10, 0, -1.5), ((0, 10), (-2, 2)),
                        (cylinder((5.0, 0.6), 0.2, 4.0),)))
    x = np.linspace(0, 10, 1001)
    pos = np.stack([x, np.zeros_like(x), np.full_like(x, -1.5)], axis=1)
    t = np.linspace(0, 20, 1001)  # 0.5 m/s
    # within 0.5 m of the surface (0.7 m of the axis): |x - 5| < sqrt(0.7^2 - 0.6^2) = 0.361 m, 0.72 of 10 m
    np.testing.assert_allclose(metrics.near_time_frac(w, t, pos), 2 * np.sqrt(0.7 ** 2 - 0.6 ** 2) / 10, atol=2e-3)
    slow_there = np.where(np.abs(x - 5) < 1.0, 0.04, 0.01)  # four times as long per sample near it
    t2 = np.concatenate([[0.0], np.cumsum(slow_there[:-1])])
    assert metrics.near_time_frac(w, t2, pos) > 2.5 * metrics.near_time_frac(w, t, pos)
    assert metrics.near_time_frac(w, t, pos + np.array([0.0, -1.0, 0.0])) == 0.0
    assert metrics.near_time_frac(w, t[:1], pos[:1]) == 0.0


def test_mean_clearance_is_per_metre_of_path_whatever_the_speed():
    w = World(WorldSpec("t", 0, {}, (0, 0, -1.5), (10, 0, -1.5), ((0, 10), (-2, 2)),
                        (cylinder((5.0, 1.2), 0.2, 4.0),)))
    x = np.linspace(0, 10, 1001)
    pos = np.stack([x, np.zeros_like(x), np.full_like(x, -1.5)], axis=1)
    # along the line y = 0 the surface is sqrt((x - 5)^2 + 1.2^2) - 0.2 away
    s = np.linspace(0, 10, 100_001)
    expect = float(np.mean(np.hypot(s - 5, 1.2) - 0.2))
    np.testing.assert_allclose(metrics.mean_clearance(w, pos), expect, atol=2e-3)
    # the same path flown slowly near the obstacle and fast in the open: more samples near it, same path mean
    dense = np.concatenate([np.linspace(0, 4, 41), np.linspace(4, 6, 2001)[1:], np.linspace(6, 10, 41)[1:]])
    slow_near = np.stack([dense, np.zeros_like(dense), np.full_like(dense, -1.5)], axis=1)
    np.testing.assert_allclose(metrics.mean_clearance(w, slow_near), expect, atol=2e-3)
    assert float(w.distance(slow_near).mean()) < expect - 0.5  # the per-sample mean is pulled to the obstacle
    # a path that passes nearer has a smaller mean
    assert metrics.mean_clearance(w, pos + np.array([0.0, 0.5, 0.0])) < expect - 0.1


def _world_one_pillar():
    return World(WorldSpec("t", 0, {}, (0, 0, -1.5), (10, 0, -1.5), ((0, 10), (-2, 2)),
                           (cylinder((5.0, 0.6), 0.2, 4.0),)))


def test_episode_metrics_of_a_known_flight_for_every_outcome():
    w = _world_one_pillar()
    x = np.linspace(0, 10, 1001)
    pos = np.stack([x, np.zeros_like(x), np.full_like(x, -1.5)], axis=1)
    t = 2.0 + np.linspace(0, 20, 1001)  # 0.5 m/s, starting at t = 2 s (times are relative to the first sample)
    m = metrics.episode_metrics(w, t, pos, "goal", [10.0, 20.0, 30.0, 40.0], wall_s=4.0)
    assert m["success"] is True and m["collided"] is False and m["outcome"] == "goal"
    assert m["flight_dist_m"] == 10.0 and m["flight_time_s"] == 20.0 and m["avg_vel_m_s"] == 0.5
    assert m["sim_s"] == 20.0 and m["wall_s"] == 4.0 and m["realtime_factor"] == 5.0
    assert m["obs_count"] == 1 and m["min_clearance_m"] == round(metrics.min_clearance(w, pos), 4)
    assert abs(m["min_clearance_m"] - 0.4) < 1e-3
    assert m["mean_clearance_m"] == round(metrics.mean_clearance(w, pos), 4)
    assert m["mean_clearance_time_m"] == round(float(w.distance(pos).mean()), 4)
    assert m["near_time_frac"] == round(metrics.near_time_frac(w, t, pos), 4) and 0.0 < m["near_time_frac"] < 0.2
    assert m["plan_ms_mean"] == 25.0 and m["plan_ms_p95"] == round(float(np.percentile([10, 20, 30, 40], 95)), 4)
    assert m["n_plans"] == 4
    crashed = metrics.episode_metrics(w, t, pos, "collision", [], wall_s=0.0)
    assert crashed["success"] is False and crashed["collided"] is True and crashed["outcome"] == "collision"
    assert crashed["plan_ms_mean"] == 0.0 and crashed["plan_ms_p95"] == 0.0 and crashed["n_plans"] == 0
    assert crashed["realtime_factor"] == 0.0
    timeout = metrics.episode_metrics(w, t, pos, "timeout", [5.0], wall_s=1.0)
    assert timeout["success"] is False and timeout["collided"] is False
    still = metrics.episode_metrics(w, t[:1], pos[:1], "goal", [5.0], wall_s=1.0)  # one sample: no flight
    assert still["flight_time_s"] == 0.0 and still["avg_vel_m_s"] == 0.0 and still["flight_dist_m"] == 0.0


def test_clearance_figures_of_given_distances():
    d = np.array([1.0, 0.2, 0.4, 2.0])
    t = np.array([0.0, 1.0, 3.0, 4.0])
    f = metrics.clearance_figures(d, t, radius_m=0.5)
    assert f["min"] == 0.2 and f["mean"] == 0.9
    assert f["near_frac"] == 0.75  # the samples at 1 s (for 2 s) and 3 s (for 1 s) are within 0.5 m: 3 of 4 s
    assert "near_frac" not in metrics.clearance_figures(d)
    empty = metrics.clearance_figures(np.array([]))
    assert empty["min"] == float("inf") and empty["mean"] == float("inf")


def test_resampling_by_arc_length_keeps_the_ends_and_spaces_the_points():
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    r = metrics.resample_by_arclength(pos, 0.25)
    np.testing.assert_allclose(r[0], pos[0])
    np.testing.assert_allclose(r[-1], pos[-1])
    steps = np.linalg.norm(np.diff(r, axis=0), axis=1)
    assert len(r) == 9 and np.allclose(steps, 0.25)
    np.testing.assert_allclose(metrics.resample_by_arclength(pos[:1], 0.25), pos[:1])  # one point: itself
    np.testing.assert_allclose(metrics.resample_by_arclength(np.zeros((3, 3)), 0.25)[0], np.zeros(3))


def test_two_samples_are_a_flight_and_a_short_span_still_counts():
    t = np.array([10.0, 10.5])
    pos = np.array([[0.0, 0.0, -1.5], [0.25, 0.0, -1.5]])
    assert metrics.flight_time(t) == 0.5 and metrics.flight_distance(pos) == 0.25
    f = metrics.clearance_figures(np.array([0.1, 1.0]), t)  # near for the whole half second
    assert f["near_frac"] == 1.0
    later = metrics.clearance_figures(np.array([1.0, 0.2, 0.4, 2.0]), 10.0 + np.array([0.0, 1.0, 3.0, 4.0]))
    assert later["near_frac"] == 0.75  # the same flight an hour in: the span is the flight's, not its clock
    m = metrics.episode_metrics(_world_one_pillar(), np.array([0.0, 4.1]),
                                np.array([[0.0, 0.0, -1.5], [10.25, 0.0, -1.5]]), "goal", [1.0], 1.0)
    assert m["flight_dist_m"] == 10.25 and m["flight_time_s"] == 4.1  # kept to 4 decimals, not rounded off


def test_a_short_path_and_a_path_shorter_than_the_spacing():
    two = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert len(metrics.resample_by_arclength(two, 0.25)) == 5  # two points become five
    tiny = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    np.testing.assert_allclose(metrics.resample_by_arclength(tiny, 0.25), tiny)  # shorter than one step: its ends
    w = _world_one_pillar()
    toward = np.stack([np.linspace(4.0, 4.5, 51), np.zeros(51), np.full(51, -1.5)], axis=1)  # half a metre
    expect = float(np.mean(w.distance(metrics.resample_by_arclength(toward, 0.01))))
    np.testing.assert_allclose(metrics.mean_clearance(w, toward), expect, atol=5e-3)
    assert metrics.mean_clearance(w, toward) < float(w.distance(toward[:1])[0]) - 0.05  # not where it started


def test_dtw_is_symmetric_for_paths_of_different_lengths():
    s = np.linspace(0, 10, 101)
    a = np.stack([s, np.zeros_like(s), np.full_like(s, -1.5)], axis=1)
    b = np.stack([s[:51], np.full(51, 0.2), np.full(51, -1.5)], axis=1)  # half as long, 0.2 m aside
    assert abs(metrics.dtw_error(a, b) - metrics.dtw_error(b, a)) < 1e-9 and metrics.dtw_error(a, b) > 0.2
