# Centroidal TO of thesis ch. 4.4 (eq. 11-18) and the multi-fidelity prediction horizon (ch. 5).
knots_per_phase: 8            # N_k
mu: 0.3                       # linearised friction pyramid (eq. 18)
force_max: 400.0              # N per component
friction_cone: generators     # eq. 18 as pyramid-edge weights >= 0 (bounds); "rows": 4 inequality rows per point
L_max: 5.0                    # |L| per component
friction_pyramid: outer       # eq. 18 as written (|f_t1|,|f_t2| <= mu f_n); inner: mu/sqrt(2) per axis, inside the true cone
bound_L_rate: true            # authors' code: |dL/dt| <= L_rate_max per component
L_rate_max: 5.0
bound_com_height: false       # authors' code: CoM 0.6-0.8 m above the stance foot (its frame); off: breaks LG-RHP / mf2-L (docs/thesis-reference.md)
com_height: [0.6, 0.8]
com_vel_x: [0.0, 1.5]
com_vel_yz: 1.5
double_support: [0.05, 0.5]   # phase-duration bounds [s]
single_support: [0.7, 1.2]
steep_single_support: null   # s, ours (off): the single-support lower bound on a stance patch steeper than atan(mu) (eq. 18 impulse bound, pipeline.terrain.slope)
goal: [30.0, 0.0, 0.75]       # x_g of the terminal cost (eq. 13)
terminal_weights: [10.0, 10.0, 0.0]
local_objective_weight: 1.0e4 # eq. 25 of the locally-guided 1-step NLP (terminal="local_objective")
foot_inside_patch: true
seam_clearance: 0.0    # m, ours (off): landing contact points this far from the seam where the other column's patch rises > seam_rise beside it (shin clearance)
seam_rise: 0.05        # m
front_clearance: 0.0   # m, ours (off): landing contact points this far from the front edge where the next patch of the column rises > front_rise (stance shin clearance)
front_rise: 0.05       # m
lateral_patch_margin: 0.0       # m, landing contact points kept off the side edges (ours; thesis 0; baseline-wb: wb_lateral_patch_margin)
prediction_phase_durations: [0.2, 0.5, 0.2]   # mf1-3: fixed in the prediction horizon
mf_com_height: [0.65, 0.75]   # mf1-3 prediction steps: CoM above the stance foot (authors' code, ch. 5)
psi_max: 0.55                 # trust region of eq. 21b-c
lever_scale: 1.5
force_scale: 400.0
psi_weight: 1000.0            # mf2/mf3: psi+/psi- squares in the running cost (ch. 5.2.2 gives no weight; 1 fails every episode, docs/thesis-reference.md)
# our extensions mf1-L0, mf2-L, mf3-L (named apart from the thesis's mf1-3):
ext_com_height: [0.5, 0.9]    # with bound_com_height on, set it to com_height (0.5-0.9 then fails 4/4 moderate episodes)
ext_psi_weight: 1000.0        # keeps eq. 21b-c tight (psi+ - psi- ~ a*b)
# our baseline-wb: the baseline planned for whole-body execution (PyBullet, pipeline/sim)
wb_lateral_patch_margin: 0.05 # m, landing contact points off the patch's side edges (seam clearance)
wb_com_height: [0.7, 0.85]    # m, CoM above the stance foot, bound on (no straight knee, no deep squat)
wb_mu_scale: 0.9              # planned with 0.9 mu: a friction reserve for the tracking controller
