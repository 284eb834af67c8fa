# Hardware-free runs: worlds, vehicle dynamics, episode rules and the observation window.
# Every key is optional (defaults live in the code's dataclasses); unknown keys and out-of-range values are errors.

worlds:
  layout:
    length_m: 40.0            # world extent along x (north); start near x = 5, goal near x = 35
    width_m: 30.0             # extent along y (east)
    start_margin_m: 5.0
    lateral_spread_m: 5.0     # start and goal each offset by U(-5, 5) m from the centre line -> flights of 30-32 m
    clear_radius_m: 1.5       # no obstacle within 1.5 m of start or goal
    altitude_m: 1.5           # flight altitude (NED z = -1.5)
    obstacle_height_m: [3.0, 6.0]  # taller than the 1 m tall local window: the planners must go around
  grid:                       # the paper's grid maps: pillars on a lattice, spacing 2-4 m per world
    spacing_m: [2.0, 4.0]
    pillar_radius_m: [0.25, 0.4]
    square_fraction: 0.5      # half of the worlds use square pillars
    field_start_m: 8.0        # pillars cover x in [8, 32]
  random:                     # the paper's random maps: 300-400 obstacles of varied size
    count: [300, 400]
    cylinder_radius_m: [0.15, 0.45]
    box_half_size_m: [0.15, 0.6]
    box_fraction: 0.4
    min_gap_m: 0.7            # between bounding circles, wider than the vehicle (0.5 m): always passable locally
    field_margin_m: 5.0       # the field spans y in [-5, 35]: ~0.22 obstacles per square metre

dynamics:                     # the vehicle: config/dynamics/px4_sih.yaml's, written out (a test keeps them equal;
  rate_hz: 100.0              #   --dynamics ideal flies the tight vehicle of the earlier figures, D59)
  pos_p_xy: 0.95              # MPC_XY_P
  pos_p_z: 1.0                # MPC_Z_P
  vel_p_xy: 1.8               # MPC_XY_VEL_P_ACC
  vel_i_xy: 0.4               # MPC_XY_VEL_I_ACC
  vel_d_xy: 0.2               # MPC_XY_VEL_D_ACC
  vel_p_z: 4.0                # MPC_Z_VEL_P_ACC
  vel_i_z: 2.0                # MPC_Z_VEL_I_ACC
  vel_d_z: 0.0                # MPC_Z_VEL_D_ACC
  vel_max_xy_m_s: 12.0        # MPC_XY_VEL_MAX
  vel_max_z_m_s: 1.0          # MPC_Z_VEL_MAX_DN
  acc_max_xy_m_s2: 20.0       # offboard: the tilt limit binds
  acc_max_z_m_s2: 3.0
  tilt_max_deg: 45.0          # MPC_TILTMAX_AIR
  jerk_max_m_s3: 0.0          # no jerk limit in offboard
  delay_s: 0.08               # thrust delay
  tau_s: 0.22                 # thrust time constant
  drag_per_s: 1.0             # SIH_KDV / SIH_MASS
  est_pos_std_m: 0.1          # EKF2's wander from the truth (planners see the estimate, collisions the truth)
  est_vel_std_m_s: 0.05
  est_tau_s: 5.0
  gust_std_m_s2: 0.0
  gust_tau_s: 1.0
  yaw_p: 2.8                  # MC_YAW_P
  yaw_rate_max_rad_s: 0.785   # MPC_YAWRAUTO_MAX

episode:
  plan_rate_hz: 2.0           # replanning rate of every planner (the paper's 2 Hz)
  setpoint_rate_hz: 50.0
  record_rate_hz: 20.0        # samples written to episode files
  goal_tolerance_m: 0.5
  time_limit_s: 240.0
  vehicle_radius_m: 0.25      # collision: vehicle centre closer than this to an obstacle surface
  stray_limit_m: 1.0
  yaw_lookahead_s: 1.0        # the heading points at the plan this far ahead
  look_at_withheld: true      # at rest, turn toward a plan withheld for unseen space (D38)
  gate:                       # safety.gate.GateConfig: every planner's plan passes it before it flies
    check_s: 1.5              # each plan's first 1.5 s and the fallback's stop after it are checked...
    min_clearance_m: 0.3      # ...for clearance to mapped obstacles (unsafe)
    max_speed_m_s: 1.2        # ...speed (too_fast; the experts fly 0.8 m/s)
    max_vertical_m: 0.4       # ...the altitude band about the goal's altitude (vertical; the map is 1 m tall)
    view_half_angle_deg: 70   # ...where the camera has looked, widening at 45 deg/s after 0.5 s (unseen, D26, D30)
    unseen_clearance_m: 0.3   # ...and clearance to space the camera never observed (unseen, D35)
    check_struck: true        # judge on a map that keeps every cell that has held a camera return (D36)
  fallback:                   # safety.fallback.FallbackConfig: keep the last plan while 1 s of it is left, else brake
    keep_min_s: 1.0
    decel_m_s2: 1.5
    hold_clearance_m: 0.55    # at rest: back off to this clearance (radius + a px4_sih hold's p95 wander, D67)
    hold_reach_m: 0.5         # one back-off moves at most this far
  setpoints:                  # control.setpoints.SetpointConfig: px4_sih's feed-forward (D59)
    drag_ff_per_s: 1.0        # the vehicle's drag (flightstack fit-dynamics measures it)
    lead_s: 0.1               # the plan sampled this far ahead

observation:
  shape: [100, 100, 10]       # the paper's 100 x 100 x 10 local window
  res_m: 0.1
  horizon_m: 4.5
  window_margin_m: 0.3
  target_speed_m_s: 0.8
