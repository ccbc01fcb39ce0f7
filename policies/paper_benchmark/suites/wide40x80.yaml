# A long, narrow area: 40 x 80 cells (3.56x the paper's area), 80 kJ (at the paper's
# lawnmower energy per cell, enough for ~46 % of it). The paper's counts scaled as nofly60 scales
# them, by the square root of the area ratio (x 1.89): 6-8 ground-truth components (3-4 in
# the paper), 19-55 targets (10-29); no no-fly zone; the rest is the paper's world model.
name: wide40x80
description: "40 x 80 cells, 6-8 GT components, 19-55 targets, no no-fly zones, 80 kJ"
seed: 20000        # worlds 20000..20029: seeds 20000-24999 are this suite's
maps: 30
budget_j: 80000.0
world:
  rows: 40
  cols: 80
  gt_components_min: 6
  gt_components_max: 8
  targets_min: 19
  targets_max: 55
