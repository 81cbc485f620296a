"""The planner runs with the core dependencies alone (numpy, scipy, casadi, safetensors):

1. with every pipeline-extra package blocked from import, examples/plan.py plans the example
   terrain with the shipped release, and the distributions it imported are exactly the core
   dependencies of pyproject.toml;
2. `pip install .` (core only) into a fresh venv, then the same example from outside the repo."""

import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RELEASE = REPO / "releases" / "demo"
TERRAIN, STATE, PLAN = (REPO / "examples" / n for n in ("terrain.json", "state.json", "plan.py"))
# import names of the `pipeline` extra (pyproject.toml): none may be needed to plan
BLOCKED = ("torch", "pandas", "pyarrow", "sklearn", "hydra", "hydra_plugins", "omegaconf", "joblib",
           "threadpoolctl", "yaml", "pybullet", "pybullet_data", "tqdm", "matplotlib", "pinocchio",
           "example_robot_data", "placo", "daqp", "imageio", "submitit")


def _core_dependencies() -> set[str]:
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    return {d.split("==")[0].split(">")[0].split("<")[0].strip().lower() for d in deps}


def _cycles(stdout: str) -> list[dict]:
    return [json.loads(line) for line in stdout.splitlines() if line.startswith("{")]


def _check_plan(cycles: list[dict]) -> None:
    # 10 stepping patches; the oracle previews 4 patches from the landing one: 7 cycles
    assert len(cycles) == 7, cycles
    assert all(c["success"] and c["verified"] for c in cycles), cycles
    assert [c["step"] for c in cycles] == list(range(7))


BLOCKER = """
import importlib.abc, json, runpy, sys
BLOCKED = set({blocked!r})
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError("blocked in this test: " + name)
before = set(sys.modules)
sys.meta_path.insert(0, Block())
sys.argv = ["plan.py", {release!r}, {terrain!r}, {state!r}]
runpy.run_path({plan!r}, run_name="__main__")
new = {{m.split(".")[0] for m in set(sys.modules) - before}} - set(sys.stdlib_module_names)
print("IMPORTED " + json.dumps(sorted(new)))
"""


def test_planner_plans_the_example_with_the_pipeline_extra_blocked():
    code = BLOCKER.format(blocked=BLOCKED, release=str(RELEASE), terrain=str(TERRAIN), state=str(STATE),
                          plan=str(PLAN))
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    _check_plan(_cycles(r.stdout))
    imported = json.loads(r.stdout.split("IMPORTED ", 1)[1])
    from importlib.metadata import packages_distributions

    dists = packages_distributions()
    used = {d.lower() for m in imported if m != "pipeline" for d in dists.get(m, [])}
    # what planning imported is the core dependency set, no more, no less
    assert used == _core_dependencies(), (imported, used)


def test_fresh_venv_with_the_core_alone_plans_the_example(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy2(REPO / "pyproject.toml", src)
    for pkg in ("pipeline", "stages"):  # a copy: pip's in-tree build leaves build/ behind
        shutil.copytree(REPO / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", str(src)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    r = subprocess.run([str(py), "-m", "pip", "list", "--format=json", "--disable-pip-version-check"],
                       capture_output=True, text=True, check=True, timeout=120)
    installed = {p["name"].lower() for p in json.loads(r.stdout)} - {"pip", "setuptools", "wheel", "mclearn"}
    assert installed == _core_dependencies()
    # run from outside the repository: the installed package, not the working tree
    r = subprocess.run([str(py), str(PLAN), str(RELEASE), str(TERRAIN), str(STATE)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    _check_plan(_cycles(r.stdout))
    where = subprocess.run([str(py), "-c", "import pipeline; print(pipeline.__file__)"], cwd=tmp_path,
                           capture_output=True, text=True, check=True).stdout
    assert str(venv) in where
