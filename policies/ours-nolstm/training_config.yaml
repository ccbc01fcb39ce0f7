# The exact config of the run this policy was exported from: `companion train
# /work/eval/train_ppo_2h_ff.yaml --dp-level 77.0 --run-dir runs/train_ppo_2h_ff --export ...` at git
# f7fbeec (clean), from random weights, in one stage, on this project's 2-core machine; the policy
# is its final checkpoint (2442 updates, 5,001,216 env steps, 4,157 s of training).
# policies/configs/train_ppo_2h_ff.yaml is this config.
name: train_ppo_2h_ff
seed: 0
run_dir: runs/train_ppo_2h_ff
workers: 2
envs_per_worker: 16
rollout_steps: 32
total_env_steps: 5000000
max_episodes: null
checkpoint_every_updates: 50
keep_checkpoints: 3
log_every_s: 60.0
a3c_validation_every_updates: 0
ray_address: null
init_weights: null
init_widen: false
algo: ppo
env:
  lattice: paper
  sample_dt_s: 0.1
  max_steps: null
  invalid_action: raise
  world_files: []
  search:
    budget_j: 40000.0
    altitude_m: null
    found_threshold: 0.95
  observation:
    window_cells: 16
    scales:
    - 1
    - 2
    - 4
    channels:
    - belief
    - obstacle
    - coverage
    coverage_mode: seen
    coverage_count_max: 4
    pool: max
    budget_scale_j: 320000.0
  reward:
    entropy_weight: 10.0
    coverage_weight: 15.0
    cost_weight: 0.0001
    energy_weight_per_j: 0.0006
    target_bonus_total: 100.0
    invalid_action_penalty: 0.0
    coverage_counts_found: true
  world:
    rows: 30
    cols: 30
    cell_m: 1.0
    origin_n_m: 0.0
    origin_e_m: 0.0
    gt_components_min: 3
    gt_components_max: 4
    cov_diag_min_cells2: 30.0
    cov_diag_max_cells2: 40.0
    cov_offdiag_max_cells2: 15.0
    targets_min: 10
    targets_max: 29
    targets_avoid_no_fly: false
    gt_weight_mean: 0.0
    gt_weight_std: 0.25
    centre_shift_std_cells: 0.0
    noise_extra_components: 5
    noise_min_separation_cells: 4.0
    discrete_noise_scale: 0.2
    discrete_noise_mean: 0.5
    discrete_noise_std: 1.0
    discrete_noise_max: 0.3
    prior_min: 0.1
    prior_max: 0.9
    kl_truth_map: clipped
    no_fly_rects: []
    random_no_fly: 0
    random_no_fly_side_min: 2
    random_no_fly_side_max: 5
  sensor:
    ref_altitude_m: 10.0
    ref_half_width_m: 2.5
    footprint_scales_with_altitude: true
    centre_error: 0.01
    error_per_m_from_centre: 0.1
    error_per_m_altitude: 0.004
    distance_metric: chebyshev
    min_error_rate: 0.001
    max_error_rate: 0.45
    min_altitude_m: 2.0
    max_altitude_m: 60.0
  true_sensor: null
  scenario:
    enabled: true
    rows_min: 20
    rows_max: 80
    cols_min: 20
    cols_max: 80
    no_fly_min: 0
    no_fly_max: 6
    no_fly_side_min: 3
    no_fly_side_max: 8
    altitude_min_m: 8.0
    altitude_max_m: 11.9
    coverage_min: 0.4
    coverage_max: 0.9
    lawnmower_j_per_cell: 54.869684499314126
    base_share: 0.3
network:
  core: ff
  map_hidden:
  - 256
  - 128
  - 64
  - 64
  aux_hidden: 32
  core_size: 128
  action_head: edge
  action_hidden: 64
  edge_seen_features: false
  map_conv: []
loss:
  gamma: 0.9
  value_lambda: 0.8
  gae_lambda: 0.95
  entropy_coef: 0.01
  value_coef: 0.5
  valid_invalid_weight: 0.1
  valid_valid_weight: 0.001
  normalize_advantages: true
  discount_energy_j: 730.0
optim:
  lr: 0.0003
  lr_final: 3.0e-05
  schedule: linear
  warmup_env_steps: 20000
  betas:
  - 0.9
  - 0.99
  eps: 1.0e-08
  grad_clip_norm: 1.0
ppo:
  num_envs: 64
  epochs: 3
  minibatches: 4
  clip_eps: 0.2
  validation_every_updates: 50
  validation_worlds: 32
  validation_seed: 900000
  scenario_every_updates: 8
  world_pool_size: 0
  rollout_workers: 1
