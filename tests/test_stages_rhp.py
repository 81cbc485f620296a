"""The humanoid stages end to end on the smoke config: kinematics -> rollouts -> rhp-report."""
import numpy as np
import pandas as pd

from pipeline import stage as st
from pipeline.kinematics.polytopes import POLYTOPE_NAMES, KinematicPolytopes


def test_rollouts_and_report(make_cfg):
    cfg = make_cfg("parallel.n_jobs=2")
    report = st.run_by_name("rhp-report", cfg)  # produces kinematics, terrains, rollouts first
    store = st.store_of(cfg)
    ro = store.load("rollouts", report.manifest["inputs"]["rollouts"], verify=True)
    kin = store.load("kinematics", ro.manifest["inputs"]["kinematics"], verify=True)

    # polytopes from the URDF contain their samples and are bounded, non-empty
    poly = KinematicPolytopes.from_rows(kin.read_table("polytopes").to_dict("records"))
    samples = kin.read_table("samples")
    for n in POLYTOPE_NAMES:
        pts = samples[samples.polytope == n][["x", "y", "z"]].to_numpy()
        assert len(pts) > 100 and getattr(poly, n).contains(pts, tol=1e-7).all()
    assert 85 < kin.read_json("robot.json")["mass"] < 95

    cycles, episodes = ro.read_table("cycles"), ro.read_table("episodes")
    assert set(episodes.method) == {"baseline", "mf2"}
    # every cycle counted as a success passed the independent verification
    assert (cycles.success <= cycles.verified).all()
    base = episodes[episodes.method == "baseline"]
    assert base.success.all(), base[["terrain_id", "failure_reason"]]
    assert (cycles[cycles.method == "baseline"].cycle.max()) == 2  # smoke: 3 cycles
    # the report's numbers are the rollouts' numbers
    succ = pd.read_csv(report.file("success.csv"))
    row = succ[(succ.method == "baseline") & (succ.prediction_steps == 1)].iloc[0]
    assert row.ep_success_offline == 100.0 and row.episodes == len(base)
    assert np.isclose(row.cy_success_offline, 100 * cycles[cycles.method == "baseline"].success.mean())
    md = report.file("report.md").read_text()
    assert "| baseline | 1 |" in md and "Table 3" in md
