import numpy as np
import pytest

from planner.observation import ObservationConfig, build_observation, local_target, window_origin


def test_window_is_snapped_and_puts_the_vehicle_in_the_centre_cell():
    cfg = ObservationConfig()
    for pos in ([3.04, -7.93, -1.51], [0.0, 0.0, -1.5], [12.99, 5.01, -2.05]):
        origin = window_origin(np.array(pos), cfg.shape, cfg.res_m)
        cell = np.floor((np.array(pos) - origin) / cfg.res_m + 1e-9).astype(int)
        assert cell.tolist() == [50, 50, 5]
        np.testing.assert_allclose(origin / cfg.res_m, np.round(origin / cfg.res_m), atol=1e-9)


def test_local_target_is_capped_by_horizon_and_window():
    cfg = ObservationConfig(horizon_m=4.5)
    pos = np.array([0.0, 0.0, -1.5])
    np.testing.assert_allclose(local_target(pos, np.array([30.0, 0.0, -1.5]), cfg), [4.5, 0.0, -1.5])
    np.testing.assert_allclose(local_target(pos, np.array([2.0, 1.0, -1.5]), cfg), [2.0, 1.0, -1.5])
    # A goal far below: the 1 m tall window limits how far along that direction the target can be.
    t = local_target(pos, np.array([3.0, 0.0, 10.0]), cfg)
    assert abs(t[2] - pos[2]) <= 0.5 - cfg.window_margin_m


def test_o_target_layout_is_the_papers():
    cfg = ObservationConfig()
    obs = build_observation(1.0, np.zeros(cfg.shape, np.uint8), np.zeros(3), np.array([0.0, 0.0, -1.5]),
                            np.array([0.1, 0.2, 0.0]), np.array([0.3, 0.0, 0.1]), np.array([10.0, 0.0, -1.5]), cfg)
    ot = obs.o_target
    assert ot.shape == (12,)
    np.testing.assert_allclose(ot[0:3], [4.5, 0, 0])  # target - position
    np.testing.assert_allclose(ot[3:6], [0.1, 0.2, 0.0])  # velocity
    np.testing.assert_allclose(ot[6:9], [0.8, 0, 0])  # target velocity: 0.8 m/s toward the target
    np.testing.assert_allclose(ot[9:12], [0.3, 0.0, 0.1])  # acceleration


def test_wrong_map_shape_is_an_error_naming_the_expected_shape():
    cfg = ObservationConfig()
    with pytest.raises(ValueError, match=r"\(100, 100, 10\)"):
        build_observation(0.0, np.zeros((10, 10, 10)), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                          np.ones(3), cfg)


def test_one_observation_gets_one_clearance_grid():
    import dataclasses

    from planner.localgrid import LocalGrid
    from sim.scenes import observe, scene
    from sim.world import cylinder

    obs = observe(scene([cylinder((12.0, 10.0), 0.4, 4.0)]), (10.0, 10.0, -1.5))
    grid = LocalGrid.from_observation(obs)
    assert LocalGrid.from_observation(obs) is grid  # the planner, its retries and the fallback share it
    moved = dataclasses.replace(obs, o_map=np.zeros_like(obs.o_map))
    assert LocalGrid.from_observation(moved) is not grid
    assert LocalGrid.from_observation(moved).distance(np.array([[11.0, 10.0]]))[0] > 100  # its own map
