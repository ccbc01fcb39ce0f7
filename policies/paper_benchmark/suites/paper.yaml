# The paper's benchmark (Table 1): 30 x 30 cells of 1 m, 3-4 ground-truth components, 10-29
# targets, no no-fly zone, 40 kJ. `companion benchmark` without --suite flies this one.
name: paper
description: "the paper's setting: 30 x 30 cells, 40 kJ, no no-fly zones"
seed: 0            # worlds 0..99: seeds 0-4999 are this suite's (policies/paper_benchmark/suites.py)
maps: 100
budget_j: 40000.0
world: {}          # companion.worlds.WorldConfig: the paper's defaults (companion/configs/worlds.yaml)
