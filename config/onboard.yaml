# The onboard application (`flightstack run --config config/onboard.yaml`; systemd starts it at boot).
# Every key optional (defaults in flightstack/onboard_config.py); unknown keys and out-of-range values are errors.

link:
  url: udpin://0.0.0.0:14540  # PX4 SITL's onboard link; on the Jetson e.g. serial:///dev/ttyTHS1:921600
  connect_timeout_s: 10.0
  ready_timeout_s: 60.0       # PX4 healthy, home set, a 3D fix
  telemetry_timeout_s: 1.0    # position older than this while flying: hold, failsafe

mission:
  takeoff_alt_m: 1.5          # planning altitude above home
  goal_lat_deg: null          # the goal (WGS84); null: START (MAV_CMD_USER_1) brings it in param5/param6
  goal_lon_deg: null
  goal_tolerance_m: 0.5
  time_limit_s: 240.0
  autostart: false            # wait for the operator's START
  hold_s: 2.0                 # hold at the goal, then land
  land_at_goal: true
  exit_when_done: false       # on the vehicle: wait for the next START after landing

planner:
  planner: dt                 # dt or an expert: medial, ego, safe-ego, vigo, straight
  model: models/dt-default
  rate_hz: 2.0
  rtg: null                   # FS_RTG at boot; null: the model card's default
  rtg_source: param           # FS_RTG_SRC at boot: param (FS_RTG) or rc (the knob on rc.channel)
  speed_max_m_s: 1.2          # FS_SPEED_MAX at boot

camera:
  source: realsense           # a D455 (or a recording: set recording to a .bag/.db3); none: no map
  recording: null
  rate_hz: 6.0                # frames fused per second

streamer:
  rate_hz: 50.0               # offboard setpoints (PX4 needs > 2 Hz)
  yaw_rate_max_deg_s: 60.0

setpoints:                    # what the stream feeds forward for the vehicle (flightstack fit-dynamics measures it)
  drag_ff_per_s: 1.0
  lead_s: 0.1

rc:
  channel: 6                  # FS_RTG_CHAN at boot: the RTG knob, 1000 us safe end .. 2000 us efficient end

watchdog:                     # while flying offboard; hold: in offboard until fresh for recover_s; land / failsafe: PX4
  depth: {max_age_s: 0.5, action: hold}       # frames fused into the map (only with a camera)
  telemetry: {max_age_s: 0.25, action: hold}  # position, by arrival (held within 0.3 s of a stall); then link.telemetry_timeout_s
  plan: {max_age_s: 1.5, action: hold}        # the planner's last completed step (a hung planner)
  setpoint: {max_age_s: 0.1, action: failsafe}  # the 50 Hz stream (hold is not allowed: it needs the stream)
  recover_s: 1.0
  rate_hz: 20.0               # checks per second; also the loop guard's beat and systemd's WATCHDOG=1
  loop_timeout_s: 0.5         # event loop silent this long in offboard: the guard thread stops offboard (PX4 Hold)

geofence:                     # about home; plans must stay margin_m inside, the vehicle outside is a breach
  shape: cylinder             # cylinder (radius_m) or box (half_extents_m north, east)
  radius_m: 100.0
  half_extents_m: [100.0, 100.0]
  floor_m: 0.3                # altitude above home (take-off and landing are PX4's)
  ceiling_m: 30.0
  margin_m: 0.2
  action: hold                # after a breach: hold, then leave offboard for PX4 hold, land or rtl

recorder:                     # the flight recorder (flightstack run records every flight; --no-record: none)
  folder: recordings          # relative: to the working directory (systemd: /var/lib/flightstack/recordings)
  max_file_mb: 2048           # a recording stops (with a status text) at this size
  max_folder_mb: 16384        # before a flight, the oldest recordings go until the next one fits
  flush_s: 0.5                # a chunk is closed at least this often: a crash loses no more
  depth: sampled              # sampled: the pixels the point cloud reads (replays exactly); full; off
