# `flightstack train`: phase 1 autoencoder, phase 2 Decision Transformer (sizes after the seed authors' code, widths
# sized for a 2-core CPU budget of 60 minutes). Every default lives in learning/train.py (TrainConfig and the
# configs it nests) and is the shipped model's recipe, so this file overrides nothing; uncomment a key to change it
# (unknown keys and out-of-range values are errors). The recipe (models/dt-default's data came from the same
# collect command at commit 6271c63, before every expert plan passed the safety gate: D40, D56):
#   flightstack collect --suite grid,random --trajectories 2000 --seed 500000 --workers 2 --out data/dt
#   flightstack train --data data/dt --out models/dt-default
# Training reads the expert flights that reached the goal; the action is fitted to the executed reference, a step's
# reward counts the window its action leads to (D16), and the DT's action tokens carry zeros (D15).
#
# seed: 0
# n_step: 2                   # N-step RTG (the paper's N = 2); null = whole-episode return-to-go
# val_fraction: 0.15          # fraction of worlds held out for validation
# on_policy:                  # on-policy records (collect --on-policy, D43): which train, by the DT flight's outcome
#   outcomes: [goal, timeout, collision]
# augment: true               # all 8 rotations and reflections of each step (D18)
# reward_progress_per_m: 1000.0  # reward cells per metre a step brings the drone nearer the goal (D38); 0: the paper's
# rtg_scale: 100.0            # reward cells per RTG unit
# action_length_m: 1.6        # coefficient normalization length (0.8 m/s x 2 s)
# threads: 2
# flush_denormal: false       # true: ~3x faster autoencoder steps late in training (D27); the shipped model ran without
# checkpoint_every: 1000
# ae: {channels: [8, 16, 32], latent_dim: 128, patch: [2, 4, 4]}
# ae_train:
#   steps: 4000
#   batch: 64
#   lr: 0.001
#   pos_weight: 4.0
#   near_gain: 4.0            # cell weight 1 + 4 exp(-r^2 / 2 (2 m)^2): the near field first (D20)
#   near_radius_m: 2.0
#   val_every: 250
# dt:
#   embed_dim: 128
#   n_layer: 3
#   n_head: 4
#   context_len: 10
#   dropout: 0.1
# dt_train:
#   steps: 20000
#   batch: 64
#   lr: 0.0001
#   weight_decay: 0.0001
#   warmup_steps: 1000
#   grad_clip: 0.25
#   val_every: 500
#   clearance_weight: 0.0     # > 0: predicted plans nearer an obstacle of the step's map than the margin cost (D72)
#   clearance_margin_m: 0.5    # the radius + the p99 clearance PX4's tracking costs (D72: 0.35 let plans creep)
