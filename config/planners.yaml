# Expert planners (every key optional; defaults and ranges live in each planner's config dataclass).
# All run as local replanners at 2 Hz on the local window, target speed 0.8 m/s (the paper's setting).

medial:                     # medial axis + inflated safe region + Dijkstra + quintic (docs/experts-medial.md)
  speed_m_s: 0.8
  horizon_s: 2.0
  vehicle_radius_m: 0.25
  block_margin_m: 0.12      # cells closer than radius + margin are blocked
  inflation_m: 0.8          # the safe region: cells at least this far from obstacles
  min_speed_fraction: 0.35  # speed scales with clearance ahead, down to 35 % of 0.8 m/s in tight spots

ego:                        # EGO-Planner-style gradient B-spline (docs/experts-bspline.md)
  speed_m_s: 0.8            # max_vel
  spacing_m: 0.4            # control-point spacing (EGO-Planner default)
  ts_factor: 1.2            # knot interval = spacing / max_vel * 1.2
  clearance_m: 0.5          # sf of the collision term
  lambda_smooth: 1.0        # EGO-Planner defaults
  lambda_collision: 0.5
  lambda_feasibility: 0.1
  restarts: 3               # re-optimisations with the collision weight doubled

safe_ego:                   # the paper's Safe EGO: EGO with the safety (collision) weight doubled
  speed_m_s: 0.8
  lambda_collision: 1.0

vigo:                       # ViGO-style: guide points on a shortcut path, two-sided distance cost
  speed_m_s: 0.8
  spacing_m: 0.25
  d_thresh_m: 0.5
  max_rounds: 4             # re-guides, distance weight doubled on each

dt:                         # the DT planner's runtime (the model itself is described by its card)
  threads: 1                # onnxruntime intra-op threads
  check_s: 1.5              # each plan's first 1.5 s, and the fallback's stop after it, are checked against
  stop_decel_m_s2: 1.5      # the local map (the stop decelerates like the fallback's brake)...
  stop_overshoot_s: 0.0     # (0.085: count where the vehicle runs on to past that stop, D46; off)
  max_speed_m_s: 1.2        # a plan faster than this is not returned (the experts fly 0.8 m/s)
  min_clearance_m: 0.3      # ...and not returned if it comes closer than this (the fallback flies); 0 = off
  max_acc_m_s2: 0.0         # nor if it accelerates harder than this within check_s (vehicle: 3 m/s2); 0 = off
                            #   (3.0 passed its dev rule, lost one held-out goal: D50)
  max_vertical_m: 0.4       # nor if it leaves +-0.4 m about the goal's altitude (the map window is 1 m tall)
  view_half_angle_deg: 70   # nor if it goes where the camera has not looked: +-70 deg of the heading, widening
  yaw_rate_deg_s: 45        #   at the yaw rate (D26) once the map has caught up (view_delay_s 0.5, D30); 0 = off
  view_delay_s: 0.5
  restart_withheld: true    # a withheld plan: restart the context from the newest step and ask again (D25)...
  symmetric_retries: true   # ...then ask under the 7 other plane symmetries (D23)...
  repair_iters: 4           # ...then push the DT's plan out of the clearance floor, up to 4 rounds (D30); 0 = off
  repair_margin_m: 0.05     #   to min_clearance_m + this
  repair_acc_weight_s2: 0.0 #   refit keeping the plan's acceleration small, 1 m/s2 ~ this many m of miss; 0 = off
                            #   (0.05 passed its dev rule, lost one held-out goal: D50; with 8 rounds, a claim: D52)
  wide_clearance_m: 0.6     # the shield's margin follows the RTG: at RTG <= wide_full_rtg every plan about to fly is
  wide_full_rtg: 9.5        #   pushed out to this clearance where it comes closer (and still passes the check and
  wide_none_rtg: 16.5       #   keeps its way), narrowing to the repair's floor at wide_none_rtg (D53); 0 = off
  wide_guide: false         #   the guide's clearance follows the same margin (off: no way through random gaps)
  wide_guide_weight: 2.0    #   the guide's way round prefers the wider way, up to 2 more per metre within it
  fast_target_speed_m_s: 0.0 #  the local target's speed the DT is shown at RTG >= wide_none_rtg (the data's 0.8
                            #   at <= wide_full_rtg, linear between; D54); 0 = off
  mode_min_prob: 0.05       # several-mode models (D32): modes tried most likely first, none under this probability;
  mode_pick: likely         #   when the likeliest is withheld, the next likeliest that passes; "target": the
                            #   passing one ending nearest the local target; "continue": nearest the last plan
                            #   flown where it ends (D33)
  goal_pick_m: 3.0          #   within 3 m of the goal: the passing mode ending nearest it (D34); 0 = off
  guide_clearance_m: 0.35   # where the straight way to the local target comes this close to a mapped obstacle,
                            #   show the DT a target turned round it (D35, default since D36); 0 = off
  unseen_clearance_m: 0.3   # a plan is not returned if it comes this close to space the camera never observed
  unseen_free_m: 0          #   (or closer than it starts), past this from its start (D35, default since D36); 0 = off
  slow_retry: false         # a plan withheld for unobserved space (or too fast) flies along its own path slowing
                            #   down when that passes (D41; dev: halved the no-plan steps, not the time)
  check_struck: true        # the check, repairs and guide count occupied every cell that has held a camera
                            #   return, though rays cleared it since (D36); the DT still sees its usual map
  stall_m: 0.0              # while the reference moved less than this over stall_s, condition the DT (whole context)
  stall_s: 4.0              #   on stall_rtg (never above the RTG asked for) until it moves: an RTG the data never
  stall_rtg: 2.0            #   earned from a stall made on-policy models hover (D44); 0 = off. With it on, turn
                            #   slow_retry on too: a stall whose plans are all too fast never ends (D48)
