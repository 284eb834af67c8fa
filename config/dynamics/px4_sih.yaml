# A vehicle that tracks like PX4 SIH in offboard: PX4's default position-control gains, no demand
# jerk limit (MPC_JERK_AUTO shapes auto-mode trajectories only), the 45 deg tilt limit, SIH's linear drag with no
# drag feed-forward, and a thrust response inside the ranges measured from PX4's logs (tau 0.14-0.22 s, delay
# 0.08-0.12 s), and an estimate that wanders from the truth as EKF2's does. Calibration: docs/decisions.md D58,
# D59 (sim/references.py, tests/sim/test_px4_response.py).
dynamics:
  rate_hz: 100.0
  pos_p_xy: 0.95              # MPC_XY_P
  pos_p_z: 1.0                # MPC_Z_P
  vel_p_xy: 1.8               # MPC_XY_VEL_P_ACC
  vel_i_xy: 0.4               # MPC_XY_VEL_I_ACC
  vel_d_xy: 0.2               # MPC_XY_VEL_D_ACC
  vel_p_z: 4.0                # MPC_Z_VEL_P_ACC
  vel_i_z: 2.0                # MPC_Z_VEL_I_ACC
  vel_d_z: 0.0                # MPC_Z_VEL_D_ACC
  vel_max_xy_m_s: 12.0        # MPC_XY_VEL_MAX
  vel_max_z_m_s: 1.0          # MPC_Z_VEL_MAX_DN (the tighter of up/down)
  acc_max_xy_m_s2: 20.0       # open: offboard control has no MPC_ACC_HOR limit, the tilt limit binds (9.81 m/s^2)
  acc_max_z_m_s2: 3.0
  tilt_max_deg: 45.0          # MPC_TILTMAX_AIR
  jerk_max_m_s3: 0.0          # no jerk limit in offboard
  delay_s: 0.08               # thrust delay, PX4 logs 0.08-0.12 s
  tau_s: 0.22                 # thrust time constant, PX4 logs 0.14-0.22 s
  drag_per_s: 1.0             # SIH_KDV / SIH_MASS
  est_pos_std_m: 0.1          # EKF2's position wander (inputs EKF2_GPS_P_NOISE 0.2, EKF2_ACC_NOISE 1.0, as in the
  est_vel_std_m_s: 0.05       #   issue's PX4 runs); calibrated to PX4's table, below EKF2-as-shipped's 0.27 m /
  est_tau_s: 5.0              #   0.39 m/s (D59)
  gust_std_m_s2: 0.0
  gust_tau_s: 1.0
  yaw_p: 2.8                  # MC_YAW_P
  yaw_rate_max_rad_s: 0.785   # MPC_YAWRAUTO_MAX
setpoints:                    # what the companion feeds forward for this vehicle (D59)
  drag_ff_per_s: 1.0          # the vehicle's drag, as flightstack fit-dynamics measures it
  lead_s: 0.1                 # the thrust response's residual lag once the drag is fed forward
