import numpy as np
import pytest

from sim.world import World
from sim.worlds import WorldsConfig, make_world


@pytest.mark.parametrize("suite", ["grid", "random"])
def test_same_seed_same_world_and_other_seed_other_world(suite):
    a, b, c = make_world(suite, 7), make_world(suite, 7), make_world(suite, 8)
    assert a.dumps() == b.dumps()
    assert a.dumps() != c.dumps()


@pytest.mark.parametrize("suite", ["grid", "random"])
def test_start_and_goal_are_apart_and_clear(suite):
    cfg = WorldsConfig()
    for seed in range(1000, 1010):
        spec = make_world(suite, seed, cfg)
        w = World(spec)
        assert 29.0 <= np.linalg.norm(w.goal - w.start) <= 34.0
        assert w.distance(np.stack([w.start, w.goal])).min() >= cfg.layout.clear_radius_m - 1e-9
        assert w.goal[0] > w.start[0]  # opposite sides along x


def test_grid_spacing_is_drawn_from_range_and_pillars_are_on_a_lattice():
    spacings = []
    for seed in range(20):
        spec = make_world("grid", seed)
        s = spec.params["spacing_m"]
        spacings.append(s)
        xs = np.unique(np.round([o["center_m"][0] for o in spec.obstacles], 6))
        np.testing.assert_allclose(np.diff(xs), s, atol=1e-6)
    assert 2.0 <= min(spacings) and max(spacings) <= 4.0
    assert max(spacings) - min(spacings) > 1.0


def test_random_world_has_paper_obstacle_count_and_gap():
    cfg = WorldsConfig()
    for seed in range(1000, 1005):
        spec = make_world("random", seed, cfg)
        assert 300 <= len(spec.obstacles) <= 400
        w = World(spec)
        d = np.hypot(*(w.center[:, None, :] - w.center[None, :, :]).transpose(2, 0, 1))
        gap = d - w.bound_r[:, None] - w.bound_r[None, :]
        np.fill_diagonal(gap, np.inf)
        assert gap.min() >= cfg.random.min_gap_m - 1e-9
        kinds = {o["type"] for o in spec.obstacles}
        assert kinds == {"cylinder", "box"}


def test_straight_line_flight_would_hit_obstacles():
    # The worlds must need real avoidance: the straight segment from start to goal passes through obstacles.
    for suite in ("grid", "random"):
        hits = 0
        for seed in range(1000, 1010):
            w = World(make_world(suite, seed))
            line = np.linspace(w.start, w.goal, 600)
            hits += bool(w.collides(line, 0.25).any())
        assert hits >= 8, suite


def test_unknown_suite_names_the_choices():
    with pytest.raises(ValueError, match="grid, random"):
        make_world("forest", 1)
