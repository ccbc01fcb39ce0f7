# Baseline planner parameters (companion.planners.config). Every key is listed with its default;
# a test keeps this file equal to the dataclass defaults. Utility units: bits of expected entropy
# reduction, belief mass (sum of beliefs) or cells; cost_per_kj = utility lost per kJ of energy.

greedy:                    # one-step utility f1 * belief + f2 * expected entropy reduction - cost
  belief_weight: 1.0       # f1 (the reference code wired its weights to the wrong parameter)
  entropy_weight: 1.0      # f2
  cost_per_kj: 0.5

dp:                        # receding horizon: best sequence of `depth` primitives, fly one, replan
  depth: 3
  exhaustive_depth: 2      # all sequences to depth 2 (up to 80 x 80) ...
  beam_per_action: 2       # ... then the 2 best continuations of every first action to depth 3
  belief_weight: 0.0       # the paper's DP maximises information gain
  entropy_weight: 1.0
  cost_per_kj: 0.5
  discount: 1.0

cmaes:                     # CMA-ES (cma package) over 5 desired displacements; fly the best plan
  horizon: 5               # the paper: 5 primitives
  population: 200          # the paper: ~200
  max_generations: 100     # the paper: up to 100 ...
  tol_generations: 10      # ... stopping early after 10 generations without a better plan
  sigma0: 0.5              # initial step, in units of the longest primitive
  execute_steps: 5         # fly the whole plan, then replan (the paper's "limited online planning")
  belief_weight: 0.0
  entropy_weight: 1.0
  cost_per_kj: 0.5

coverage:                  # newly covered cells over a 2-primitive horizon, each cell once
  depth: 2
  exhaustive_depth: 2
  beam_per_action: 2
  cost_per_kj: 0.0
  frontier_weight: 0.01    # tie-break: per cell of distance from the sequence end to uncovered ground

prioritised_coverage:      # belief mass of newly covered cells over a 2-primitive horizon
  depth: 2
  exhaustive_depth: 2
  beam_per_action: 2
  cost_per_kj: 0.0
  frontier_weight: 0.01

lawnmower:                 # boustrophedon sweep, the classic search-and-rescue pattern
  lane_axis: east          # lanes run east-west (or: north)
  lane_spacing_m: 0.0      # 0 = the footprint's width
  inset_m: -1.0            # negative = the footprint's half-width from the edges
  lookahead_m: 4.0         # carrot distance along the path (m)
  speed_m_s: 1.0           # speed wanted along the path at each primitive's end (m/s)
  velocity_weight_s: 0.5   # end-velocity error (m/s) weight against carrot distance (m)

random: {}                 # uniformly random valid primitive
