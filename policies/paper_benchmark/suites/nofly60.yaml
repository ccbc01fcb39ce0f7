# A larger area with no-fly zones: 60 x 60 cells (4x the paper's area), 5 random no-fly
# rectangles with sides of 3-8 cells, 6-8 ground-truth components and 20-58 targets (twice the
# paper's), 120 kJ (at the paper's lawnmower energy per cell, 40 kJ / (0.81 x 900 cells),
# enough for ~61 % of it). Targets are never placed inside a no-fly rectangle (no planner may
# fly over one; the suite compares planners, not that rule). The rest is the paper's world model.
name: nofly60
description: "60 x 60 cells, 5 no-fly rectangles of 3-8 cells, 6-8 GT components, 20-58 targets, 120 kJ"
seed: 10000        # worlds 10000..10029: seeds 10000-14999 are this suite's
maps: 30
budget_j: 120000.0
world:
  rows: 60
  cols: 60
  gt_components_min: 6
  gt_components_max: 8
  targets_min: 20
  targets_max: 58
  targets_avoid_no_fly: true
  random_no_fly: 5
  random_no_fly_side_min: 3
  random_no_fly_side_max: 8
