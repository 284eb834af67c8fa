"""The local target on the route (D35, D78): turned round what blocks the straight way, left alone where nothing
does, and shown to every planner alike."""

from __future__ import annotations

import numpy as np

from planner.localgrid import LocalGrid
from planner.observation import ObservationConfig, build_observation, window_origin, with_struck
from planner.route import in_sight, route_target, routed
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


def test_routed_turns_the_target_and_its_velocity_and_shares_the_maps():
    _, obs = observe([cylinder((12.0, 10.0), 0.5, 4.0)])
    obs = build_observation(3.0, obs.o_map, obs.map_origin_ned_m, START, np.zeros(3), np.zeros(3), GOAL, OBS_CFG,
                            o_struck=np.zeros_like(obs.o_map, dtype=bool))
    new = routed(obs, 0.35)
    want = route_target(obs, 0.35)
    assert np.allclose(new.local_target_ned_m, want)
    assert np.isclose(np.linalg.norm(new.target_vel_ned_m_s), OBS_CFG.target_speed_m_s)
    assert new.target_vel_ned_m_s[1] * (want[1] - START[1]) > 0  # toward the turned target
    assert np.allclose(new.o_target[:2], (want - START)[:2])  # what a model reads
    # The map with the struck cells, which the gate judges on, carries the same target and the same grid.
    assert np.allclose(with_struck(new).local_target_ned_m, want)
    assert LocalGrid.from_observation(with_struck(new)) is LocalGrid.from_observation(with_struck(obs))
    # Off, or with nothing in the way, the observation is left as it was built.
    assert routed(obs, 0.0) is obs
    _, clear = observe([])
    assert routed(clear, 0.35) is clear


def test_struck_cells_turn_the_route_as_the_gate_would_judge_them():
    _, empty = observe([])
    struck = np.zeros_like(empty.o_map, dtype=bool)
    cells = LocalGrid.from_observation(empty).to_cell(np.array([[12.0, 10.0]]))[0]
    struck[cells[0] - 3:cells[0] + 4, cells[1] - 3:cells[1] + 4, :] = True  # a struck block on the straight way
    obs = build_observation(3.0, empty.o_map, empty.map_origin_ned_m, START, np.zeros(3), np.zeros(3), GOAL,
                            OBS_CFG, o_struck=struck)
    assert routed(empty, 0.35) is empty
    assert abs(routed(obs, 0.35).local_target_ned_m[1] - START[1]) > 0.3


def test_a_simulated_flight_shows_every_planner_the_route():
    """A planner that only cruises toward its local target passes a pillar on the straight way with the route,
    and is shown the turned target on the steps it is blocked; without the route it never gets past the pillar."""
    from dataclasses import replace

    from planner.straight import StraightConfig, StraightPlanner
    from sim.dynamics import DynamicsConfig
    from sim.oracle import OracleSensing
    from sim.rollout import EpisodeConfig, fly

    world = World(WorldSpec("test", 0, {}, tuple(START), (16.0, 10.0, -1.5), ((0.0, 40.0), (0.0, 20.0)),
                            (cylinder((12.5, 10.0), 0.5, 4.0),)))
    outcomes, turned = {}, {}
    for clearance in (0.0, 0.35):
        cfg = replace(OBS_CFG, route_clearance_m=clearance)
        seen: list = []
        log = fly(world, StraightPlanner(StraightConfig()), OracleSensing(world, cfg), cfg,
                  EpisodeConfig(time_limit_s=30.0), DynamicsConfig(), seed=0,
                  on_step=lambda obs, _new, _state, seen=seen: seen.append(obs))
        outcomes[clearance] = log.outcome
        turned[clearance] = sum(abs(o.local_target_ned_m[1] - o.pos_ned_m[1]) > 0.2 for o in seen)
    assert outcomes[0.35] == "goal" and outcomes[0.0] != "goal"
    assert turned[0.0] == 0 and turned[0.35] > 0


def test_a_turned_target_keeps_the_clearance_it_was_routed_with():
    """In a random world every turned target lies where the straight way to it keeps the clearance (or, from a
    start already inside it, never comes closer): none is carried past its path vertex beside an obstacle."""
    from sim.worlds import WorldsConfig, make_world

    world = World(make_world("random", 1000, WorldsConfig()))
    start, goal = np.asarray(world.start, float), np.asarray(world.goal, float)
    turned = 0
    for f in np.linspace(0.0, 0.9, 40):
        pos = start + f * (goal - start)
        if world.distance(pos[None])[0] < 0.3:
            continue
        origin = window_origin(pos, OBS_CFG.shape, OBS_CFG.res_m)
        o_map = world.occupancy(origin, OBS_CFG.shape, OBS_CFG.res_m).astype(np.uint8)
        obs = build_observation(3.0, o_map, origin, pos, np.zeros(3), np.zeros(3), goal, OBS_CFG)
        target = route_target(obs, 0.35)
        if target is None:
            continue
        turned += 1
        grid = LocalGrid.from_observation(obs)
        start_d = float(grid.distance(pos[None, :2])[0])
        assert in_sight(grid, pos[:2], target[:2], 0.35)
        assert float(grid.distance(target[None, :2])[0]) >= min(0.35, start_d) - 1e-6
        assert np.linalg.norm(target[:2] - pos[:2]) <= np.linalg.norm(obs.local_target_ned_m[:2] - pos[:2]) + 1e-9
    assert turned >= 10  # the random world blocks most straight ways
