"""The fallback: keep the last plan while enough of it is left and it still keeps clear, else brake to rest."""

from __future__ import annotations

import numpy as np

from planner import quintic
from planner.trajectory import Trajectory
from safety.fallback import FallbackConfig, brake, fallback, then_stop

START = np.array([0.0, 0.0, -1.5])


def straight(stamp_s: float = 0.0, speed: float = 0.8, heading=(1.0, 0.0)) -> Trajectory:
    """A 2 s plan along ``heading`` at ``speed`` from START, moving at that speed from its start."""
    h = np.array([*heading, 0.0]) / np.hypot(*heading)
    head = quintic.head_from_state(START, speed * h, np.zeros(3))
    tail = quintic.solve_boundary(head, START + 2.0 * speed * h, speed * h, np.zeros(3), 2.0)
    return Trajectory.single(stamp_s, quintic.from_head_tail(head, tail), 2.0, "test")


def pillar(centre_xy, radius=0.3):
    """Clearance to one pillar, as a map would give it."""
    c = np.asarray(centre_xy, float)
    return lambda pts: np.hypot(*(pts[:, :2] - c).T) - radius


def test_keeps_the_plan_while_enough_is_left_then_brakes_to_rest():
    plan = straight()
    assert fallback(plan, 0.5, FallbackConfig()) is plan
    stop = fallback(plan, 1.2, FallbackConfig())  # 0.8 s left, under keep_min_s
    assert stop.planner == "brake"
    p, v, _ = stop.state(1.2)
    np.testing.assert_allclose(p, plan.state(1.2)[0], atol=1e-9)  # from where the reference is
    np.testing.assert_allclose(v, plan.state(1.2)[1], atol=1e-9)
    np.testing.assert_allclose(stop.state(stop.end_s)[1], 0.0, atol=1e-9)  # and to rest
    assert fallback(stop, 1.7, FallbackConfig()) is stop  # a stop under way is kept


def test_brakes_when_the_newest_map_shows_an_obstacle_on_the_kept_plan():
    plan = straight()  # reaches x = 1.6 m
    ahead = pillar((1.3, 0.1))
    assert fallback(plan, 0.5, FallbackConfig(), ahead).planner == "brake"
    aside = pillar((1.3, 1.5))
    assert fallback(plan, 0.5, FallbackConfig(), aside) is plan
    assert fallback(plan, 0.5, FallbackConfig(keep_clearance_m=0.0), ahead) is plan  # check off


def test_near_an_obstacle_a_plan_that_gets_no_nearer_is_kept():
    near = pillar((0.0, 0.5))  # 0.2 m from START, under the 0.3 m floor
    away = straight(heading=(0.0, -1.0))
    along = straight(heading=(1.0, 0.0))
    towards = straight(speed=0.3, heading=(0.3, 1.0))
    assert fallback(away, 0.1, FallbackConfig(), near) is away
    assert fallback(along, 0.1, FallbackConfig(), near) is along
    assert fallback(towards, 0.1, FallbackConfig(), near).planner == "brake"


def test_plan_then_stop_ends_at_rest_after_the_span():
    plan = straight()
    dt, pts = then_stop(plan, 0.5, 1.0, FallbackConfig(), 11, 6)
    assert len(dt) == len(pts) == 17 and np.all(np.diff(dt) > 0)
    np.testing.assert_allclose(pts[:11], plan.sample(0.5 + dt[:11]), atol=1e-12)
    v_end = plan.state(1.5)[1]
    stop_len = np.linalg.norm(v_end) ** 2 / FallbackConfig().decel_m_s2  # |v| T / 2 with T = 2 |v| / decel
    np.testing.assert_allclose(pts[-1], plan.state(1.5)[0] + v_end / np.linalg.norm(v_end) * stop_len, atol=1e-9)


def curving(speed: float = 1.1) -> Trajectory:
    """A 3 s plan from START at ``speed`` along +x, turning left to end 2 m ahead and 2 m to the left."""
    head = quintic.head_from_state(START, np.array([speed, 0.0, 0.0]), np.zeros(3))
    tail = quintic.solve_boundary(head, START + np.array([2.0, 2.0, 0.0]), np.array([0.0, speed, 0.0]),
                                  np.zeros(3), 3.0)
    return Trajectory.single(0.0, quintic.from_head_tail(head, tail), 3.0, "test")


def _margin(traj: Trajectory, clearance) -> float:
    return float(clearance(traj.sample(np.linspace(traj.stamp_s, traj.end_s, 50))).min())


def test_a_stop_follows_the_plan_round_an_obstacle_that_a_straight_stop_would_hit():
    plan = curving()
    PLAN_OR_STRAIGHT = FallbackConfig(keep_min_s=10.0, hold_clearance_m=0.0)  # the two stops alone, none aside
    cfg = FallbackConfig()
    straight_stop = brake(0.0, *plan.state(0.0), cfg)  # the stop straight along the velocity
    end_straight = straight_stop.sample(straight_stop.end_s)[0]
    # A pillar just right of where the straight stop ends: the plan turns left, away from it.
    right_of_it = pillar(end_straight[:2] + np.array([0.1, -0.35]))
    assert _margin(straight_stop, right_of_it) < 0.1
    stop = fallback(plan, 0.0, PLAN_OR_STRAIGHT, right_of_it)  # too little plan left: a stop
    assert stop.planner == "brake" and _margin(stop, right_of_it) > _margin(straight_stop, right_of_it) + 0.05
    np.testing.assert_allclose(stop.state(0.0)[0], plan.state(0.0)[0], atol=1e-9)  # from the reference state
    np.testing.assert_allclose(stop.state(0.0)[1], plan.state(0.0)[1], atol=1e-9)
    np.testing.assert_allclose(stop.state(stop.end_s)[1], 0.0, atol=1e-9)  # to rest
    assert stop.duration_s == straight_stop.duration_s  # the same deceleration
    np.testing.assert_allclose(stop.sample(stop.end_s)[0], plan.sample(stop.duration_s / 2.0)[0], atol=1e-9)
    # Without a map the plan's stop is taken; where the pillar stands on the plan's side, the straight one is.
    assert np.allclose(fallback(plan, 0.0, PLAN_OR_STRAIGHT).sample(stop.end_s), stop.sample(stop.end_s))
    on_the_plan = pillar(stop.sample(stop.end_s)[0][:2] + np.array([0.0, 0.3]))
    chosen = fallback(plan, 0.0, PLAN_OR_STRAIGHT, on_the_plan)
    np.testing.assert_allclose(chosen.sample(chosen.end_s), straight_stop.sample(straight_stop.end_s), atol=1e-9)


BACK_OFF = FallbackConfig(hold_clearance_m=0.55, hold_reach_m=0.5)


def test_a_hold_too_near_an_obstacle_backs_off_to_where_it_is_clear_enough_and_stays():
    near = pillar((0.0, 0.65))  # 0.35 m from START, under the hold's 0.55 m
    hold = Trajectory.hold(0.0, START)
    move = fallback(hold, 2.0, BACK_OFF, near)
    assert move is not hold and move.planner == "hold" and move.stamp_s == 2.0
    end = move.sample(np.array([move.end_s]))[0]
    assert 0.55 - 1e-9 <= near(end[None])[0] < 0.55 + 0.5 / 5 + 1e-9  # the nearest ring that is clear enough
    assert end[2] == START[2] and end[1] < START[1]  # at the same altitude, away from the pillar
    path = move.sample(2.0 + np.linspace(0.0, move.duration_s, 50))
    assert near(path).min() >= 0.35 - 1e-6  # never nearer on the way
    np.testing.assert_allclose(move.state(2.0)[1], 0.0, atol=1e-9)  # from rest...
    np.testing.assert_allclose(move.state(move.end_s)[1], 0.0, atol=1e-9)  # ...to rest
    assert fallback(move, 2.5, BACK_OFF, near) is move  # under way: kept
    assert fallback(move, move.end_s + 0.5, BACK_OFF, near) is move  # arrived and clear: kept


def test_a_hold_stays_where_it_is_clear_enough_when_the_back_off_is_off_or_while_braking():
    near = pillar((0.0, 0.65))
    hold = Trajectory.hold(0.0, START)
    assert fallback(hold, 2.0, FallbackConfig(hold_clearance_m=0.0), near) is hold  # 0: off
    assert fallback(hold, 2.0, BACK_OFF, pillar((0.0, 1.0))) is hold  # 0.7 m: clear enough
    assert fallback(hold, 2.0, BACK_OFF) is hold  # no map to judge on
    stop = brake(0.0, START, np.array([0.8, 0.0, 0.0]), np.zeros(3), BACK_OFF)
    assert fallback(stop, 0.5, BACK_OFF, near) is stop  # still stopping


def test_a_hold_with_no_clearer_point_within_reach_stays():
    def slot(pts):  # 0.35 m everywhere (a long slot seen from its middle): nowhere within reach is clearer
        return np.full(len(pts), 0.35)

    hold = Trajectory.hold(0.0, START)
    assert fallback(hold, 2.0, BACK_OFF, slot) is hold


def test_a_hold_in_a_narrow_gap_moves_to_the_clearest_point_within_reach():
    def gap(pts):  # a 0.9 m wide corridor along x, the hold 0.3 m off its centre line
        return 0.45 - np.abs(pts[:, 1] - 0.3)

    hold = Trajectory.hold(0.0, START)
    move = fallback(hold, 2.0, BACK_OFF, gap)
    end = move.sample(np.array([move.end_s]))[0]
    assert abs(end[1] - 0.3) < 0.5 / 5 / 2 + 0.05  # the centre line (within a ring's sampling)
    assert gap(end[None])[0] > gap(START[None])[0]


def test_with_a_hold_clearance_the_brake_ends_aside_of_an_obstacle_it_would_stop_near():
    ahead = pillar((0.55, 0.0), radius=0.2)  # the straight stop from 0.8 m/s ends 0.24 m short of it
    v = np.array([0.8, 0.0, 0.0])
    straight_stop = brake(0.0, START, v, np.zeros(3), FallbackConfig(hold_clearance_m=0.0), clearance=ahead)
    aside = brake(0.0, START, v, np.zeros(3), BACK_OFF, clearance=ahead)
    ts = np.linspace(0.0, aside.duration_s, 30)
    assert ahead(aside.sample(ts)).min() > ahead(straight_stop.sample(ts)).min() + 0.05
    assert aside.duration_s == straight_stop.duration_s  # the same deceleration time
    clear = pillar((0.0, 3.0))
    far = brake(0.0, START, v, np.zeros(3), BACK_OFF, clearance=clear)  # clear enough: the straight stop
    np.testing.assert_allclose(far.sample(np.array([far.end_s]))[0], START + v * far.duration_s / 2.0, atol=1e-9)
