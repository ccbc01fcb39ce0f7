# Agile 2-D lattice for real flight at search altitude (~30 m), on a belief grid of cells of a
# few metres. Rebuild: python -m primitives build primitives/configs/agile.yaml -o primitives/data/agile.json
#
# Why these numbers:
# * v_max = a_max = 5: a typical multirotor search speed (ArduPilot's position controller
#   defaults to 5 m/s horizontally) and an acceleration a loaded quadrotor holds without
#   saturating its tilt (~27 deg); it stops from full speed in v^2 / 2a = 2.5 m.
# * half_tile_m = 5 (tile 10 m): the paper's lattice has P = v_max^2 / a_max (1.5 m for 1.5
#   m/s and 1.5 m/s^2); keeping that ratio gives P = 5 m. Scaling length, speed and
#   acceleration by the same factor s = 10/3 keeps the time scale, so
# * rho = 1000 * s^2 = 11111.1: the control effort scales as s^2, so the same rho/effort
#   trade-off (and the same durations, ~1-10 s, one decision every ~4.5 s) needs rho * s^2.
#   Edges then cover ~1-23 m: 0.3-7 cells of ~3.3 m, the paper's 0.3-7 cells of 1 m.
# * 20 vertices, at most 80 edges per vertex: the paper's action space (80-way head, 20-vertex
#   one-hot), which the learned policy and the classic planners' search depth are sized for;
#   the greedy dispersion has flattened by 20 vertices (see `python -m primitives info`), so
#   more vertices would mostly widen the action space.
# With the same Sobol seed this is, by construction, the paper lattice scaled by 10/3 in space
# (vertex positions are re-rounded to 2^-16 m): a policy's behaviour in cells carries over.
name: agile
description: >-
  Agile 2-D lattice for real flight at ~30 m: v_max = a_max = 5, tile 10 m, rho = 1000 (10/3)^2,
  20 vertices, at most 80 edges per vertex: the paper's lattice at 10/3 the length scale.
dims: 2
q: 3
half_tile_m: 5.0
v_max_m_s: 5.0
a_max_m_s2: 5.0
rho: 11111.111111111111
n_vertices: 20
max_edges_per_vertex: 80
tiling: true
n_dense: 2048
seed: 0
edge_cost_factor: 2.0
t_max_s: 10.0
stretch: 1.1
