"""Plan Talos's steps on your own terrain from your own state with a shipped planner release."""
import json
import sys

from pipeline.planner import Planner

release, terrain, state = (sys.argv[1:] + ["releases/demo", "examples/terrain.json", "examples/state.json"][len(sys.argv[1:]):])[:3]
planner = Planner.load(release)  # every file's sha256 is checked first
for cycle in planner.plan_episode(terrain, state=json.load(open(state))):
    print(json.dumps(cycle.summary()))
