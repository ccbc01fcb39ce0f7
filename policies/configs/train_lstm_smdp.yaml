# Ours-LSTM, stage 4: stage 3's pick fine-tuned with a semi-MDP discount, gamma per joule flown
# instead of per decision, and half its energy price (policies/SHIPPED.md, "Energy myopia").
# Train train_ff.yaml, train_lstm.yaml, train_lstm_energy.yaml, then this:
#                                          companion train policies/configs/train_lstm_smdp.yaml
# Resume after a stop:                     companion train policies/configs/train_lstm_smdp.yaml --resume
# Stage 6 (train_lstm_long.yaml) starts from its checkpoint after 2000 updates (1.02 M steps),
# picked on the validation worlds 5000-5099 / 6000-6099 / 7000-7099 (never the benchmark's),
# which was ours-lstm before stage 6. To fine-tune the shipped policy itself on your own reward,
# set init_weights: policies/ours-lstm in train_lstm_wide2.yaml (the shipped network's sizes:
# a 256-unit core, a 128-unit edge head). One worker process x 16 worlds beside a second
# experiment on the 2-core machine; alone, set workers: 2.
name: train_lstm_smdp
seed: 42
run_dir: runs/train_lstm_smdp
workers: 1
envs_per_worker: 16
rollout_steps: 32
total_env_steps: 6000000
max_episodes: null
checkpoint_every_updates: 250
keep_checkpoints: 30
log_every_s: 30.0
ray_address: null
init_weights: runs/train_lstm_energy/checkpoints/ckpt_000002000.pt   # stage 3's pick

env:                        # policies.env_config.EnvConfig: the paper's setting but the reward
  lattice: paper
  invalid_action: raise
  reward:                   # policies.reward.RewardConfig: the paper's terms plus an energy price
    energy_weight_per_j: 6.0e-4   # half of stage 3's: the discount below prices energy too

network:                    # as train_lstm.yaml (the weights carry over whole)
  core: ff_gru
  map_hidden: [256, 128, 64, 64]
  aux_hidden: 32
  core_size: 128
  action_head: edge
  action_hidden: 64

loss:                       # as train_lstm.yaml
  gamma: 0.9
  value_lambda: 0.8
  gae_lambda: 0.95
  entropy_coef: 0.01
  value_coef: 0.5
  valid_invalid_weight: 0.1
  valid_valid_weight: 0.001
  normalize_advantages: false
  discount_energy_j: 730.0   # gamma 0.9 per 730 J flown (the mean step of stage 3's episodes), not per decision

optim:
  lr: 5.0e-5                # half of train_lstm's start: the network starts trained
  lr_final: 1.0e-5
  schedule: linear
  warmup_env_steps: 20000
  betas: [0.9, 0.99]
  eps: 1.0e-8
  grad_clip_norm: 50.0
