"""The trajectory message (planner/trajectory.py): hold, single, its span, sampling at and beyond its ends, the
finiteness check and the JSON form recordings carry."""

import json

import numpy as np

from planner import quintic
from planner.trajectory import Segment, Trajectory


def _ramp(stamp: float = 2.0) -> Trajectory:
    """1 m/s north from (1, 2, -1.5) for 2 s."""
    head = quintic.head_from_state(np.array([1.0, 2.0, -1.5]), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    return Trajectory.single(stamp, quintic.from_head_tail(head, np.zeros((3, 3))), 2.0, "ramp")


def test_hold_stays_at_its_point_at_rest_for_all_time():
    h = Trajectory.hold(5.0, np.array([1.0, -2.0, -1.5]))
    assert h.planner == "hold" and h.stamp_s == 5.0 and h.duration_s == 1.0 and h.end_s == 6.0
    for t in (0.0, 5.0, 5.5, 100.0):
        pos, vel, acc = h.state(t)
        np.testing.assert_array_equal(pos, [1.0, -2.0, -1.5])
        assert not vel.any() and not acc.any()


def test_single_samples_by_absolute_time_and_holds_its_ends():
    r = _ramp()
    assert r.duration_s == 2.0 and r.end_s == 4.0 and r.planner == "ramp"
    np.testing.assert_allclose(r.sample(3.0)[0], [2.0, 2.0, -1.5])  # 1 s in
    np.testing.assert_allclose(r.sample(1.0)[0], [1.0, 2.0, -1.5])  # before its start: the start
    np.testing.assert_allclose(r.sample(1.0, 1)[0], [1.0, 0.0, 0.0])  # ... moving as it starts
    np.testing.assert_allclose(r.sample(9.0)[0], [3.0, 2.0, -1.5])  # after its end: the end, at rest
    assert not r.sample(9.0, 1).any() and not r.sample(4.5, 2).any()
    np.testing.assert_allclose(r.sample(4.0, 1)[0], [1.0, 0.0, 0.0])  # at its end still moving
    assert r.sample(np.array([2.0, 3.0, 4.0])).shape == (3, 3)


def test_a_segment_boundary_belongs_to_the_next_segment():
    a = _ramp(0.0).segments[0]
    c = np.zeros((3, 6))
    c[:, 0] = [3.0, 2.0, -1.5]
    c[1, 1] = 0.5  # then 0.5 m/s east
    two = Trajectory(0.0, (a, Segment(c, 1.0)), "two")
    assert two.duration_s == 3.0
    np.testing.assert_allclose(two.sample(2.0, 1)[0], [0.0, 0.5, 0.0])  # at 2 s: the second segment's start
    np.testing.assert_allclose(two.sample(1.999, 1)[0], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(two.sample(2.5)[0], [3.0, 2.25, -1.5])
    np.testing.assert_allclose(two.sample(10.0)[0], [3.0, 2.5, -1.5])
    np.testing.assert_allclose(two.sample(3.0, 1)[0], [0.0, 0.5, 0.0])  # at its very end still moving
    assert not two.sample(3.001, 1).any()


def test_a_non_finite_coefficient_or_duration_is_caught():
    assert _ramp().is_finite()
    c = _ramp().segments[0].coeffs.copy()
    c[2, 4] = np.inf
    assert not Trajectory.single(0.0, c, 2.0).is_finite()
    assert not Trajectory.single(0.0, _ramp().segments[0].coeffs, float("nan")).is_finite()


def test_the_json_form_round_trips_through_json_text_nan_included():
    two = Trajectory(1.25, (_ramp().segments[0], Segment(np.arange(18.0).reshape(3, 6), 0.5)), "dt")
    back = Trajectory.from_json(json.loads(json.dumps(two.to_json())))
    assert back.stamp_s == 1.25 and back.planner == "dt" and [s.duration_s for s in back.segments] == [2.0, 0.5]
    for sa, sb in zip(two.segments, back.segments):
        np.testing.assert_array_equal(sa.coeffs, sb.coeffs)
    d = two.to_json()
    d["segments"][1]["coeffs"][0][0] = None  # JSON's null, as a recorder writes NaN
    assert np.isnan(Trajectory.from_json(d).segments[1].coeffs[0, 0])
    assert Trajectory.from_json({"stamp_s": 0, "segments": []}).planner == ""
