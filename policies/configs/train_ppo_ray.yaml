# train_ppo_30min with its rollout collected by Ray actors (issue #20, item 2): the same run,
# 64 worlds per rollout split over ppo.rollout_workers = 4 actors of 16 worlds each (one CPU and
# a copy of the network each); the learner (the `companion train` process) broadcasts its weights
# every update, concatenates the actors' rollouts, learns and validates as the one-process run does.
# Start a Ray instance first, then train (README, "Training and export", PPO):
#   ray start --head --num-cpus 4        # this machine as a one-node cluster; on others:
#                                        # ray start --address=HEAD_IP:6379
#   companion train train_ppo_ray        # or --ray-address HOST:PORT; --ray-address local starts
#                                        # a private instance for the run instead
# A run waits for rollout_workers free CPUs on the cluster; every node needs this package
# installed (pip install -e '.[ray]'). rollout_workers must divide ppo.num_envs.
name: train_ppo_ray
algo: ppo
seed: 0
run_dir: runs/train_ppo_ray
ray_address: auto           # the cluster `ray start --head` started on this machine
rollout_steps: 32           # 64 x 32 = 2048 env steps per update
total_env_steps: 1500000    # as train_ppo_30min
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
  world_pool_size: 2048     # pre-generated training worlds per actor (companion.worlds.world.WorldPool)
  rollout_workers: 4        # Ray actors, 16 worlds each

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
