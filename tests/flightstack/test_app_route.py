"""The application's plan step shows its planner the local target on the route, as the simulated flight does
(D78), and the gate judges the same observation."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from flightstack.app_stages import StagesMixin
from flightstack.onboard_config import OnboardConfig
from planner.observation import build_observation, window_origin
from planner.protocol import PlanResult
from planner.route import route_target
from sim.world import World, WorldSpec, cylinder

START = np.array([10.0, 10.0, -1.5])
GOAL = np.array([30.0, 10.0, -1.5])


class _Seen:
    name = "seen"

    def __init__(self) -> None:
        self.shown = []

    def plan(self, obs):
        self.shown.append(obs)
        return PlanResult(None, self.name)


def test_the_planner_thread_routes_the_observation_it_plans_on_and_returns_it():
    cfg = OnboardConfig()
    ocfg = cfg.observation
    world = World(WorldSpec("test", 0, {}, tuple(START), tuple(GOAL), ((0.0, 40.0), (0.0, 20.0)),
                            (cylinder((12.0, 10.0), 0.5, 4.0),)))
    origin = window_origin(START, ocfg.shape, ocfg.res_m)
    o_map = world.occupancy(origin, ocfg.shape, ocfg.res_m).astype(np.uint8)
    obs = build_observation(3.0, o_map, origin, START, np.zeros(3), np.zeros(3), GOAL, ocfg)
    planner = _Seen()
    app = SimpleNamespace(cfg=cfg, _planner=planner)
    flown_obs, result = StagesMixin._route_and_plan(app, obs)
    assert ocfg.route_clearance_m > 0  # on by default onboard
    assert planner.shown == [flown_obs] and result.planner == "seen"
    assert np.allclose(flown_obs.local_target_ned_m, route_target(obs, ocfg.route_clearance_m))
    assert abs(flown_obs.local_target_ned_m[1] - START[1]) > 0.5  # turned round the pillar
    assert np.allclose(obs.local_target_ned_m[1], START[1])  # the straight one it was built with
