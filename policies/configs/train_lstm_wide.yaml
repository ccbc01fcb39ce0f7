# Ours-LSTM, stage 8: stage 6 (train_lstm_long.yaml's final checkpoint) widened -- core 128 -> 256,
# edge head 64 -> 128 units -- so that it starts out computing stage 6's outputs exactly, then
# trained on stage 6's objective (policies/SHIPPED.md, "A wider network"). Train the stages
# before it (train_ff.yaml ... train_lstm_long.yaml), then this, then train_lstm_wide2.yaml:
#                                          companion train policies/configs/train_lstm_wide.yaml
# Resume after a stop:                     companion train policies/configs/train_lstm_wide.yaml --resume
# The shipped run used one worker beside a second experiment (~1,000 env steps/s).
name: train_lstm_wide
seed: 102
run_dir: runs/train_lstm_wide
workers: 1
envs_per_worker: 16
rollout_steps: 32
total_env_steps: 3500000
max_episodes: null
checkpoint_every_updates: 250
keep_checkpoints: 30
log_every_s: 30.0
ray_address: null
init_weights: runs/train_lstm_long/checkpoints/ckpt_000011719.pt   # stage 6 (the previous ours-lstm)
init_widen: true            # embed stage 6's narrower network (policies.train.widen)

env:                        # policies.env_config.EnvConfig: the paper's setting but the reward
  lattice: paper
  invalid_action: raise
  reward:                   # policies.reward.RewardConfig: the paper's terms plus an energy price
    energy_weight_per_j: 6.0e-4   # as stage 4

network:                    # train_lstm.yaml's, twice as wide in the core and the edge head
  core: ff_gru
  map_hidden: [256, 128, 64, 64]
  aux_hidden: 32
  core_size: 256
  action_head: edge
  action_hidden: 128

loss:                       # as train_lstm_long.yaml
  gamma: 0.95               # stage 4's 0.9: a horizon twice as long in joules
  value_lambda: 0.8
  gae_lambda: 0.95
  entropy_coef: 0.01
  value_coef: 0.5
  valid_invalid_weight: 0.1
  valid_valid_weight: 0.001
  normalize_advantages: false
  discount_energy_j: 730.0   # gamma per 730 J flown (the mean step of stage 3's episodes), as stage 4

optim:
  lr: 1.5e-4                # three times stage 6's: the new units start from zero
  lr_final: 1.0e-5
  schedule: linear
  warmup_env_steps: 20000
  betas: [0.9, 0.99]
  eps: 1.0e-8
  grad_clip_norm: 50.0
