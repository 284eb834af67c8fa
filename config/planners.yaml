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

dt:                         # the DT runtime around the model (the model itself is described by its card)
  threads: 1                # onnxruntime intra-op threads
  restart_withheld: true    # a withheld plan: restart the context from the newest step and ask again (D25)...
  symmetric_retries: true   # ...then ask under the 7 other plane symmetries (D23)
  guide_clearance_m: 0.35   # where the straight way to the local target comes this close to a mapped obstacle,
                            #   show the DT a target turned round it (D35); 0 = off
  check_struck: true        # the guide counts occupied every cell that has held a camera return (D36)

straight:                   # the non-learned baseline: a quintic cruising toward the local target
  speed_m_s: 0.8
  horizon_s: 2.0
