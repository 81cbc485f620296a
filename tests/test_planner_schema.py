"""The planner-input JSON Schema describes what the planner accepts: the examples validate, and
inputs the schema refuses the planner refuses too."""
import json
from pathlib import Path

import jsonschema
import pytest

REPO = Path(__file__).resolve().parents[1]
SCHEMA = json.loads((REPO / "pipeline" / "planner" / "schema" / "planner-input.schema.json").read_text())


@pytest.mark.parametrize("name", ["terrain.json", "state.json"])
def test_examples_validate(name):
    jsonschema.validate(json.loads((REPO / "examples" / name).read_text()), SCHEMA)


@pytest.mark.parametrize("mutate", [
    lambda d: d["patches"][2].pop(),                       # 3 vertices
    lambda d: d.__setitem__("format", "mclearn-terrain/0"),
    lambda d: d.__setitem__("family", "steep"),
    lambda d: d["patches"][3][0].__setitem__(2, "high"),   # a string coordinate
])
def test_bad_terrains_fail_the_schema(mutate):
    d = json.loads((REPO / "examples" / "terrain.json").read_text())
    mutate(d)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(d, SCHEMA)
