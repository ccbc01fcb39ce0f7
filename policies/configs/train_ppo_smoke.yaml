# A tiny PPO run for tests and for checking an installation (~15 s on 2 loaded cores):
#   companion train train_ppo_smoke --run-dir /tmp/ppo_smoke
# Short episodes (8 kJ, ~8 primitives), 8 worlds at once, 8-decision rollouts, a GRU core.
name: train_ppo_smoke
algo: ppo
seed: 0
run_dir: runs/train_ppo_smoke
rollout_steps: 8
total_env_steps: 256
checkpoint_every_updates: 2
keep_checkpoints: 2
log_every_s: 1.0

ppo:
  num_envs: 8
  epochs: 2
  minibatches: 2
  validation_every_updates: 2
  validation_worlds: 4

env:
  lattice: paper
  invalid_action: raise
  search:
    budget_j: 8000.0

network:
  core: gru
  map_hidden: [64, 32]
  aux_hidden: 16
  core_size: 32

loss:
  normalize_advantages: true

optim:
  lr: 3.0e-4
  lr_final: 3.0e-5
  schedule: linear
