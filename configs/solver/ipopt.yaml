# IPOPT with MUMPS through CasADi (SX + expand), warm-started from the same-swing-side solve.
name: ipopt
max_iter: 500
tol: 1.0e-6
constr_viol_tol: 1.0e-6
acceptable: false
warm_start: true
warm_start_duals: true
warm_mu_init: 1.0e-3
warm_bound_push: 1.0e-4
mumps_pivot_order: 0
nlp_scaling_method: none   # gradient-based scaling costs ~6 iterations per cycle here
max_wall_time: 60.0
print_level: 0
extra: {}
