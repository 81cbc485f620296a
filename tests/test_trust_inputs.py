"""Planner inputs that used to escape PlannerInputError or be silently converted."""
import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.planner import inputs
from pipeline.planner.inputs import InputShapeError, PlannerInputError, check_state, parse_terrain

SAMPLE = Path(__file__).resolve().parent.parent / "pipeline" / "planner" / "sample_terrain.json"


def _terrain():
    return json.loads(SAMPLE.read_text())


@pytest.mark.parametrize("x", [["0.0"] * 9, [True] * 9, [0.0] * 8 + ["1"], [0.0] * 8 + [np.True_], [0.0] * 8 + [True],
                               np.array(["0"] * 9)])
def test_strings_and_booleans_in_state_x_are_refused(x):
    t = parse_terrain(_terrain())
    with pytest.raises(InputShapeError, match=r"state\.x"):
        check_state({"x": x, "feet": {}, "foot_patch": {}}, t)


def test_huge_numbers_are_planner_input_errors():
    with pytest.raises(PlannerInputError, match="beyond the float range"):
        inputs._finite_number(10 ** 400, "select_gait(v)")
    from pipeline.planner.gait import _number
    with pytest.raises(PlannerInputError, match=r"select_gait\(v=.*beyond the float range"):
        _number(10 ** 400, "v")
    with pytest.raises(PlannerInputError):
        inputs._array([10 ** 400] * 9, (9,), "state.x")


def test_deeply_nested_terrain_json_is_refused(tmp_path):
    f = tmp_path / "deep.json"
    f.write_text('{"patches": ' + "[" * 200000 + "]" * 200000 + "}")
    with pytest.raises(InputShapeError, match="nests deeper"):
        parse_terrain(f)
    deep = []
    for _ in range(5000):
        deep = [deep]
    d = _terrain()
    d["patches"][3] = deep
    with pytest.raises(InputShapeError, match=r"patches\[3\]"):
        parse_terrain(d)


def test_patch_count_is_bounded_before_any_patch_is_checked():
    d = _terrain()
    d["patches"] = d["patches"][:3] * (inputs.MAX_PATCHES // 3 + 1)
    with pytest.raises(InputShapeError, match=f"at most {inputs.MAX_PATCHES}"):
        parse_terrain(d)


def test_the_terrain_check_runs_once_per_terrain(monkeypatch):
    calls = []
    real = inputs.check_patch_vertices
    monkeypatch.setattr(inputs, "check_patch_vertices", lambda *a, **k: calls.append(1) or real(*a, **k))
    d = _terrain()
    d["terrain_id"] = "once-per-terrain"
    a = parse_terrain(d)
    n = len(calls)
    assert n == len(d["patches"])
    assert parse_terrain(json.loads(json.dumps(d))) is a and len(calls) == n  # same content: no re-check
    d["terrain_id"] = "another"  # another terrain: checked
    parse_terrain(d)
    assert len(calls) == 2 * n
    d["patches"][2][0][0] = str(d["patches"][2][0][0])  # strings never hit the cache
    with pytest.raises(InputShapeError):
        parse_terrain(d)
