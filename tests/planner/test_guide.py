"""The guided local target (D35): turned round what blocks the straight way, left alone where nothing does."""

from __future__ import annotations

import numpy as np

from planner.dt.guide import guided_target, in_sight
from planner.localgrid import LocalGrid
from planner.observation import ObservationConfig, build_observation, window_origin
from sim.world import World, WorldSpec, box, cylinder

OBS_CFG = ObservationConfig()
START = np.array([10.0, 10.0, -1.5])
GOAL = np.array([30.0, 10.0, -1.5])


def observe(obstacles: list[dict], pos: np.ndarray = START) -> tuple[World, object]:
    world = World(WorldSpec("test", 0, {}, tuple(START), tuple(GOAL), ((0.0, 40.0), (0.0, 20.0)), tuple(obstacles)))
    origin = window_origin(pos, OBS_CFG.shape, OBS_CFG.res_m)
    o_map = world.occupancy(origin, OBS_CFG.shape, OBS_CFG.res_m).astype(np.uint8)
    obs = build_observation(3.0, o_map, origin, pos, np.zeros(3), np.zeros(3), GOAL, OBS_CFG)
    return world, obs


def along(pos: np.ndarray, target: np.ndarray, length_m: float) -> np.ndarray:
    u = (target - pos) / np.linalg.norm(target - pos)
    return pos + np.linspace(0.0, length_m, 60)[:, None] * u


def test_a_pillar_on_the_straight_way_turns_the_target_round_it_at_the_same_distance():
    world, obs = observe([cylinder((12.0, 10.0), 0.5, 4.0)])
    target = guided_target(obs, 0.35)
    assert target is not None
    straight = obs.local_target_ned_m
    assert np.linalg.norm(target[:2] - START[:2]) == np.linalg.norm(straight[:2] - START[:2])
    assert target[2] == straight[2]
    assert abs(target[1] - START[1]) > 0.5  # to one side of the pillar
    # Flying straight at it passes the pillar: the first 3 m keep clear of its surface by most of the margin.
    assert world.distance(along(START, target, 3.0)).min() > 0.25
    assert world.distance(along(START, straight, 3.0)).min() < 0.25  # the straight way collides


def test_a_clear_straight_way_or_an_obstacle_beside_it_leaves_the_target_alone():
    assert guided_target(observe([])[1], 0.35) is None
    assert guided_target(observe([cylinder((13.0, 12.0), 0.5, 4.0)])[1], 0.35) is None


def test_a_vehicle_already_inside_the_margin_is_led_out_not_into_the_pillar():
    pillar = np.array([11.0, 10.0])
    pos = np.array([10.35, 10.0, -1.5])  # 0.15 m from the surface, the goal straight behind it
    world, obs = observe([cylinder(tuple(pillar), 0.5, 4.0)], pos)
    target = guided_target(obs, 0.35)
    assert target is not None
    u = (target[:2] - pos[:2]) / np.linalg.norm(target[:2] - pos[:2])
    to_pillar = (pillar - pos[:2]) / np.linalg.norm(pillar - pos[:2])
    assert float(u @ to_pillar) < np.cos(np.radians(45.0))
    assert world.distance(along(pos, target, 2.0)).min() >= world.distance(pos[None])[0] - 0.05


def test_a_wall_across_the_whole_window_gives_no_way_round():
    _, obs = observe([box((12.0, 10.0), (0.2, 20.0), 0.0, 4.0)])
    assert guided_target(obs, 0.35) is None


def test_sight_keeps_the_margin_or_never_comes_closer_than_the_start():
    _, obs = observe([cylinder((12.0, 10.0), 0.5, 4.0)])
    grid = LocalGrid.from_observation(obs)
    assert not in_sight(grid, START[:2], np.array([14.0, 10.0]), 0.35)
    assert in_sight(grid, START[:2], np.array([14.0, 12.5]), 0.35)
    near = np.array([11.3, 10.9])  # inside the margin already: moving away is in sight, moving in is not
    assert in_sight(grid, near, np.array([11.3, 13.0]), 0.35)
    assert not in_sight(grid, near, np.array([12.0, 10.0]), 0.35)


def test_the_dt_is_shown_the_guided_target_and_judged_against_it(model):
    from planner.dt.policy import DTPlanner, DTRuntimeConfig

    _, _, out = model
    _, obs = observe([cylinder((12.0, 10.0), 0.5, 4.0)])
    shown = {}
    for c in (0.0, 0.35):
        p = DTPlanner(out, cfg=DTRuntimeConfig(guide_clearance_m=c))  # no gate: every plan passes
        p.reset(GOAL)
        result = p.plan(obs)
        shown[c] = (result.guided, np.array(p._ctx[-1][2]))
    assert shown[0.0][0] is False and np.allclose(shown[0.0][1], obs.o_target)
    guided = guided_target(obs, 0.35)
    assert shown[0.35][0] is True
    assert np.allclose(shown[0.35][1][:2], (guided - START)[:2])
    speed = np.linalg.norm(obs.target_vel_ned_m_s)
    vel = shown[0.35][1][6:9]
    assert np.isclose(np.linalg.norm(vel), speed) and vel[1] * (guided[1] - START[1]) > 0


def test_a_turned_target_stays_inside_a_small_window():
    cfg = ObservationConfig(shape=(40, 40, 10))  # +-2 m: the straight target, diagonal, lies 2.26 m out
    goal = np.array([30.0, 30.0, -1.5])
    world = World(WorldSpec("test", 0, {}, tuple(START), tuple(goal), ((0.0, 40.0), (0.0, 40.0)),
                            (cylinder((11.0, 11.0), 0.4, 4.0),)))
    origin = window_origin(START, cfg.shape, cfg.res_m)
    o_map = world.occupancy(origin, cfg.shape, cfg.res_m).astype(np.uint8)
    obs = build_observation(3.0, o_map, origin, START, np.zeros(3), np.zeros(3), goal, cfg)
    target = guided_target(obs, 0.35)
    assert target is not None
    assert np.abs(target[:2] - START[:2]).max() <= 2.0 - 0.2 + 1e-9
    assert np.linalg.norm(target[:2] - START[:2]) < np.linalg.norm(obs.local_target_ned_m[:2] - START[:2])
