# fatrop (Riccati-based interior point, through CasADi) on the stage-wise form of the centroidal
# NLP, structure given explicitly (pipeline/solvers/fatrop.py). Not the default: ipopt stays the
# reference (artifacts/bench/solvers.json compares both on the same cycles).
# extra: fatrop's own options (checked against fatrop's registry before work), e.g. {mu_init: 0.1}
name: fatrop
max_iter: 500
tol: 1.0e-4               # fatrop's KKT error is not scaled by the multipliers' size as IPOPT's is (IPOPT's 1e-6 is
                          # on the dual infeasibility over s_d >= 1); at 1e-6 fatrop reaches primal 1e-10 and stalls at
                          # dual 1.8e-5 until its cap; at 1e-4 it converges on the bench cycles (docs/history.md)
constr_viol_tol: 1.0e-6   # the primal side as IPOPT's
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
