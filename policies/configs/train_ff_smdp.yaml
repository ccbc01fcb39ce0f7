# Ours-noLSTM, stage 2 (ours-nolstm until stage 3, train_ff_long.yaml): train_ff.yaml's final
# weights fine-tuned with the objective the recurrent policy reached in its stages 3-4
# (policies/SHIPPED.md): an energy price of 6e-4 per J and gamma 0.9 per 730 J flown instead of
# per decision, in one go.
# Train train_ff.yaml, then this:          companion train policies/configs/train_ff_smdp.yaml
# Resume after a stop:                     companion train policies/configs/train_ff_smdp.yaml --resume
# Export for flight:                       companion export runs/train_ff_smdp/checkpoints/ckpt_000001250.pt -o policies/ours-nolstm
# The shipped policy is this run's checkpoint after 1250 updates (0.64 M steps), picked on the
# validation worlds 5000-5099 / 6000-6099 / 7000-7099 (never the benchmark's). One worker
# process x 16 worlds beside a second experiment on the 2-core machine; alone, set workers: 2.
name: train_ff_smdp
seed: 65
run_dir: runs/train_ff_smdp
workers: 1
envs_per_worker: 16
rollout_steps: 32
total_env_steps: 6000000
max_episodes: null
checkpoint_every_updates: 250
keep_checkpoints: 40
log_every_s: 30.0
ray_address: null
init_weights: runs/train_ff/checkpoints/latest.pt   # stage 1, the previous ours-nolstm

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

loss:                       # as train_ff.yaml, but the discount per joule
  gamma: 0.9
  value_lambda: 0.8
  gae_lambda: 0.95
  entropy_coef: 0.01
  value_coef: 0.5
  valid_invalid_weight: 0.1
  valid_valid_weight: 0.001
  normalize_advantages: false
  discount_energy_j: 730.0  # gamma 0.9 per 730 J flown (as train_lstm_smdp.yaml), not per decision

optim:
  lr: 1.0e-4                # half of train_ff's start: the network starts trained
  lr_final: 1.0e-5
  schedule: linear
  warmup_env_steps: 20000
  betas: [0.9, 0.99]
  eps: 1.0e-8
  grad_clip_norm: 50.0
