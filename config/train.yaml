# `flightstack train`: phase 1 autoencoder, phase 2 Decision Transformer (sizes after the seed authors' code,
# widths sized for a 2-core CPU budget of 60 minutes; see docs/decisions.md). The reward also pays for progress to
# the goal (reward_progress_per_m, D38), which makes the RTG move the speed; config/train_paper.yaml is the paper's
# reward alone (models/dt-paper). The shipped model (models/dt-default, D40):
#   flightstack collect --suite grid,random --trajectories 2000 --seed 500000 --workers 2 --out data/dt
#   flightstack train --data data/dt --out models/dt-default
seed: 0
n_step: 2                   # N-step RTG (the paper's N = 2); null = whole-episode return-to-go
val_fraction: 0.15          # fraction of worlds held out for validation
outcomes: [goal]            # train on the flights that reached the goal; with collision listed, also on collided
collision_cut_s: 4.0        #   ones up to this long before the collision (docs/decisions.md D24)
on_policy:                  # on-policy records (collect --on-policy, D43): which train, by the DT flight's outcome,
  outcomes: [goal, timeout, collision]
  stall_m: 0.0              #   and no label where the DT moved less than this over the last stall_s (0: off)
  stall_s: 2.0
  wait_m: 0.0               #   and no label where the expert's branch moved less than this in its first plan period
  go_m: 0.2                 #   and at least go_m over the branch (a wait the DT turns into a hover, D44; 0: off)
action_label: executed      # fitted to the executed reference; "plan": to the expert's own plan (docs/decisions.md D21)
reward_timing: next         # r_t counts the window a_t leads to (the MDP r(s_t, a_t)); "current": its own window
context_actions: false      # action tokens carry zeros: with past actions shown the DT copied them (docs/decisions.md D15)
reward_progress_per_m: 1000.0  # reward cells per metre a step brings the drone nearer the goal (D38)
rtg_scale: 100.0            # reward cells per RTG unit
action_length_m: 1.6        # coefficient normalization length (0.8 m/s x 2 s)
threads: 2
flush_denormal: false       # true: ~3x faster autoencoder steps late in training (D27); the shipped model ran without
checkpoint_every: 1000
ae:
  channels: [8, 16, 32]
  latent_dim: 128
  patch: [2, 4, 4]
ae_train:
  steps: 4000
  batch: 64
  lr: 0.001
  pos_weight: 4.0
  near_gain: 4.0            # cell weight 1 + 4 exp(-r^2 / 2 (2 m)^2): the near field first (docs/decisions.md D20)
  near_radius_m: 2.0
  val_every: 250
dt:
  embed_dim: 128
  n_layer: 3
  n_head: 4
  context_len: 10
  dropout: 0.1
  action_modes: 1           # >1: that many tanh actions + mode logits, winner-take-all (docs/decisions.md D32)
dt_train:
  steps: 20000
  batch: 64
  lr: 0.0001
  weight_decay: 0.0001
  warmup_steps: 1000
  grad_clip: 0.25
  val_every: 500
  wta_eps: 0.05             # with action_modes > 1: every mode's share of each label's loss
  mode_weight: 0.01         #   and the weight of the mode classifier's cross-entropy
