"""A3C training of the learned planner: config, LR schedule, shared Adam, rollouts, workers, checkpoints."""
