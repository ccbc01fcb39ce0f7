# "Beat DP in 30 minutes from scratch" (issue #20, item 4): PPO over 64 worlds at once in one
# process, the feed-forward network with the edge action head, from random weights, in one stage:
#   companion train train_ppo_30min
# Measured (one run, seed 0, on the shared 2-core machine with other work beside it): 1.5 M env
# steps in 1561 s of training; the final greedy policy finds 87.4 % on the 32 validation worlds
# (seeds 900000-900031, never benchmarked) where DP finds 77.0 %, and 85.2 +/- 11.4 % on the
# paper suite's 100 benchmark worlds where DP finds 80.4 +/- 12.1 (paired +4.8 +/- 1.4).
# validation.csv and training_curve.png in the run dir give the curve against env steps and
# wall time; 0.6 M steps (the first size tried) stopped at 79.7 %, still climbing.
name: train_ppo_30min
algo: ppo
seed: 0
run_dir: runs/train_ppo_30min
rollout_steps: 32           # 64 x 32 = 2048 env steps per update
total_env_steps: 1500000    # ~26 min at the ~960 env steps/s (validation included) measured here
checkpoint_every_updates: 50
keep_checkpoints: 3
log_every_s: 30.0

ppo:                        # policies.train.config.PPOConfig
  num_envs: 64
  epochs: 3
  minibatches: 4            # 16 rows x 32 steps = 512 decisions per Adam step
  clip_eps: 0.2
  validation_every_updates: 25
  validation_worlds: 32
  validation_seed: 900000
  world_pool_size: 2048     # pre-generated training worlds (companion.worlds.world.WorldPool)

env:                        # the paper's setting (policies/configs/env.yaml): the paper suite's
  lattice: paper            # scenario; scenario randomisation stays off (see below)
  invalid_action: raise
  reward:
    energy_weight_per_j: 6.0e-4   # the shipped policies' final energy price (policies/SHIPPED.md)

# Scenario randomisation (env.scenario, policies/env_config.py) is off here: the goal is the paper
# suite, and the edge head's action features use the footprint radius of one altitude, so a run
# that randomises the altitude should keep it within one footprint radius (altitude_min_m /
# altitude_max_m) or use action_head: index.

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
  grad_clip_norm: 1.0       # PPO's usual clip of the minibatch gradient (the A3C's 50 is per rollout)
