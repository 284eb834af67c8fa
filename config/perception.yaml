# Perception: the D455 depth source, depth -> point cloud, the rolling voxel map, and the simulated camera.
# Every key is optional (these are the code's defaults, from the dataclasses named per section); unknown keys and
# out-of-range values are errors that name the key. See docs/perception.md for how the pipeline works.

realsense:                    # perception.realsense.RealSenseConfig
  width_px: 848               # 848 x 480 z16 is the D455's recommended depth mode
  height_px: 480
  fps: 30                     # 5, 15, 30, 60 or 90
  serial: ""                  # empty: the first camera found
  wait_timeout_ms: 1000       # no frame within this = a timeout (librealsense's own default is 5000)
  max_reconnects: 3           # per read, each with hardware_reset, before giving up with an error
  reset_wait_s: 3.0           # USB re-enumeration time after hardware_reset
  # Post-processing, in librealsense's order: decimation -> threshold -> (disparity) spatial -> temporal -> hole filling
  decimation: false           # the point cloud's stride_px thins for free; if on, set pointcloud.stride_px: 1
  decimation_magnitude: 2
  threshold: true             # drop returns outside [min, max]: stereo error grows as z^2
  threshold_min_m: 0.3
  threshold_max_m: 10.0       # 6-10 m returns still clear free space up to pointcloud.max_depth_m
  spatial: false              # edge-preserving smoothing: ~7 ms per frame on one core; the map averages anyway
  spatial_magnitude: 2
  spatial_alpha: 0.5
  spatial_delta: 20
  temporal: false             # smears on a moving drone: the pixel history is another viewpoint
  temporal_alpha: 0.4
  temporal_delta: 20
  hole_filling: false         # invents depth; an invented far value would clear unseen space
  hole_filling_mode: 1        # 0 fill from left, 1 farthest around, 2 nearest around

mount:                        # perception.frames.CameraMount: the camera on the airframe
  offset_frd_m: [0.10, 0.0, 0.0]  # optical centre from the body origin (forward, right, down)
  roll_rad: 0.0
  pitch_rad: 0.0              # positive tilts the camera up
  yaw_rad: 0.0

pointcloud:                   # perception.pointcloud.PointCloudConfig
  min_depth_m: 0.6            # the D455 is reliable from 0.6 m (MinZ ~0.34 m)...
  max_depth_m: 6.0            # ...to 6 m (< 2 % error at 4 m); farther rays only clear space up to here
  stride_px: 2                # every 2nd pixel both ways (ego-planner's skip_pixel: 2)
  backend: numpy              # numpy (default, faster) or open3d (PointCloud.create_from_depth_image)

voxel_map:                    # perception.voxelmap.VoxelMapConfig (ego-planner's grid map defaults)
  shape: [100, 100, 10]       # cells north, east, down: the planner's 10 m x 10 m x 1 m window
  res_m: 0.1
  p_hit: 0.65
  p_miss: 0.35
  p_min: 0.12                 # clamp
  p_max: 0.90                 # clamp: a saturated cell clears after two misses
  p_occ: 0.80                 # occupied above; unknown cells start at 0.5, so three hits make one occupied

sim_camera:                   # sim.camera.SimCameraConfig: the simulated D455 (hardware-free runs)
  width_px: 848
  height_px: 480
  hfov_rad: 1.5184364         # 87 deg
  vfov_rad: 1.0122910         # 58 deg
  min_range_m: 0.35           # nearer: no data, as the D455's MinZ
  max_range_m: 10.0           # farther (and sky): no data
  noise_std_frac: 0.0         # depth noise std / depth (0.005 is D455-like); 0 = exact
  dropout_frac: 0.0           # fraction of pixels without data, at random
  render_step_px: 2           # render every 2nd pixel, repeat it 2 x 2 (the stride-2 cloud reads exactly these)
  depth_unit_m: 0.001

camera_sensing:               # sim.camera_sensing.CameraSensingConfig (--sensing camera), beside sim_camera above
  frames_per_window: 3        # frames per 2 Hz window call: a 6 fps camera, poses interpolated between calls
  swept_radius_m: 0.25        # cells within this of the vehicle count as observed: its body filled them (D35)
