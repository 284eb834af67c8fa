"""A property of the safety gate (Hypothesis): whatever the obstacle and the plan, a plan the gate passes from a
start that keeps the margin never comes closer to a mapped obstacle than the margin (less the allowed dip), at
any moment of its checked span — not only at the points the gate samples."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner import quintic
from planner.localgrid import LocalGrid
from planner.observation import ObservationConfig, build_observation
from planner.trajectory import Trajectory
from safety.gate import Gate, GateConfig

OBS_CFG = ObservationConfig()
ORIGIN = np.array([-3.9, -3.9, -1.9])
GOAL = np.array([20.0, 1.0, -1.5])
CFG = GateConfig()
DENSE = 300
SLACK_M = 0.06
"""The gate samples the checked span at 16 points (≤ 0.11 m apart at its speed limit): between two of them a
straight plan passes at most this much closer to a corner."""


@settings(max_examples=200, deadline=None)
@given(row=st.integers(30, 70), col=st.integers(30, 70), size=st.integers(1, 6),
       start=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)),
       vel=st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)),
       end=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), rest_to_rest=st.booleans())
def test_a_passed_plan_keeps_the_margin_all_along_its_checked_span(row, col, size, start, vel, end, rest_to_rest):
    o_map = np.zeros(OBS_CFG.shape, np.uint8)
    o_map[row:row + size, col:col + size, :] = 1  # a pillar, full height
    pos = np.array([*start, -1.5])
    v = np.array([*vel, 0.0]) if not rest_to_rest else np.zeros(3)
    obs = build_observation(0.0, o_map, ORIGIN, pos, v, np.zeros(3), GOAL, OBS_CFG, None)
    head = quintic.head_from_state(pos, v, np.zeros(3))
    tail = quintic.solve_boundary(head, pos + np.array([*end, 0.0]), np.zeros(3), np.zeros(3), 2.0) \
        if rest_to_rest else np.zeros((3, 3))
    plan = Trajectory.single(0.0, quintic.from_head_tail(head, tail), 2.0, "test")
    grid = LocalGrid.from_observation(obs)
    d0 = float(grid.distance(pos[None, :2])[0])
    assume(d0 >= CFG.min_clearance_m)
    if Gate(CFG).check(plan, obs) is not None:
        return
    t = np.linspace(0.0, min(CFG.check_s, plan.duration_s), DENSE)
    d = grid.distance(plan.sample(t)[:, :2])
    assert d.min() >= CFG.min_clearance_m - CFG.dip_m - SLACK_M, (d.min(), d0)
