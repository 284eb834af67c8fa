import math

import numpy as np
import pytest

from perception.frames import CameraMount, quat_from_yaw
from perception.pointcloud import DepthToCloud, PointCloudConfig
from perception.types import Pose
from perception.voxelmap import RollingVoxelMap, VoxelMapConfig
from planner.observation import window_origin

RES = 0.1
POS = np.array([2.03, -1.27, -1.55])  # deliberately off the cell grid
TO_CLOUD = DepthToCloud(PointCloudConfig(), CameraMount(offset_frd_m=(0.0, 0.0, 0.0)))


def _pose(pos=POS, yaw=0.0, t=0.0):
    return Pose(t, np.asarray(pos, float), quat_from_yaw(yaw))


def _integrate(m, frame, pose, times=1):
    m.move_to(pose.pos_ned_m)
    for _ in range(times):
        m.integrate(TO_CLOUD(frame, pose))


def _occupied_world_cells(m):
    return {tuple(c) for c in np.argwhere(m.occupied()) + m.corner_cell}


def test_wall_at_known_distance_lands_in_the_right_cells(wall_frame):
    m = RollingVoxelMap()
    _integrate(m, wall_frame(3.0), _pose(), times=3)
    occ = np.argwhere(m.occupied())
    expected_i = math.floor((POS[0] + 3.0) / RES) - m.corner_cell[0]
    assert len(occ) > 500  # a wall, 2 × tan(43.5°) × 3 m wide, clipped to the 1 m tall window
    assert np.all(np.abs(occ[:, 0] - expected_i) <= 1)
    # Columns across the wall, and all 10 layers of the window, are hit.
    assert len(np.unique(occ[:, 1])) > 50 and len(np.unique(occ[:, 2])) == 10
    # The space between camera and wall was cleared, and is known free.
    lo = m.log_odds()
    assert np.all(lo[m.shape[0] // 2 + 10: expected_i - 1, 45:55, :] < 0)  # from 1 m on, the frustum spans 1 m
    assert np.all(lo[m.shape[0] // 2 + 2: expected_i - 1, 48:52, 5] < 0)  # the camera's layer, from 0.2 m on


def test_unknown_stays_free_and_three_hits_make_occupied(wall_frame):
    m = RollingVoxelMap()
    _integrate(m, wall_frame(3.0), _pose(), times=2)
    assert not m.occupied().any() and m.known().any()  # p = 0.5 + two hits ≈ 0.78 < 0.80
    _integrate(m, wall_frame(3.0), _pose())
    assert m.occupied().any()


def test_obstacle_that_leaves_is_cleared_within_a_few_frames(wall_frame):
    m = RollingVoxelMap()
    _integrate(m, wall_frame(3.0), _pose(), times=10)  # saturated at the upper clamp
    assert m.occupied().sum() > 500
    remaining = []
    for _ in range(3):
        _integrate(m, wall_frame(8.0), _pose())  # the wall has gone: nothing within range
        remaining.append(int(m.occupied().sum()))
    assert remaining[0] > 0 and remaining[1:] == [0, 0]  # two misses clear a saturated cell


def test_moving_the_window_keeps_world_fixed_cells_in_place(wall_frame):
    m = RollingVoxelMap()
    _integrate(m, wall_frame(3.0), _pose(), times=3)
    before = _occupied_world_cells(m)
    lo_before = {tuple(c): v for c, v in zip(np.argwhere(m.known()) + m.corner_cell, m.log_odds()[m.known()])}
    m.move_to(POS + np.array([0.73, -0.41, 0.12]))  # a shift along every axis
    after = _occupied_world_cells(m)
    corner, shape = m.corner_cell, np.array(m.shape)
    still_inside = {c for c in before if np.all(np.array(c) >= corner) and np.all(np.array(c) < corner + shape)}
    assert len(still_inside) > 100 and after == still_inside
    lo = m.log_odds()
    for cell in list(lo_before)[::50]:
        w = np.array(cell) - corner
        if np.all(w >= 0) and np.all(w < shape):
            assert lo[tuple(w)] == lo_before[cell]
    # Cells that entered the window are unknown.
    known = m.known()
    assert not known[-7:].any() and not known[:, :4].any() and not known[:, :, -1].any()


def test_moving_far_forgets_everything(wall_frame):
    m = RollingVoxelMap()
    _integrate(m, wall_frame(3.0), _pose(), times=3)
    m.move_to(POS + np.array([50.0, 0.0, 0.0]))
    assert not m.known().any() and not m.occupied().any()


def test_zero_and_nan_depth_change_nothing(wall_frame, d455):
    m = RollingVoxelMap()
    _integrate(m, wall_frame(3.0), _pose(), times=3)
    lo, known = m.log_odds().copy(), m.known().copy()
    _integrate(m, wall_frame(0.0), _pose())
    m.integrate(TO_CLOUD.from_depth_m(np.full((480, 848), np.nan), d455, 0.0, _pose()))
    m.integrate_points(np.full((100, 3), np.nan), POS, np.full((5, 3), np.inf))
    m.integrate_points(np.empty((0, 3)), POS, None)
    np.testing.assert_array_equal(m.log_odds(), lo)
    np.testing.assert_array_equal(m.known(), known)


def test_bad_input_is_a_clear_error_and_does_not_break_the_map():
    m = RollingVoxelMap()
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        m.integrate_points(np.zeros((10, 2)), POS)
    with pytest.raises(ValueError, match="origin"):
        m.integrate_points(np.zeros((10, 3)), np.array([np.nan, 0.0, 0.0]))
    # A sensor outside the window: hits are kept, nothing is cleared, nothing crashes.
    m.move_to(POS)
    m.integrate_points(np.tile(POS + np.array([1.0, 0.0, 0.0]), (5, 1)), POS + np.array([20.0, 0.0, 0.0]))
    assert m.known().sum() == 1


def test_rays_along_a_grid_axis_and_on_the_window_faces():
    m = RollingVoxelMap()
    origin = np.array([2.5, -1.5, -1.5])  # exact in cell units, so that ray components come out exactly 0
    m.move_to(origin)
    # Returns level with the sensor (d_z = 0 exactly), straight ahead, sideways and straight up, some inside the
    # window and some beyond it.
    pts = origin + np.array([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0], [-7.0, 0.0, 0.0], [0.0, 0.0, -3.0], [0.0, 0.0, 0.0]])
    for _ in range(3):
        m.integrate_points(pts, origin)
    assert len(m.occupied_centers()) == 3  # the three inside the window (the sensor's own cell is a hit too)
    assert m.known().sum() > 3 * 20  # rays were traced, through the window to its faces
    corner = m.origin_ned_m
    m.integrate_points(pts, corner)  # a sensor exactly on the window's corner: rays along its faces
    assert np.all(np.isfinite(m.log_odds()))


def test_window_layout_matches_the_planner(wall_frame):
    m = RollingVoxelMap()
    _integrate(m, wall_frame(3.0), _pose(), times=3)
    o_map, origin = m.window(POS, (100, 100, 10), RES)
    np.testing.assert_allclose(origin, window_origin(POS, (100, 100, 10), RES))
    assert o_map.dtype == np.uint8 and o_map.shape == (100, 100, 10)
    # The vehicle is inside cell (50, 50, 5); an occupied cell's box contains a wall point.
    assert np.all(np.floor((POS - origin) / RES) == [50, 50, 5])
    i, j, k = np.argwhere(o_map)[0]
    lo = origin + np.array([i, j, k]) * RES
    assert lo[0] <= POS[0] + 3.0 + RES and POS[0] + 3.0 - RES <= lo[0] + RES
    # A window elsewhere shows the same world cells, shifted; cells outside the map are 0.
    o2, origin2 = m.window(POS + np.array([1.0, 0.0, 0.0]), (100, 100, 10), RES)
    shift = np.round((origin2 - origin) / RES).astype(int)
    np.testing.assert_array_equal(o2[: 100 - shift[0]], o_map[shift[0]:])
    assert not o2[100 - shift[0]:].any()
    with pytest.raises(ValueError, match="resolution"):
        m.window(POS, (100, 100, 10), 0.2)


def test_distance_queries():
    m = RollingVoxelMap(VoxelMapConfig(shape=(20, 20, 10)))
    m.move_to(np.zeros(3))
    assert np.isinf(m.distance(np.zeros((1, 3)))).all()
    target = np.array([0.55, 0.25, -0.05])
    for _ in range(3):
        m.integrate_points(target[None], np.zeros(3))
    centre = m.occupied_centers()
    assert len(centre) == 1
    q = np.array([[0.0, 0.0, 0.0], [0.55, -0.5, 0.0]])
    np.testing.assert_allclose(m.distance(q), np.linalg.norm(q - centre[0], axis=1))
    field = m.distance_field()
    assert field.min() == 0.0 and field.max() > 1.0


def test_yawed_camera_maps_into_ned(wall_frame):
    m = RollingVoxelMap()
    _integrate(m, wall_frame(2.0), _pose(yaw=math.pi / 2), times=3)  # facing east: the wall is at y + 2
    centres = m.occupied_centers()
    assert len(centres) > 300
    assert np.all(np.abs(centres[:, 1] - (POS[1] + 2.0)) <= 1.5 * RES)


def test_random_rays_never_break_the_map():
    rng = np.random.default_rng(11)
    m = RollingVoxelMap()
    for _ in range(30):
        # Coordinates on a 5 cm lattice: exact zeros and exact face hits are common, as are points far outside.
        origin = np.round(rng.uniform(-3, 3, 3) / 0.05) * 0.05
        m.move_to(origin)
        pts = origin + np.round(rng.uniform(-12, 12, (2000, 3)) / 0.05) * 0.05 * rng.choice([0.0, 1.0], (2000, 3))
        m.integrate_points(pts[:1500], origin, pts[1500:])
        assert np.all(np.isfinite(m.log_odds()))
    assert (m.log_odds() > 0).any() and (m.log_odds() < 0).any()  # hits and clearing both happened


def test_known_window_marks_what_the_rays_crossed_and_nothing_behind_them():
    m = RollingVoxelMap(VoxelMapConfig(shape=(40, 40, 10)))
    m.move_to(np.zeros(3))
    assert not m.known_window(np.zeros(3)).any()
    hit = np.array([1.05, 0.05, -0.05])  # one return 1 m north of the sensor
    m.integrate_points(hit[None], np.zeros(3))
    known = m.known_window(np.zeros(3))
    origin = m.window(np.zeros(3))[1]
    np.testing.assert_array_equal(known, m.known())  # the same window as the map's own
    cell = lambda p: tuple(np.floor((np.asarray(p) - origin) / RES).astype(int))  # noqa: E731
    for x in (0.05, 0.45, 0.85, 1.05):  # along the ray up to and including the return
        assert known[cell([x, 0.05, -0.05])]
    assert not known[cell([1.45, 0.05, -0.05])]  # behind the return
    assert not known[cell([0.45, 0.85, -0.05])]  # beside the ray
    # A window shifted off the map: the part outside it is not known.
    shifted = m.known_window(np.array([3.0, 0.0, 0.0]))
    assert shifted.sum() < known.sum() and not shifted[-20:].any()


def test_the_vehicles_swept_cells_count_as_known_without_changing_occupancy():
    m = RollingVoxelMap(VoxelMapConfig(shape=(40, 40, 10)))
    m.move_to(np.zeros(3))
    wall = np.array([0.35, 0.05, -0.05])
    for _ in range(3):
        m.integrate_points(wall[None], np.array([2.0, 0.05, -0.05]))  # seen from elsewhere: occupied
    before = m.occupied().copy()
    m.mark_known(np.array([0.05, 0.05, -0.05]), 0.25)
    known = m.known_window(np.zeros(3))
    origin = m.window(np.zeros(3))[1]
    cell = lambda p: tuple(np.floor((np.asarray(p) - origin) / RES).astype(int))  # noqa: E731
    assert known[cell([0.05, 0.05, -0.05])] and known[cell([0.25, 0.05, -0.05])] and known[cell([0.05, -0.15, -0.05])]
    assert not known[cell([0.05, 0.45, -0.05])]  # beyond the radius
    assert not known[cell([0.25, 0.25, -0.05])]  # the corner of the box, outside the ball
    np.testing.assert_array_equal(m.occupied(), before)
    m.mark_known(np.array([50.0, 0.0, 0.0]), 0.25)  # far outside the window: nothing to mark, no error
    np.testing.assert_array_equal(m.known_window(np.zeros(3)), known)


def test_a_struck_cell_stays_struck_when_rays_clear_it_and_is_forgotten_when_it_leaves():
    m = RollingVoxelMap(VoxelMapConfig(shape=(40, 40, 10)))
    m.move_to(np.zeros(3))
    edge = np.array([1.05, 0.05, -0.05])
    m.integrate_points(edge[None], np.zeros(3))  # one return at a pillar's edge, seen side-on
    for _ in range(3):  # later rays pass through that cell to a return behind it
        m.integrate_points(np.array([[1.85, 0.05, -0.05]]), np.zeros(3))
    origin = m.window(np.zeros(3))[1]
    cell = tuple(np.floor((edge - origin) / RES).astype(int))
    assert not m.window(np.zeros(3))[0][cell]  # the occupancy map has forgotten it
    struck = m.struck_window(np.zeros(3))
    assert struck[cell] and struck[tuple(np.floor((np.array([1.85, 0.05, -0.05]) - origin) / RES).astype(int))]
    assert struck.sum() == 2  # the cells the rays only crossed were never struck
    np.testing.assert_array_equal(m.struck_window(np.zeros(3)), m.struck())
    m.move_to(np.array([-3.0, 0.0, 0.0]))  # the edge cell leaves the window and re-enters unknown
    m.move_to(np.zeros(3))
    assert not m.struck_window(np.zeros(3)).any()
    m.integrate_points(edge[None], np.zeros(3))
    m.reset()
    m.move_to(np.zeros(3))
    assert not m.struck_window(np.zeros(3)).any()
