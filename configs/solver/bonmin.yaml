# Gait-pattern search (thesis ch. 9.3.2; pipeline.gait.search.GaitSearchConfig).
# Load into the `gait_search` section:  defaults: [..., {solver@gait_search: bonmin}]
# (or on the command line: +solver@gait_search=bonmin). Paper scale: n_restarts 50.
n_restarts: 4            # Bonmin (B-BB) restarts per gait task (thesis: 50)
method: bonmin           # bonmin | exhaustive (2-D: every pruned contact pattern, IPOPT)
knots_per_phase: 10
n_phases: 4
time_limit: 600.0        # s per Bonmin restart
node_limit: 100000
allowable_fraction_gap: 0.01
prune: true              # symmetry / infeasibility cuts on the gait-pattern binaries
exhaustive_workers: 1
exhaustive_inits: 1
exhaustive_max_iter: 400   # IPOPT cap per pattern (feasible patterns converge in < 100 iterations)
exhaustive_refine_top: 0   # re-solve the cheapest patterns again (local minima) ...
exhaustive_refine_inits: 2 # ... from this many more random guesses each
verify_tol: 1.0e-4
tie_tolerance: 1.0e-3        # near-tied gaits (cost within 0.1 %): answer the one with the most contacts
# the local search (pipeline.gait.local_search, ours; method: local)
local_beam: 2
local_restarts: 1
local_max_evals: 400
local_time_limit: 600.0
seed_map: ""
local_max_iter: 150
local_init: incumbent
local_all_expansions: false
local_polish_top: 0          # the cheapest verified classes re-solved (cap exhaustive_max_iter)
local_retry_random: false    # a failed incumbent warm start solved again from a random guess
local_seed_inits: 1          # random initial guesses per seed (thesis gait / map prediction), the cheapest verified kept
per_model: {}              # per robot model: fields replaced for its tasks, e.g. {anymal: {method: local}}
