"""The README's own-terrain example: examples/terrain.json and examples/state.json pass the
planner's input checks, the shipped release (releases/demo) plans them, each cycle starts where
the state or the previous cycle left the robot and lands on its patch; the README shows the
example's code as it is; the thesis-scale presets compose."""

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.planner import Planner, verify_release

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "examples"
RELEASE = REPO / "releases" / "demo"


@pytest.fixture(scope="module")
def planner():
    return Planner.load(RELEASE)


def test_shipped_release_is_intact_and_small():
    man = verify_release(RELEASE)  # every file's sha256, no foreign file
    assert man["oracle_families"] and (RELEASE / "gait" / "index.json").is_file()
    size = sum(f.stat().st_size for f in RELEASE.rglob("*") if f.is_file())
    assert size < 8 * 2**20, f"releases/demo is {size / 2**20:.1f} MiB"


def test_load_without_a_path_is_the_shipped_release(planner):
    p = Planner.load()
    assert p.folder == planner.folder and p.manifest == planner.manifest


def test_example_inputs_pass_the_planner_checks(planner):
    from pipeline.planner.inputs import check_state

    terrain = planner.check_terrain(EXAMPLES / "terrain.json")
    assert terrain.terrain_id == "example-own-terrain" and terrain.n_steps == 10
    state = check_state(json.loads((EXAMPLES / "state.json").read_text()), terrain, planner.reach)
    assert state.step == 0 and state.x[3] == pytest.approx(0.05)
    tilts = [np.degrees(p.tilt_angle) for p in terrain.patches]
    assert max(tilts) == pytest.approx(10.0, abs=1e-3) and min(tilts) == 0.0  # vertices to 1e-6 m


def test_example_plans_from_its_state_on_its_patches(planner):
    terrain = planner.check_terrain(EXAMPLES / "terrain.json")
    state = json.loads((EXAMPLES / "state.json").read_text())
    cycles = list(planner.plan_episode(terrain, state=state))
    assert len(cycles) == 7 and all(c.success and c.verified for c in cycles)
    x = np.asarray(state["x"], float)
    for c in cycles:
        # each cycle starts from the state it was given: the example's, then the last cycle's end
        assert np.allclose(c.com[0], x[:3], atol=1e-6) and np.allclose(c.com_vel[0], x[3:6], atol=1e-6)
        landing = terrain.patches[2 + c.step]
        assert landing.contains(c.footstep, tol=1e-4), (c.step, c.footstep)
        x = c.next_state.x if c.next_state is not None else x


def test_readme_shows_the_example_as_it_is():
    readme = (REPO / "README.md").read_text()
    code = (EXAMPLES / "plan.py").read_text()
    body = [ln for ln in code.splitlines() if ln.strip() and not ln.startswith('"""')]
    assert all(ln in readme for ln in body), [ln for ln in body if ln not in readme]


@pytest.mark.parametrize("preset,key,value", [
    ("gait_maps_paper", "gait_map.classifier", "cv"),
    ("gait_map_3d_paper", "gait_search.per_model.anymal.local_beam", 2)])
def test_thesis_scale_presets_compose_on_paper(preset, key, value):
    from omegaconf import OmegaConf

    from pipeline.config import compose

    cfg = compose([f"experiment={preset}"])
    assert OmegaConf.select(cfg, key) == value
    assert cfg.terrain.counts.moderate == 3852  # on top of experiment=paper
