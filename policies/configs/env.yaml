# Search environment (policies.env.SearchEnv / policies.batched_env.BatchedSearchEnv), loaded by
# policies.env_config.EnvConfig.from_yaml. Defaults = the paper's setting. Relative paths are
# resolved against this file's directory.
lattice: paper                  # shipped lattice primitives/data/NAME.json, or a path to a lattice file
sample_dt_s: 0.1                # sensing sample spacing along a primitive (s)
max_steps: null                 # truncate an episode after this many steps (null: only the budget ends it)
invalid_action: noop            # noop: fly nothing, charge reward.invalid_action_penalty; raise: ValueError
world_files: []                 # world files to cycle through; empty: generate a world per episode

search:                         # companion.core.simulate.SearchConfig
  budget_j: 40000.0             # energy budget of one search (J); why 40 kJ: companion/core/simulate.py
  altitude_m: null              # search altitude (m above ground); null: the sensor's reference altitude
  found_threshold: 0.95         # belief at which a target cell counts as found

observation:                    # companion.core.observation.ObservationConfig
  window_cells: 16              # side of every pooled window (cells)
  scales: [1, 2, 4]             # window k covers window_cells * scale cells per side
  channels: [belief, obstacle, coverage]
  coverage_mode: seen           # seen (0/1) or count (readings / coverage_count_max, capped at 1)
  coverage_count_max: 4
  pool: max                     # max (the paper) or mean
  budget_scale_j: null          # null (the paper) or J: adds "budget" = search energy left / this, capped at 1

reward:                         # policies.reward.RewardConfig
  entropy_weight: 10.0          # x entropy reduction this step, bits per cell
  coverage_weight: 15.0         # x belief mass seen this step / initial total belief
  cost_weight: 1.0e-4           # x lattice edge cost (penalty)
  energy_weight_per_j: 0.0      # x edge energy in J (penalty); 0: off
  target_bonus_total: 100.0     # for finding all of a map's targets, split equally among them
  invalid_action_penalty: 0.0   # per invalid action under invalid_action: noop
  coverage_counts_found: true   # the coverage term counts cells already found (the paper); false: not

world: {}                       # companion.worlds.world.WorldConfig overrides for generated worlds
                                # (defaults: companion/configs/worlds.yaml, the paper's 30 x 30 maps)
sensor: {}                      # companion.core.sensor.SensorConfig overrides: the model the belief assumes
true_sensor: null               # a SensorConfig mapping for the simulated camera (model mismatch)
