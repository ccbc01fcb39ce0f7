# Ours-noLSTM, stage 3 (the feed-forward policy shipped until stop 28; ours-nolstm is now
# train_ppo_2h_ff.yaml's): stage 2's pick (train_ff_smdp.yaml) fine-tuned with the recurrent
# policy's stage 6 horizon, gamma 0.95 per 730 J flown instead of 0.9 (policies/SHIPPED.md,
# "The feed-forward policy, a longer horizon (step 7)").
# Train train_ff.yaml, train_ff_smdp.yaml, then this:
#                                          companion train policies/configs/train_ff_long.yaml
# Resume after a stop:                     companion train policies/configs/train_ff_long.yaml --resume
# Export for flight:                       companion export runs/train_ff_long/checkpoints/ckpt_000003125.pt -o runs/ours-ff-a3c
# The policy shipped until stop 28 is this run's final checkpoint (3125 updates, 1.6 M steps),
# chosen before it was scored. One worker process x 16 worlds beside other work on the 2-core
# machine.
name: train_ff_long
seed: 81
run_dir: runs/train_ff_long
workers: 1
envs_per_worker: 16
rollout_steps: 32
total_env_steps: 1600000
max_episodes: null
checkpoint_every_updates: 250
keep_checkpoints: 40
log_every_s: 30.0
ray_address: null
init_weights: runs/train_ff_smdp/checkpoints/ckpt_000001250.pt   # stage 2's pick, the previous ours-nolstm

env:                        # policies.env_config.EnvConfig: the paper's setting but the reward
  lattice: paper
  invalid_action: raise
  reward:                   # policies.reward.RewardConfig: the paper's terms plus an energy price
    energy_weight_per_j: 6.0e-4

network:                    # as train_ff.yaml (the weights carry over whole)
  core: ff
  map_hidden: [256, 128, 64, 64]
  aux_hidden: 32
  core_size: 128
  action_head: edge
  action_hidden: 64

loss:                       # as train_ff_smdp.yaml but gamma
  gamma: 0.95               # stage 2's 0.9: the recurrent policy's stage 6 horizon
  value_lambda: 0.8
  gae_lambda: 0.95
  entropy_coef: 0.01
  value_coef: 0.5
  valid_invalid_weight: 0.1
  valid_valid_weight: 0.001
  normalize_advantages: false
  discount_energy_j: 730.0  # gamma per 730 J flown (as train_lstm_long.yaml), not per decision

optim:
  lr: 5.0e-5                # as train_lstm_long.yaml: the network starts trained
  lr_final: 1.0e-5
  schedule: linear
  warmup_env_steps: 20000
  betas: [0.9, 0.99]
  eps: 1.0e-8
  grad_clip_norm: 50.0
