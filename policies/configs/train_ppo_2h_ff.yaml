# A feed-forward policy for any area from scratch (issue #20, item 5's ours-nolstm): train_ppo_2h's
# config with the feed-forward core (network.core: ff, no memory), PPO over 64 worlds at once in one
# process, from random weights, in one stage, on scenarios drawn from the training distribution
# (env.scenario below):
#   companion train train_ppo_2h_ff
# Validation (the training curve) stays on the paper's scenario (seeds 900000-900031); the other
# suites are judged after the run.
# Measured (this config, one run, seed 0, 2 cores, git f7fbeec): 5.0 M env steps in 4157 s of
# training (~1200 steps/s); its final checkpoint is the shipped policies/ours-nolstm. On validation
# worlds never benchmarked (40 each; best baseline in brackets): paper 88.1 % (DP 83.7), nofly60
# 76.6 % (DP 59.0), wide40x80 71.3 % (CMA-ES 48.7). policies/SHIPPED.md, "A policy for any area".
name: train_ppo_2h_ff
algo: ppo
seed: 0
run_dir: runs/train_ppo_2h_ff
rollout_steps: 32           # 64 x 32 = 2048 env steps per update
total_env_steps: 5000000
checkpoint_every_updates: 50
keep_checkpoints: 3
log_every_s: 60.0

ppo:
  num_envs: 64
  epochs: 3
  minibatches: 4            # 16 rows x 32 steps = 512 decisions per Adam step
  clip_eps: 0.2
  validation_every_updates: 50
  validation_worlds: 32
  validation_seed: 900000
  scenario_every_updates: 8 # a new area every 8 updates: 256 decisions per world, so that episodes of up
                            # to ~256 primitives (an 80 x 80 area at ~75 % coverage) end within their area

env:
  lattice: paper
  invalid_action: raise
  observation:
    budget_scale_j: 320000.0      # the network sees the search energy left / 320 kJ (capped at 1): the
                                  # budgets drawn below reach 316 kJ (80 x 80 at 90 % coverage)
  reward:
    energy_weight_per_j: 6.0e-4   # the shipped policies' energy price (policies/SHIPPED.md)
  # The training distribution (policies/env_config.py, ScenarioConfig): areas of 20-80 cells per
  # side (any aspect), 0-6 no-fly rectangles of 3-8 cells, a budget at which a lawnmower covers
  # 50-90 % of the area, the paper's prior perturbations, a start anywhere valid. The altitude stays
  # within the footprint radius the edge head's action features assume (2 cells: 8-12 m at the
  # paper's sensor); the paper's scenario (30 x 30, 40 kJ, no no-fly zones, 10 m) is one point of it.
  scenario:
    enabled: true
    rows_min: 20
    rows_max: 80
    cols_min: 20
    cols_max: 80
    no_fly_min: 0
    no_fly_max: 6
    altitude_min_m: 8.0
    altitude_max_m: 11.9
    coverage_min: 0.4             # 0.4: the 40 x 80 suite's 80 kJ is a 46 % lawnmower
    coverage_max: 0.9
    base_share: 0.3               # 30 % of the draws are env.yaml's own scenario (the paper's), as a
                                  # user would anchor the run on the area they fly (0.5 measured: no
                                  # better on the paper area, policies/SHIPPED.md)

network:
  core: ff
  map_hidden: [256, 128, 64, 64]
  aux_hidden: 32
  core_size: 128
  action_head: edge
  action_hidden: 64

loss:
  gamma: 0.9
  discount_energy_j: 730.0  # gamma per 730 J flown (the shipped policies' semi-MDP discount)
  value_lambda: 0.8         # the paper's lambda-returns for the critic
  gae_lambda: 0.95
  entropy_coef: 0.01
  value_coef: 0.5
  valid_invalid_weight: 0.1
  valid_valid_weight: 0.001
  normalize_advantages: true

optim:
  lr: 3.0e-4
  lr_final: 3.0e-5
  schedule: linear
  warmup_env_steps: 20000
  grad_clip_norm: 1.0
