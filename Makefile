# Learning to plan multi-contact locomotion online: one target per pipeline stage.
# Hydra overrides pass through ARGS, e.g. `make terrains ARGS="experiment=smoke terrain.n_steps=8"`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.setup-stamp
ARGS   ?=
PYTEST_ARGS ?=
# pytest-xdist workers; each test file stays on one worker (its module fixtures are built once)
TEST_JOBS ?= 2

RUN    := $(PY) -m pipeline run

.PHONY: help setup all test verify show bench bench-rhp clean-artifacts terrains gait-tasks kinematics rollouts rhp-report gait-search gait-map bench-gait
.DEFAULT_GOAL := help

help: ## list the targets (stage targets take ARGS="key=value ...")
	@awk 'BEGIN{FS=":.*## "} /^[a-zA-Z_-]+:.*## /{printf "  %-16s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

setup: $(STAMP) ## create .venv and install the project (idempotent; seconds when nothing changed)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

all: setup ## run every stage in dependency order on the default config (experiment=demo)
	$(PY) -m pipeline all $(ARGS)

test: setup ## run the test suite (small configs, real solvers)
	$(PY) -m pytest -n $(TEST_JOBS) --dist loadfile $(PYTEST_ARGS)

verify: setup ## re-hash every artifact; fails naming each corrupted or missing file
	$(PY) -m pipeline verify $(ARGS)

show: setup ## list published artifact versions per stage
	$(PY) -m pipeline show $(ARGS)

# --- stages (each runs `python -m pipeline run <stage>`; missing inputs are produced first) ---
terrains: setup ## stage: sample terrains (patches.parquet, terrains.png)
	$(RUN) $@ $(ARGS)

gait-tasks: setup ## stage: gait-search task set, v x T x slope x objective (tasks.parquet)
	$(RUN) $@ $(ARGS)

kinematics: setup ## stage: Talos kinematic polytopes from sampled URDF configurations (eq. 15-16)
	$(RUN) $@ $(ARGS)

rollouts: setup ## stage: RHP episodes, baseline and multi-fidelity x prediction steps (cycles/episodes/trajectories)
	$(RUN) $@ $(ARGS)

rhp-report: setup ## stage: thesis Tables 2-6 (baseline, mf, LG-RHP, augmentation) with the thesis numbers beside, figures
	$(RUN) $@ $(ARGS)

gait-search: setup ## stage: MINLP gait search per gait task (Bonmin restarts or exhaustive IPOPT)
	$(RUN) $@ $(ARGS)

gait-map: setup ## stage: gait-map classifiers (numpy-loadable), per-gait warm starts, map figures
	$(RUN) $@ $(ARGS)

# --- benchmarks (JSON under artifacts/bench/; BENCH_ARGS pass through) ---
BENCH_ARGS ?=
bench: bench-rhp bench-gait ## run every benchmark

bench-rhp: setup ## benchmark: RHP solve time / iterations / success per method and horizon (BENCH_ARGS=--quick)
	$(PY) -m benchmarks.rhp --out artifacts/bench/rhp.json $(BENCH_ARGS)

bench-gait: setup ## benchmark: thesis Tables 7/8 (MINLP vs fixed-gait TO, random vs warm start)
	$(PY) -m benchmarks.gait artifacts/bench/gait.json $(BENCH_ARGS)

clean-artifacts: ## delete the local artifact store (artifacts/*, keeps its README and the tracked 3-D gait reference)
	find artifacts -mindepth 1 -maxdepth 1 ! -name README.md ! -name bench -exec rm -rf {} +
	find artifacts/bench -mindepth 1 -maxdepth 1 ! -name 'gait_search_3d_enum.*' -exec rm -rf {} + 2>/dev/null || true

# --- oracle of locally-guided RHP (thesis ch. 6) ---
.PHONY: ground-truth
ground-truth: setup ## stage: oracle ground truth, traditional RHP with 3 prediction steps on the train terrains
	$(RUN) $@ $(ARGS)

.PHONY: oracle-dataset
oracle-dataset: setup ## stage: oracle dataset, 85 inputs / 14 outputs per verified cycle (contact frame)
	$(RUN) $@ $(ARGS)

.PHONY: train-oracle
train-oracle: setup ## stage: torch MLP oracle per terrain family (safetensors + JSON, learning curves, RMSE)
	$(RUN) $@ $(ARGS)

.PHONY: augment
augment: setup ## stage: targeted DAgger iterations (train O_i, LG rollouts, recoveries; thesis Table 6)
	$(RUN) $@ $(ARGS)

.PHONY: lg-rollouts
lg-rollouts: setup ## stage: LG-RHP and LG-fallback episodes with the final augmented oracle (train + test terrains)
	$(RUN) $@ $(ARGS)

.PHONY: bench-feasibility
bench-feasibility: setup ## benchmark: REFERENCE bounds, polytope margin and friction pyramids vs episode success
	$(PY) -m benchmarks.feasibility artifacts/bench/feasibility.json

.PHONY: bench-plain
bench-plain: setup ## benchmark: the project's RHP vs the plain CasADi Opti peer, same terrains, one run (BENCH_ARGS=--cycles 3)
	$(PY) -m benchmarks.rhp_plain --out artifacts/bench/rhp_plain.json $(BENCH_ARGS)

.PHONY: validate
validate: setup ## stage: Talos walks the rolled-out plans in PyBullet (placo torque control), and the release planner online in closed loop: falls, tracking, pictures
	$(RUN) $@ $(ARGS)

.PHONY: bench-sim
bench-sim: setup ## benchmark: PyBullet + placo real-time factor at 1 kHz on 1 core, falls, CoM RMS (artifacts/bench/sim.json)
	$(PY) -m benchmarks.sim --out artifacts/bench/sim.json $(BENCH_ARGS)

.PHONY: cluster
cluster: ## run STAGE as JOBS SLURM array jobs + collect (LAUNCHER=local for this machine; rerun resumes): make cluster STAGE=rollouts JOBS=64 ARGS="..."
	.venv/bin/python -m pipeline.cluster submit $(STAGE) $(JOBS) launcher=$(or $(LAUNCHER),slurm) $(ARGS)

.PHONY: cluster-dry
cluster-dry: ## print the jobs `make cluster` would submit and the estimated core-hours per stage
	.venv/bin/python -m pipeline.cluster submit $(STAGE) $(JOBS) launcher=$(or $(LAUNCHER),slurm) dry_run=true $(ARGS)

.PHONY: chaos
chaos: ## reliability figures: 20 kill -9 + rerun, 100 random bad configs, every artifact file corrupted (CHAOS_ARGS=--kills 5)
	.venv/bin/python -m benchmarks.chaos --out artifacts/bench/chaos.json $(CHAOS_ARGS)

.PHONY: bench-gait-search
bench-gait-search: setup ## benchmark: local gait search vs enumeration only (2-D 30 tasks, 3-D), artifacts/bench/gait_search.json
	$(PY) -m benchmarks.gait artifacts/bench/gait_search.json --search-only $(BENCH_ARGS)

.PHONY: gait-heldout
gait-heldout: setup ## held-out gait-map accuracy, confusion, reliability, k-NN warm start (BENCH_ARGS="--objective J1 --n-test 50")
	$(PY) -m benchmarks.gait_heldout artifacts/bench/gait_heldout.json $(BENCH_ARGS)

.PHONY: bench-oracle
bench-oracle: setup ## benchmark: numpy oracle inference per call (BENCH_ARGS="--oracle artifacts/train-oracle/<v>/oracle_moderate.json")
	$(PY) -m benchmarks.oracle --out artifacts/bench/oracle.json $(BENCH_ARGS)

.PHONY: publish
publish: setup ## stage: planner release (oracle, gait maps + warm starts, polytopes, settings; manifest + model card)
	$(RUN) $@ $(ARGS)

.PHONY: evaluate
evaluate: setup ## stage: held-out gait tasks (Tables 7/8) and terrains (Tables 2/4/5) through the published planner
	$(RUN) $@ $(ARGS)

.PHONY: bench-planner
bench-planner: setup ## benchmark: planner import / load / plan_cycle / select_gait times vs the targets (BENCH_ARGS pass through)
	$(PY) -m benchmarks.planner --out artifacts/bench/planner.json $(BENCH_ARGS)

.PHONY: validate-gait
validate-gait: setup ## stage: ANYmal executes the release's map-selected gaits in PyBullet (placo torque control): falls, base tracking, GIF
	$(RUN) $@ $(ARGS)

# thesis Fig. 40-43 maps (issue 16): 2-D J1/J2, flat and 20 deg, experiment=paper formulation
# (4 phases, 10 knots), 12 x 7 grid (0.2 m/s x 0.2 s) by the local search (screening settings),
# 20 calibration + 50 test tasks per map drawn at random (gait_tasks.heldout_seed); each seed gait
# from 3 random guesses (a seed at a poor local minimum hid near-ties from the tie rule) and the
# map's classifier chosen by train CV among the MLP and two random forests (ours; session 12,
# docs/benchmarks.md: held-out 0.94 / 0.90 / 1.00 / 0.92, ~75 min of search on 2 cores)
GAIT_MAPS_ARGS = experiment=paper gait_search.method=local gait_search.local_max_iter=60 \
	gait_search.local_restarts=0 gait_search.local_beam=1 gait_search.local_polish_top=2 gait_search.local_retry_random=true \
	gait_search.local_seed_inits=3 gait_map.classifier=cv \
	gait_tasks.n_speeds=12 gait_tasks.n_durations=7 gait_tasks.n_test_random=50 \
	gait_tasks.n_calibration_random=20
.PHONY: gait-maps-paper
gait-maps-paper: setup ## stage gait-map at thesis scale (Fig. 40-43 maps, 616 tasks, ~75 min on 2 cores); ARGS pass through
	$(RUN) gait-map $(GAIT_MAPS_ARGS) $(ARGS)

# thesis-scale ANYmal J3 flat map (issue 16; thesis Fig. 46): the local search with two descents
# and no random restart ("two-descents": the enumeration's gait on 9/9 reference tasks, median
# 71 s a task on 1 core, artifacts/bench/gait_search_3d_presets.json) on a 7 x 4 grid over
# v 0.2-0.8 m/s, T 0.6-0.9 s, + 20 calibration + 50 test tasks drawn at random: 98 tasks,
# 2.5 core-hours (measured: 75 min on 2 cores, artifacts/bench/gait_map_3d_paper.json). On a cluster: make cluster STAGE=gait-search JOBS=32
# ARGS="$(GAIT_MAP_3D_ARGS) ...", then make gait-map-3d-paper
GAIT_MAP_3D_ARGS = experiment=paper 'gait_tasks.models=[anymal]' 'gait_tasks.objectives=[J3]' \
	'gait_tasks.slopes_deg=[0.0]' gait_tasks.speed_min=0.2 gait_tasks.speed_max=0.8 gait_tasks.duration_min=0.6 \
	gait_tasks.duration_max=0.9 gait_tasks.n_speeds=7 gait_tasks.n_durations=4 gait_tasks.n_test_random=50 \
	gait_tasks.n_calibration_random=20 '+gait_search.per_model.anymal.method=local' \
	'+gait_search.per_model.anymal.local_beam=2' '+gait_search.per_model.anymal.local_restarts=0'
.PHONY: gait-map-3d-paper
gait-map-3d-paper: setup ## stage gait-map for the thesis-scale ANYmal J3 map (98 tasks, 75 min on 2 cores); ARGS pass through
	$(RUN) gait-map $(GAIT_MAP_3D_ARGS) $(ARGS)
