# Ours-noLSTM: the feed-forward policy. Train:  companion train policies/configs/train_ff.yaml
# Resume after a stop:                         companion train policies/configs/train_ff.yaml --resume
# Export for flight:                           companion export runs/train_ff/checkpoints/latest.pt -o policies/ours-nolstm
# The shipped policy's run (policies/SHIPPED.md): one worker process x 16 worlds, 32-decision
# rollouts (512 environment steps per update), both variants trained at once on the 2-core
# machine; training one variant alone, set workers: 2. Episodes are ~40 primitives at the 40 kJ
# budget. Every key is documented in policies/train/config.py.
name: train_ff
seed: 0
run_dir: runs/train_ff
workers: 1
envs_per_worker: 16
rollout_steps: 32
total_env_steps: 7500000
max_episodes: null
checkpoint_every_updates: 500
keep_checkpoints: 3
log_every_s: 30.0
ray_address: null

env:                        # policies.env_config.EnvConfig: the paper's setting (policies/configs/env.yaml)
  lattice: paper
  invalid_action: raise     # sampling is masked: an invalid action is a bug and stops the run

network:                    # policies.networks.NetworkConfig
  core: ff                  # feed-forward core (Ours-noLSTM)
  map_hidden: [256, 128, 64, 64]
  aux_hidden: 32
  core_size: 128
  action_head: edge         # score actions from their primitives (policies/action_features.py)
  action_hidden: 64
  map_conv: []              # optional 3x3 conv path over the maps (policies/networks.py): channels per layer, e.g. [16, 32]

loss:                       # policies.losses.LossConfig
  gamma: 0.9
  value_lambda: 0.8         # the paper's lambda for the critic's lambda-returns
  gae_lambda: 0.95
  entropy_coef: 0.01
  value_coef: 0.5
  valid_invalid_weight: 0.1
  valid_valid_weight: 0.001
  normalize_advantages: false

optim:                      # policies.train.config.OptimConfig
  lr: 2.0e-4
  lr_final: 2.0e-5
  schedule: linear          # 2e-4 -> 2e-5 over total_env_steps (never below lr_final)
  warmup_env_steps: 20000
  betas: [0.9, 0.99]
  eps: 1.0e-8
  grad_clip_norm: 50.0
