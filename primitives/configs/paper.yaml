# The paper's lattice (Goel et al., via its public reference implementation): a 2-D
# jerk-input (q = 3) lattice, 20 vertices, max_state [1.5 m, 1.5 m/s, 1.5 m/s^2], rho = 1000,
# tiling on (tile width 2 * 1.5 = 3 m, 9 tiles), at most 80 edges per vertex (the 80-way
# action space). Rebuild: python -m primitives build primitives/configs/paper.yaml -o primitives/data/paper.json
name: paper
description: >-
  Paper scale: 2-D, q = 3, 20 vertices, max_state [1.5 m, 1.5 m/s, 1.5 m/s^2], rho = 1000,
  tiling, at most 80 edges per vertex.
dims: 2
q: 3
half_tile_m: 1.5
v_max_m_s: 1.5
a_max_m_s2: 1.5
rho: 1000
n_vertices: 20
max_edges_per_vertex: 80
tiling: true
# 2048 Sobol samples of the 6-D state box: twice the reference's 1024; building takes ~15 s.
n_dense: 2048
seed: 0
edge_cost_factor: 2.0
t_max_s: 10.0
stretch: 1.1
