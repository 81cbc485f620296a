# fatrop (Riccati-based interior point, through CasADi) on the stage-wise form of the centroidal
# NLP, structure given explicitly (pipeline/solvers/fatrop.py). Not the default: ipopt stays the
# reference (artifacts/bench/solvers.json compares both on the same cycles).
# extra: fatrop's own options (checked against fatrop's registry before work), e.g. {mu_init: 0.1}
name: fatrop
max_iter: 500
tol: 1.0e-6
constr_viol_tol: 1.0e-6
acceptable: false
warm_start: true          # the shifted previous solution as the primal guess (fatrop takes no duals)
warm_start_duals: false
warm_mu_init: 1.0e-3      # IPOPT-only settings below keep their defaults
warm_bound_push: 1.0e-4
mumps_pivot_order: 0
nlp_scaling_method: none
max_wall_time: 60.0
print_level: 0
extra: {}
