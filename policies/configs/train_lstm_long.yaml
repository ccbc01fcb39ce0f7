# Ours-LSTM, stage 6 (the shipped policy until stage 9, train_lstm_wide*.yaml, widened its
# network and trained it on): stage 4's pick fine-tuned with a longer horizon,
# gamma 0.95 per 730 J flown instead of 0.9, over a whole 6 M-step schedule (policies/SHIPPED.md,
# "A longer horizon, all the way down"). Train train_ff.yaml, train_lstm.yaml,
# train_lstm_energy.yaml, train_lstm_smdp.yaml, then this:
#                                          companion train policies/configs/train_lstm_long.yaml
# Resume after a stop:                     companion train policies/configs/train_lstm_long.yaml --resume
# Export for flight:                       companion export runs/train_lstm_long/checkpoints/ckpt_000011719.pt -o policies/ours-lstm
# Stage 6 was this run's final checkpoint (11719 updates, 6.0 M steps), chosen before
# it was scored: no checkpoint picked by its score. The shipped run made its first 2.58 M steps
# with one worker beside a second experiment and was resumed alone with workers: 2 (as here).
name: train_lstm_long
seed: 71
run_dir: runs/train_lstm_long
workers: 2
envs_per_worker: 16
rollout_steps: 32
total_env_steps: 6000000
max_episodes: null
checkpoint_every_updates: 250
keep_checkpoints: 30
log_every_s: 30.0
ray_address: null
init_weights: runs/train_lstm_smdp/checkpoints/ckpt_000002000.pt   # stage 4's pick, the previous ours-lstm

env:                        # policies.env_config.EnvConfig: the paper's setting but the reward
  lattice: paper
  invalid_action: raise
  reward:                   # policies.reward.RewardConfig: the paper's terms plus an energy price
    energy_weight_per_j: 6.0e-4   # as stage 4

network:                    # as train_lstm.yaml (the weights carry over whole)
  core: ff_gru
  map_hidden: [256, 128, 64, 64]
  aux_hidden: 32
  core_size: 128
  action_head: edge
  action_hidden: 64

loss:                       # as train_lstm_smdp.yaml but gamma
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
  lr: 5.0e-5                # half of train_lstm's start: the network starts trained
  lr_final: 1.0e-5
  schedule: linear
  warmup_env_steps: 20000
  betas: [0.9, 0.99]
  eps: 1.0e-8
  grad_clip_norm: 50.0
