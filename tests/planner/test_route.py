"""The guided local target (D35): turned round what blocks the straight way, left alone where nothing does."""

from __future__ import annotations

import numpy as np

from planner.localgrid import LocalGrid
from planner.observation import ObservationConfig, build_observation, window_origin
from planner.route import in_sight, route_target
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
    target = route_target(obs, 0.35)
    assert target is not None
    straight = obs.local_target_ned_m
    assert np.linalg.norm(target[:2] - START[:2]) == np.linalg.norm(straight[:2] - START[:2])
    assert target[2] == straight[2]
    assert abs(target[1] - START[1]) > 0.5  # to one side of the pillar
    # Flying straight at it passes the pillar: the first 3 m keep clear of its surface by most of the margin.
    assert world.distance(along(START, target, 3.0)).min() > 0.25
    assert world.distance(along(START, straight, 3.0)).min() < 0.25  # the straight way collides


def test_a_clear_straight_way_or_an_obstacle_beside_it_leaves_the_target_alone():
    assert route_target(observe([])[1], 0.35) is None
    assert route_target(observe([cylinder((13.0, 12.0), 0.5, 4.0)])[1], 0.35) is None


def test_a_vehicle_already_inside_the_margin_is_led_out_not_into_the_pillar():
    pillar = np.array([11.0, 10.0])
    pos = np.array([10.35, 10.0, -1.5])  # 0.15 m from the surface, the goal straight behind it
    world, obs = observe([cylinder(tuple(pillar), 0.5, 4.0)], pos)
    target = route_target(obs, 0.35)
    assert target is not None
    u = (target[:2] - pos[:2]) / np.linalg.norm(target[:2] - pos[:2])
    to_pillar = (pillar - pos[:2]) / np.linalg.norm(pillar - pos[:2])
    assert float(u @ to_pillar) < np.cos(np.radians(45.0))
    assert world.distance(along(pos, target, 2.0)).min() >= world.distance(pos[None])[0] - 0.05


def test_a_wall_across_the_whole_window_gives_no_way_round():
    _, obs = observe([box((12.0, 10.0), (0.2, 20.0), 0.0, 4.0)])
    assert route_target(obs, 0.35) is None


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
    guided = route_target(obs, 0.35)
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
    target = route_target(obs, 0.35)
    assert target is not None
    assert np.abs(target[:2] - START[:2]).max() <= 2.0 - 0.2 + 1e-9
    assert np.linalg.norm(target[:2] - START[:2]) < np.linalg.norm(obs.local_target_ned_m[:2] - START[:2])


def test_the_observation_routes_its_own_target_for_every_planner():
    from planner.observation import with_struck
    from planner.straight import StraightConfig, StraightPlanner

    _, straight_obs = observe([cylinder((12.0, 10.0), 0.5, 4.0)])
    routed_cfg = ObservationConfig(route_clearance_m=0.35)
    origin = straight_obs.map_origin_ned_m
    struck = np.zeros_like(straight_obs.o_map, dtype=bool)
    obs = build_observation(3.0, straight_obs.o_map, origin, START, np.zeros(3), np.zeros(3), GOAL, routed_cfg,
                            o_struck=struck)
    want = route_target(straight_obs, 0.35)
    assert np.allclose(obs.local_target_ned_m, want)
    assert np.isclose(np.linalg.norm(obs.target_vel_ned_m_s), routed_cfg.target_speed_m_s)
    assert obs.target_vel_ned_m_s[1] * (want[1] - START[1]) > 0  # toward the turned target
    # The map with the struck cells, which the gate judges on, carries the same target and the same grid.
    assert np.allclose(with_struck(obs).local_target_ned_m, want)
    assert LocalGrid.from_observation(with_struck(obs)) is LocalGrid.from_observation(with_struck(obs))
    # A planner that only flies toward the local target flies round the pillar.
    plan = StraightPlanner(StraightConfig()).plan(obs).trajectory
    end = plan.state(obs.stamp_s + 2.0)[0]
    assert abs(end[1] - START[1]) > 0.2 and np.sign(end[1] - START[1]) == np.sign(want[1] - START[1])
    # Off, or with nothing in the way, the target stays on the straight segment.
    assert np.allclose(straight_obs.local_target_ned_m, START + np.array([4.5, 0.0, 0.0]))
    _, clear = observe([])
    clear_routed = build_observation(3.0, clear.o_map, clear.map_origin_ned_m, START, np.zeros(3), np.zeros(3),
                                     GOAL, routed_cfg)
    assert np.allclose(clear_routed.local_target_ned_m, clear.local_target_ned_m)


def test_struck_cells_turn_the_route_as_the_gate_would_judge_them():
    _, empty = observe([])
    struck = np.zeros_like(empty.o_map, dtype=bool)
    cells = LocalGrid.from_observation(empty).to_cell(np.array([[12.0, 10.0]]))[0]
    struck[cells[0] - 3:cells[0] + 4, cells[1] - 3:cells[1] + 4, :] = True  # a struck block on the straight way
    obs = build_observation(3.0, empty.o_map, empty.map_origin_ned_m, START, np.zeros(3), np.zeros(3), GOAL,
                            ObservationConfig(route_clearance_m=0.35), o_struck=struck)
    assert abs(obs.local_target_ned_m[1] - START[1]) > 0.3
