"""gait-tasks -> gait-search -> gait-map on the smoke config (exhaustive 2-D search)."""
import json


from pipeline import stage as st
from pipeline.gait.export import load_gait_map


def test_gait_search_and_map(make_cfg):
    cfg = make_cfg("parallel.n_jobs=2")
    gmap = st.run_by_name("gait-map", cfg)
    store = st.store_of(cfg)
    search = store.load("gait-search", gmap.manifest["inputs"]["gait-search"], verify=True)
    best = search.read_table("best")
    tasks = store.load("gait-tasks", gmap.manifest["inputs"]["gait-tasks"]).read_table("tasks")
    assert set(best.task_id) == set(tasks.task_id)
    found = best[best.found]
    assert len(found) >= len(tasks) - 1  # smoke grid: nearly every task has a verified gait
    rs = search.read_table("restarts")
    assert rs[rs.task_id.isin([t + "-x" for t in found.task_id])].verified.all()  # answers are verified
    groups = json.loads(gmap.file("groups.json").read_text())
    (name, g), = groups.items()
    assert g["n_found"] == len(found)
    clf = load_gait_map(gmap.path / name)  # numpy-only published classifier
    pred = clf.predict(found[["v", "T"]].to_numpy())
    assert len(pred) == len(found) and set(pred) <= set(found.gait_key)
    assert (gmap.path / f"gait_map_{name}.png").is_file()
