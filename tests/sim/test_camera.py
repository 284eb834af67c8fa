import math

import numpy as np
import pytest
from scipy import ndimage

from perception.frames import CameraMount
from perception.pointcloud import DepthToCloud, PointCloudConfig
from planner.observation import ObservationConfig
from planner.protocol import plan_result
from sim.camera import SimCameraConfig, SimDepthCamera, pose_from_state
from sim.camera_sensing import CameraSensing
from sim.dynamics import VehicleState
from sim.oracle import OracleSensing
from sim.world import World, WorldSpec, box, cylinder
from sim.worlds import make_world


def _world(obstacles):
    return World(WorldSpec("test", 0, {}, (0.0, 0.0, -1.5), (20.0, 0.0, -1.5), ((0, 20), (-5, 5)),
                           tuple(obstacles)))


LOW_AND_TALL = [cylinder((3.0, 0.5), 0.4, 0.8), box((5.0, -1.0), (0.5, 0.3), 0.7, 1.0),
                cylinder((7.0, 1.0), 0.3, 4.0), box((4.0, 2.5), (0.3, 0.6), -0.3, 3.0)]


def _state(pos, yaw=0.0, t=0.0):
    z = np.zeros(3)
    return VehicleState(t, np.asarray(pos, float), z, z, yaw)


def test_wall_at_known_distance():
    cam = SimDepthCamera(_world([box((5.0, 0.0), (0.5, 4.0), 0.0, 5.0)]), mount=CameraMount(offset_frd_m=(0.1, 0, 0)))
    frame = cam.render(pose_from_state(0.0, [0.0, 0.0, -1.5], 0.0))
    assert frame.depth.shape == (480, 848) and frame.depth.dtype == np.uint16 and frame.source == "sim"
    # The wall face is at x = 4.5; the camera at x = 0.1 sees it 4.4 m away along the optical axis everywhere
    # it looks at the wall (the middle rows; lower rows see the ground first).
    centre = frame.depth[200:280, 300:548].astype(float) * frame.depth_scale_m
    np.testing.assert_allclose(centre, 4.4, atol=1e-3)
    assert math.degrees(frame.intrinsics.hfov_rad) == pytest.approx(87.0)
    assert math.degrees(frame.intrinsics.vfov_rad) == pytest.approx(58.0)


@pytest.mark.parametrize(("suite", "pitch"), [("random", 0.0), ("random", math.radians(12.0)), ("low", 0.0)])
def test_points_lie_on_obstacles_or_the_ground(suite, pitch):
    if suite == "random":
        world = World(make_world("random", 7))
        pose = pose_from_state(0.0, world.start + np.array([6.0, 0.0, 0.0]), 0.3)
    else:
        world = _world(LOW_AND_TALL)
        pose = pose_from_state(0.0, [0.0, 0.0, -1.5], 0.1)
    mount = CameraMount(pitch_rad=pitch)
    frame = SimDepthCamera(world, SimCameraConfig(render_step_px=4), mount).render(pose)
    cloud = DepthToCloud(PointCloudConfig(stride_px=4, max_depth_m=9.9, min_depth_m=0.35), mount)(frame, pose)
    p = cloud.points_ned_m.astype(float)
    ground = np.abs(p[:, 2]) < 2e-3
    assert len(p) > 3000 and 0.02 < ground.mean() < 0.9  # both obstacles and ground in view
    assert np.abs(world.distance(p[~ground])).max() < 3e-3  # 1 mm depth units, float32


@pytest.mark.parametrize("suite", ["grid", "low_and_tall"])
def test_level_fast_path_matches_the_general_one(suite):
    if suite == "grid":
        world = World(make_world("grid", 3))
        pose = pose_from_state(0.0, world.start + np.array([4.0, 0.5, 0.0]), -0.2)
    else:  # obstacles lower than the camera: their tops are seen from above
        world = _world(LOW_AND_TALL)
        pose = pose_from_state(0.0, [0.0, 0.0, -1.5], 0.1)
    cfg = SimCameraConfig(render_step_px=4)
    fast = SimDepthCamera(world, cfg, CameraMount()).render_depth_m(pose)
    general = SimDepthCamera(world, cfg, CameraMount(pitch_rad=1e-7)).render_depth_m(pose)  # not level: general
    finite = np.isfinite(fast)
    assert finite.mean() > 0.5
    np.testing.assert_array_equal(finite, np.isfinite(general))
    np.testing.assert_allclose(fast[finite], general[finite], atol=2e-5)
    ground = SimDepthCamera(_world([]), cfg).render_depth_m(pose)
    assert np.mean(fast < ground - 0.01) > 0.05  # obstacles in view, in front of the ground


def test_range_limits_noise_and_dropouts_are_seeded():
    world = _world([cylinder((3.0, 0.0), 0.5, 4.0), cylinder((12.0, 1.5), 0.5, 4.0)])
    pose = pose_from_state(0.0, [0.0, 0.0, -1.5], 0.0)
    clean = SimDepthCamera(world, SimCameraConfig(max_range_m=10.0)).render(pose).depth
    assert clean.max() <= 10000 and clean[240, 424] == 2400  # the near pillar; the far one is out of range
    cfg = SimCameraConfig(noise_std_frac=0.01, dropout_frac=0.2)
    a, b = SimDepthCamera(world, cfg, seed=1), SimDepthCamera(world, cfg, seed=1)
    fa, fb = a.render(pose), b.render(pose)
    np.testing.assert_array_equal(fa.depth, fb.depth)
    assert not np.array_equal(fa.depth, a.render(pose).depth)  # the noise stream moves on
    assert fa.frame_index == 0 and a._index == 2
    valid = clean > 0
    assert 0.15 < np.mean(fa.depth[valid] == 0) < 0.25
    rel = fa.depth[valid & (fa.depth > 0)] / clean[valid & (fa.depth > 0)] - 1.0
    assert 0.005 < rel.std() < 0.015


def test_camera_map_agrees_with_the_oracle():
    world = _world([cylinder((3.5, 0.8), 0.4, 4.0), box((4.0, -1.5), (0.3, 0.6), 0.5, 4.0),
                    cylinder((-3.0, 0.0), 0.4, 4.0)])  # the last one is behind the camera: never seen
    obs = ObservationConfig()
    sensing = CameraSensing(world, obs)
    sensing.reset()
    for k in range(4):
        o_map, origin = sensing.window(_state([0.05 * k, 0.0, -1.5], 0.0, 0.5 * k))
    truth, origin_t = OracleSensing(world, obs).window(_state([0.15, 0.0, -1.5]))
    np.testing.assert_allclose(origin, origin_t)
    cam, ref = o_map.astype(bool), truth.astype(bool)
    assert cam.sum() > 200
    # Occupied camera cells are on obstacles (within a cell: the camera sees surfaces, the oracle cell centres).
    assert (cam & ndimage.binary_dilation(ref)).sum() / cam.sum() > 0.97
    # The pillars in front are seen; the one behind is not.
    front, behind = ref.copy(), ref.copy()
    front[:50] = False
    behind[50:] = False
    seen = ndimage.binary_dilation(cam)
    surface = front & ~ndimage.binary_erosion(front)
    assert (surface & seen).sum() / surface.sum() > 0.4  # the near half of each outline, in all 10 layers
    assert behind.any() and not (cam & ndimage.binary_dilation(behind, iterations=2)).any()


def test_camera_sensing_flies_a_simple_planner_to_the_goal():
    from planner import quintic
    from planner.localgrid import LocalGrid
    from planner.trajectory import Trajectory
    from safety.gate import GateConfig
    from sim.dynamics import DynamicsConfig
    from sim.rollout import EpisodeConfig, fly

    class Sidestep:
        """Straight at the goal (along north), stepping east while the map shows an obstacle in the corridor."""

        name = "sidestep"

        def reset(self, goal):
            self.goal = goal
            self.saw = 0

        def plan(self, obs):
            grid = LocalGrid.from_observation(obs)
            corridor = np.array([[dx, dy] for dx in np.arange(-0.6, 3.0, 0.1) for dy in np.arange(-0.8, 0.81, 0.1)])
            blocked = grid.occupied[tuple(np.clip(grid.to_cell(obs.pos_ned_m[:2] + corridor), 0, 99).T)].any()
            self.saw += int(blocked)
            target = obs.local_target_ned_m.copy()
            if blocked:
                target = obs.pos_ned_m + np.array([0.5, 1.0, 0.0])
            head = quintic.head_from_state(obs.pos_ned_m, obs.vel_ned_m_s, obs.acc_ned_m_s2)
            d = target - obs.pos_ned_m
            end_v = 0.8 * d / max(np.linalg.norm(d), 1e-6)
            tail = quintic.solve_boundary(head, target, end_v, np.zeros(3), 2.0)
            return plan_result(Trajectory.single(obs.stamp_s, quintic.from_head_tail(head, tail), 2.0, self.name),
                               self.name)

    world = World(WorldSpec("test", 0, {}, (0.0, 0.0, -1.5), (10.0, 0.0, -1.5), ((0, 10), (-5, 5)),
                            (cylinder((5.0, 0.0), 0.4, 4.0),)))
    obs = ObservationConfig()
    planner = Sidestep()
    # Its plans reach 3.5 m/s and, with the stop after them, run past what the camera has seen and close to the
    # pillar: this flight is about the map the planner is shown, so the gate is open.
    fast = GateConfig(max_speed_m_s=5.0, view_half_angle_deg=0.0, unseen_clearance_m=0.0, min_clearance_m=0.0)
    log = fly(world, planner, CameraSensing(world, obs), obs, EpisodeConfig(time_limit_s=40.0, gate=fast),
              DynamicsConfig())
    assert planner.saw > 0  # the camera showed the pillar
    assert log.outcome == "goal"


def test_bench_renderer_flies_the_camera_through_a_world():
    from sim.camera import bench_renderer

    render = bench_renderer(seed=1)
    (f0, p0), (f1, p1) = render(0), render(10)
    assert f0.depth.shape == (480, 848) and (f0.depth > 0).mean() > 0.3
    assert np.linalg.norm(p1.pos_ned_m - p0.pos_ned_m) == pytest.approx(1.0) and f1.stamp_s > f0.stamp_s


def test_camera_sensing_says_what_it_has_observed_and_the_rollout_passes_it_on():
    from planner.localgrid import LocalGrid
    from planner.trajectory import Trajectory
    from sim.dynamics import DynamicsConfig
    from sim.rollout import EpisodeConfig, fly

    world = _world([cylinder((3.0, 0.0), 0.5, 4.0)])
    obs = ObservationConfig()
    sensing = CameraSensing(world, obs)
    sensing.reset()
    for k in range(3):
        o_map, origin = sensing.window(_state([0.0, 0.0, -1.5], 0.0, 0.5 * k))
    known = sensing.last_known
    assert known.shape == o_map.shape and known.dtype == bool
    seen = known.any(axis=2)
    cell = lambda x, y: tuple(np.floor((np.array([x, y]) - origin[:2]) / obs.res_m).astype(int))  # noqa: E731
    assert seen[cell(1.5, 0.5)] and seen[cell(2.4, 0.0)]  # ahead, in the view, up to the pillar's face
    assert not seen[cell(3.7, 0.0)]  # behind the pillar: its far side was never observed
    assert not seen[cell(-2.0, 0.0)]  # behind the camera
    assert seen[cell(-0.15, 0.1)]  # the vehicle's own cells (its swept radius)
    assert LocalGrid(o_map, origin, obs.res_m, known).unseen_distance(np.array([[3.7, 0.0]]))[0] == 0.0
    struck = sensing.last_struck
    assert struck.shape == o_map.shape and not (o_map.astype(bool) & ~struck).any()  # occupied cells were struck
    assert struck.any(axis=2)[cell(2.55, 0.0)] and not struck.any(axis=2)[cell(1.5, 0.0)]  # the face, not before it
    sensing.reset()
    assert sensing.last_known is None and sensing.last_struck is None

    class Hover:
        name = "hover"

        def reset(self, goal):
            self.known, self.struck = [], []

        def plan(self, o):
            self.known.append(o.o_known)
            self.struck.append(o.o_struck)
            return plan_result(Trajectory.hold(o.stamp_s, o.pos_ned_m), "hover")

    for source, has in ((CameraSensing(world, obs), True), (OracleSensing(world, obs), False)):
        hover = Hover()
        fly(world, hover, source, obs, EpisodeConfig(time_limit_s=1.5), DynamicsConfig())
        assert hover.known and all((k is not None) == has for k in hover.known)
        assert all((k is not None) == has for k in hover.struck)


def test_frames_seen_from_the_truth_land_where_the_estimate_says_the_vehicle_is():
    """Onboard the map is registered at the estimated pose: an estimate 0.3 m east of the truth puts every
    obstacle 0.3 m east of where it stands, as seen by a camera that really is at the truth."""
    world = _world([cylinder((3.5, 0.0), 0.4, 4.0)])
    obs = ObservationConfig()
    offset = np.array([0.0, 0.3, 0.0])

    def occupied_east(shift):
        sensing = CameraSensing(world, obs)
        sensing.reset()
        for k in range(3):
            truth = _state([0.0, 0.0, -1.5], 0.0, 0.5 * k)
            est = _state(truth.pos_ned_m + shift, 0.0, 0.5 * k)
            o_map, origin = sensing.window(est, truth)
        cells = np.argwhere(o_map.astype(bool))
        return float(np.mean(origin[1] + (cells[:, 1] + 0.5) * obs.res_m))

    assert abs(occupied_east(offset) - occupied_east(np.zeros(3)) - 0.3) < 0.05


def test_the_oracle_registers_the_world_at_the_estimate_as_the_camera_does():
    """Perfect perception, not a perfect prior map: with the estimate 0.3 m east of the truth the oracle's obstacles
    lie 0.3 m east of where they stand, so they are where they are relative to the vehicle, and the window agrees
    with the camera's cell for cell where the camera has seen."""
    world = _world([cylinder((3.5, 0.0), 0.4, 4.0)])
    obs = ObservationConfig()
    truth = _state([0.0, 0.0, -1.5])
    est = _state([0.0, 0.3, -1.5])
    oracle = OracleSensing(world, obs)
    exact, origin0 = oracle.window(truth)
    shifted, origin = oracle.window(est, truth)
    cells0, cells = np.argwhere(exact.astype(bool)), np.argwhere(shifted.astype(bool))
    east0 = np.mean(origin0[1] + (cells0[:, 1] + 0.5) * obs.res_m)
    east = np.mean(origin[1] + (cells[:, 1] + 0.5) * obs.res_m)
    assert abs(east - east0 - 0.3) < 0.05
    # Relative to the estimate, the obstacle stands where it stands relative to the truth.
    assert abs((east - est.pos_ned_m[1]) - (east0 - truth.pos_ned_m[1])) < 0.05
    # Without a truth the estimate is the truth.
    np.testing.assert_array_equal(oracle.window(truth, None)[0], exact)
    camera = CameraSensing(world, obs)
    camera.reset()
    for k in range(3):
        cam, _ = camera.window(_state(est.pos_ned_m, 0.0, 0.5 * k), _state(truth.pos_ned_m, 0.0, 0.5 * k))
    seen = cam.astype(bool)
    assert seen.sum() > 20 and (seen & ~ndimage.binary_dilation(shifted.astype(bool))).sum() == 0
