# A tiny run for tests and for checking an installation (~10 s on 2 cores):
#   companion train policies/configs/train_smoke.yaml --run-dir /tmp/smoke
# Short episodes (8 kJ, ~8 primitives), 2 workers x 4 worlds, 8-decision rollouts.
name: train_smoke
seed: 0
run_dir: runs/train_smoke
workers: 2
envs_per_worker: 4
rollout_steps: 8
total_env_steps: 256
checkpoint_every_updates: 4
keep_checkpoints: 2
log_every_s: 1.0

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

optim:
  lr: 3.0e-4
  lr_final: 3.0e-5
  schedule: linear
