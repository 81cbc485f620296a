# Learning to plan multi-contact locomotion online: one target per pipeline stage.
# Hydra overrides pass through ARGS, e.g. `make terrains ARGS="experiment=smoke terrain.n_steps=8"`.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.setup-stamp
ARGS   ?=
PYTEST_ARGS ?=
# pytest-xdist workers; each test file stays on one worker (its module fixtures are built once)
TEST_JOBS ?= 2

RUN    := $(PY) -m pipeline run

.PHONY: help setup all test lint results results-medium release-demo verify show clean-artifacts
.DEFAULT_GOAL := help

help: ## list the targets (stage targets take ARGS="key=value ...")
	@awk 'BEGIN{FS=":.*## "} /^[a-zA-Z0-9_-]+:.*## /{printf "  %-18s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

setup: $(STAMP) ## create .venv and install the project with the pipeline and test extras (seconds when nothing changed)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[pipeline,test]'
	@touch $(STAMP)

all: setup ## run every stage in dependency order (default experiment=demo), then render docs/results.md
	$(PY) -m pipeline all $(ARGS)
	$(PY) -m pipeline.results --readme README.md $(ARGS)

test: setup ## run the test suite (small configs, real solvers)
	$(PY) -m pytest -n $(TEST_JOBS) --dist loadfile --durations=20 $(PYTEST_ARGS)

lint: setup ## ruff check (rules and line length in pyproject.toml)
	$(VENV)/bin/ruff check .

results: setup ## render docs/results.md from the store's reports and artifacts/bench/*.json (ARGS="paths.artifacts=...")
	$(PY) -m pipeline.results --readme README.md $(ARGS)

results-medium: setup ## copy the medium run's reports into docs/results/medium/ (committed; ARGS: its overrides, paths.artifacts=...)
	$(PY) -m pipeline.results --snapshot docs/results/medium experiment=medium $(ARGS)

RELEASE_SRC ?= artifacts/publish
release-demo: setup ## copy the store's LATEST publish release (RELEASE_SRC) into releases/demo/, hashes verified before and after
	rm -rf releases/.demo.tmp
	$(PY) -c "import shutil, sys; from pipeline.planner.release import resolve_release, verify_release; \
	src = resolve_release(sys.argv[1]); verify_release(src); shutil.copytree(src, sys.argv[2]); \
	verify_release(sys.argv[2]); print(src, '->', 'releases/demo')" $(RELEASE_SRC) releases/.demo.tmp
	rm -rf releases/demo && mv releases/.demo.tmp releases/demo

verify: setup ## re-hash every artifact; fails naming each corrupted or missing file
	$(PY) -m pipeline verify $(ARGS)

show: setup ## list published artifact versions per stage
	$(PY) -m pipeline show $(ARGS)

clean-artifacts: ## delete the local artifact store (artifacts/*, keeps its README and the tracked bench reports)
	find artifacts -mindepth 1 -maxdepth 1 ! -name README.md ! -name bench -exec rm -rf {} +
	cd artifacts/bench 2>/dev/null && for f in *; do git ls-files --error-unmatch "$$f" >/dev/null 2>&1 || rm -rf "$$f"; done || true

# --- stages (each runs `python -m pipeline run <stage>`; missing inputs are produced first) ---
.PHONY: terrains gait-tasks kinematics rollouts rhp-report gait-search gait-map ground-truth oracle-dataset \
	train-oracle augment lg-rollouts publish evaluate validate validate-gait
terrains: setup ## stage: sample terrains (patches.parquet, terrains.png)
	$(RUN) $@ $(ARGS)

gait-tasks: setup ## stage: gait-search task set, v x T x slope x objective (tasks.parquet)
	$(RUN) $@ $(ARGS)

kinematics: setup ## stage: Talos kinematic polytopes from sampled URDF configurations (eq. 15-16)
	$(RUN) $@ $(ARGS)

rollouts: setup ## stage: RHP episodes, baseline and multi-fidelity x prediction steps (cycles/episodes/trajectories)
	$(RUN) $@ $(ARGS)

ground-truth: setup ## stage: oracle ground truth, traditional RHP with 3 prediction steps on the train terrains
	$(RUN) $@ $(ARGS)

oracle-dataset: setup ## stage: oracle dataset, 85 inputs / 14 outputs per verified cycle (contact frame)
	$(RUN) $@ $(ARGS)

train-oracle: setup ## stage: torch MLP oracle per terrain family (safetensors + JSON, learning curves, RMSE)
	$(RUN) $@ $(ARGS)

augment: setup ## stage: targeted DAgger iterations (train O_i, LG rollouts, recoveries; thesis Table 6)
	$(RUN) $@ $(ARGS)

lg-rollouts: setup ## stage: LG-RHP and LG-fallback episodes with the final augmented oracle (train + test terrains)
	$(RUN) $@ $(ARGS)

rhp-report: setup ## stage: thesis Tables 2-6 (baseline, mf, LG-RHP, augmentation) with the thesis numbers beside, figures
	$(RUN) $@ $(ARGS)

gait-search: setup ## stage: MINLP gait search per gait task (Bonmin restarts or exhaustive IPOPT)
	$(RUN) $@ $(ARGS)

gait-map: setup ## stage: gait-map classifiers (numpy-loadable), per-gait warm starts, map figures
	$(RUN) $@ $(ARGS)

publish: setup ## stage: planner release (oracle, gait maps + warm starts, polytopes, settings; manifest + model card)
	$(RUN) $@ $(ARGS)

evaluate: setup ## stage: held-out gait tasks (Tables 7/8) and terrains (Tables 2/4/5) through the published planner
	$(RUN) $@ $(ARGS)

validate: setup ## stage: Talos walks the rolled-out plans in PyBullet (placo torque control), and the release planner online in closed loop
	$(RUN) $@ $(ARGS)

validate-gait: setup ## stage: ANYmal executes the release's map-selected gaits in PyBullet (placo torque control)
	$(RUN) $@ $(ARGS)

# --- thesis-scale presets (configs/experiment/*.yaml; ARGS pass through) ---
.PHONY: gait-maps-paper gait-map-3d-paper
gait-maps-paper: setup ## stage gait-map at thesis scale: Fig. 40-43 maps (experiment=gait_maps_paper, 616 tasks, ~75 min on 2 cores)
	$(RUN) gait-map experiment=gait_maps_paper $(ARGS)

gait-map-3d-paper: setup ## stage gait-map at thesis scale: ANYmal J3 Fig. 46 map (experiment=gait_map_3d_paper, 98 tasks, ~75 min on 2 cores)
	$(RUN) gait-map experiment=gait_map_3d_paper $(ARGS)

.PHONY: medium rhp-diagnosis learning-curve
medium: setup ## the learned planner at medium scale (experiment=medium: 300 + 300 train, 100 + 100 fixed test terrains, N_k 8, 5 DAgger iterations); resumes
	$(RUN) rhp-report experiment=medium $(ARGS)
	$(RUN) learning-curve experiment=medium $(ARGS)
	$(RUN) rhp-diagnosis experiment=medium $(ARGS)

learning-curve: setup ## stage: LG-RHP success on the test terrains vs the oracle's train terrains, perfect-oracle line
	$(RUN) $@ $(ARGS)

rhp-diagnosis: setup ## stage: failure anatomy (solver vs not found) and the perfect-oracle ceiling of LG-RHP
	$(RUN) $@ $(ARGS)

# --- benchmarks (JSON under artifacts/bench/; BENCH_ARGS pass through) ---
BENCH_ARGS ?=
BENCHES := bench-rhp bench-plain bench-solvers bench-feasibility bench-oracle bench-planner bench-sim bench-gait \
	bench-gait-search gait-heldout bench-release
.PHONY: bench $(BENCHES)
bench: $(BENCHES) ## run every benchmark (after make all: bench-sim and bench-planner read the store)

bench-rhp: setup ## benchmark: RHP solve time / iterations / success per method and horizon (BENCH_ARGS=--quick)
	$(PY) -m benchmarks.rhp --out artifacts/bench/rhp.json $(BENCH_ARGS)

bench-plain: setup ## benchmark: the project's RHP vs the plain CasADi Opti peer, same terrains, one run (BENCH_ARGS=--cycles 3)
	$(PY) -m benchmarks.rhp_plain --out artifacts/bench/rhp_plain.json $(BENCH_ARGS)

.PHONY: bench-solvers
bench-solvers: setup ## benchmark: IPOPT vs fatrop (stage-wise NLP) on the same RHP cycles, time split per iteration (artifacts/bench/solvers.json)
	$(PY) -m benchmarks.solvers --out artifacts/bench/solvers.json $(BENCH_ARGS)

bench-feasibility: setup ## benchmark: the optional CoM-height and L-rate bounds, polytope margin and friction pyramids vs episode success
	$(PY) -m benchmarks.feasibility artifacts/bench/feasibility.json

bench-oracle: setup ## benchmark: numpy oracle inference per call (BENCH_ARGS="--oracle artifacts/train-oracle/<v>/oracle_moderate.json")
	$(PY) -m benchmarks.oracle --out artifacts/bench/oracle.json $(BENCH_ARGS)

bench-planner: setup ## benchmark: planner import / load / plan_cycle / select_gait times vs the targets
	$(PY) -m benchmarks.planner --out artifacts/bench/planner.json $(BENCH_ARGS)

bench-release: setup ## benchmark: releases on fresh terrains through Planner.plan_episode, lg / lg-fallback / lg-gated / baseline (BENCH_ARGS="--release releases/demo --release <store>/publish")
	$(PY) -m benchmarks.release_fresh --out artifacts/bench/release_fresh.json $(or $(BENCH_ARGS),--release releases/demo --jobs 2)

bench-sim: setup ## benchmark: PyBullet + placo real-time factor at 1 kHz on 1 core, falls, CoM RMS (artifacts/bench/sim.json)
	$(PY) -m benchmarks.sim --out artifacts/bench/sim.json $(BENCH_ARGS)

.PHONY: bench-sim-falls
bench-sim-falls: setup ## per fall of a bench-sim JSON, each controller's cause beside the plan's own margins (BENCH_ARGS="--sim artifacts/bench/sim.json --plans <store>")
	$(PY) -m benchmarks.sim_falls --out artifacts/bench/sim_falls.json $(BENCH_ARGS)

bench-gait: setup ## benchmark: thesis Tables 7/8 (MINLP vs fixed-gait TO, random vs warm start)
	$(PY) -m benchmarks.gait artifacts/bench/gait.json $(BENCH_ARGS)

bench-gait-search: setup ## benchmark: local gait search vs enumeration only (2-D 30 tasks, 3-D), artifacts/bench/gait_search.json
	$(PY) -m benchmarks.gait artifacts/bench/gait_search.json --search-only $(BENCH_ARGS)

gait-heldout: setup ## benchmark: held-out gait-map accuracy, confusion, reliability, k-NN warm start (BENCH_ARGS="--objective J1 --n-test 50")
	$(PY) -m benchmarks.gait_heldout artifacts/bench/gait_heldout.json $(BENCH_ARGS)

.PHONY: chaos
chaos: setup ## reliability figures: 20 kill -9 + rerun, 100 random bad configs, every artifact file corrupted (CHAOS_ARGS=--kills 5)
	$(PY) -m benchmarks.chaos --out artifacts/bench/chaos.json $(CHAOS_ARGS)

# --- cluster (pipeline.cluster; launcher settings in configs/hydra/launcher/slurm.yaml) ---
.PHONY: cluster cluster-dry
cluster: setup ## run STAGE as JOBS SLURM array jobs + collect (LAUNCHER=local for this machine; rerun resumes): make cluster STAGE=rollouts JOBS=64 ARGS="..."
	$(PY) -m pipeline.cluster submit $(STAGE) $(JOBS) launcher=$(or $(LAUNCHER),slurm) $(ARGS)

cluster-dry: setup ## print the jobs `make cluster` would submit and the estimated core-hours per stage
	$(PY) -m pipeline.cluster submit $(STAGE) $(JOBS) launcher=$(or $(LAUNCHER),slurm) dry_run=true $(ARGS)
