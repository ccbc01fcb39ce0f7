# World generation (companion.worlds.world.WorldConfig): the paper's defaults. Lengths in cells.
rows: 30
cols: 30
cell_m: 1.0
origin_n_m: 0.0                 # south-west corner of the area in local NED (m)
origin_e_m: 0.0
gt_components_min: 3            # ground-truth GMM components
gt_components_max: 4
cov_diag_min_cells2: 30.0
cov_diag_max_cells2: 40.0
cov_offdiag_max_cells2: 15.0
targets_min: 10                 # distinct target cells
targets_max: 29
targets_avoid_no_fly: false
gt_weight_mean: 0.0             # tau = clip(N(mean, std^2), 0, 1): GT weight in the prior
gt_weight_std: 0.25
centre_shift_std_cells: 0.0     # perturbation 1: shift of the GT centres (off, as in the reference)
noise_extra_components: 5       # perturbation 2: noise GMM of n_GT + 5 components ...
noise_min_separation_cells: 4.0 # ... at least this far from every GT centre
discrete_noise_scale: 0.2       # perturbation 3: 0.2 * clip(|N(0.5, 1)|, 1e-6, 0.3) per cell
discrete_noise_mean: 0.5
discrete_noise_std: 1.0
discrete_noise_max: 0.3
prior_min: 0.1
prior_max: 0.9
kl_truth_map: clipped           # GT on the prior's scale for World.kl (or: density)
no_fly_rects: []                # [[row_start, col_start, row_stop, col_stop], ...] half-open
random_no_fly: 0
random_no_fly_side_min: 2
random_no_fly_side_max: 5
