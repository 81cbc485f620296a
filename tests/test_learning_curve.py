"""The oracle's learning curve (pipeline.oracle.learning_curve, stage learning-curve): nested
subsets with a fixed hold-out, the trend line, and the stage on a tiny store through the real
solvers, resumed after its episodes failed without refitting or losing the fitted oracles."""
import numpy as np
import pandas as pd
import pytest

from pipeline import stage as st
from pipeline.config import ConfigError
from pipeline.oracle.learning_curve import extrapolate, nested_subsets
from pipeline.oracle.network import OracleNetwork


def test_subsets_are_nested_and_never_hold_the_rmse_holdout():
    ids = [f"moderate-{i:05d}" for i in range(50)]
    hold, subsets = nested_subsets(ids, [5, 10, -1], 0.2, 0, "moderate")
    assert len(hold) == 10 and list(subsets) == ["n5", "n10", "all"]
    for lab, s in subsets.items():
        assert len(s) == len(set(s)) == {"n5": 5, "n10": 10, "all": 40}[lab] and not set(s) & set(hold)
    assert subsets["n10"][:5] == subsets["n5"] and subsets["all"][:10] == subsets["n10"]
    assert nested_subsets(list(reversed(ids)), [5], 0.2, 0, "moderate")[1]["n5"] == subsets["n5"]  # order-free
    assert nested_subsets(ids, [5], 0.2, 1, "moderate")[1]["n5"] != subsets["n5"]  # the seed draws them
    with pytest.raises(ConfigError, match=r"learning_curve.train_terrains: \[41\].*2\.\.40 or -1"):
        nested_subsets(ids, [5, 41], 0.2, 0, "moderate")


def test_trend_is_a_line_in_log_terrains_capped_at_the_ceiling():
    pts = pd.DataFrame({"train_terrains": [10, 100, 1000], "success": [20.0, 40.0, 60.0]})
    assert extrapolate(pts, 10000, None) == pytest.approx(80.0)
    assert extrapolate(pts, 10000, 70.0) == pytest.approx(70.0)
    assert extrapolate(pts.iloc[:2], 10000, None) is None  # two sizes are no trend


def test_stage_fits_each_size_scores_the_same_test_terrains_and_resumes(make_cfg, monkeypatch):
    import stages.learning_curve as lc

    cfg = make_cfg("terrain.counts.moderate=5", "terrain.counts.large=0", "+terrain.test_counts={moderate: 1}",
                   "terrain.test_fraction=0", "ground_truth.families=[moderate]",
                   "ground_truth.max_terrains_per_family=5", "rhp.max_cycles=2",
                   "learning_curve.train_terrains=[2,-1]", "learning_curve.families=[moderate]")

    def broken(task, seed=None):
        raise RuntimeError("constructed episode failure")

    monkeypatch.setattr(lc, "_with_variant", broken)
    with pytest.raises(Exception, match="constructed episode failure"):
        st.run_by_name("learning-curve", cfg)
    monkeypatch.undo()
    art = st.run_by_name("learning-curve", cfg)  # the fits are reused, their oracles still there
    stats = art.manifest["tasks"]
    assert stats["fit-n2"]["ran"] == 0 and stats["fit-n2"]["reused"] == 1 and stats["fit-all"]["ran"] == 0

    curve = pd.read_csv(art.file("curve.csv"))
    assert curve.train_terrains.tolist() == [2, 4] and curve.rows.is_monotonic_increasing
    assert (curve.holdout_terrains == 1).all() and np.isfinite(curve.filter(like="rmse_")).all().all()
    ep = art.read_table("episodes")
    assert ep.groupby("variant").terrain_id.apply(set).map(len).to_dict() == {"n2": 1, "all": 1, "expert": 1}
    assert set(ep.split) == {"test"}
    for lab, n in (("n2", 2), ("all", 4)):  # each oracle fitted on its own n terrains, none of the hold-out
        net = OracleNetwork.load(art.path / "oracles" / lab / "oracle_moderate.safetensors")
        assert len(net.meta["train_terrains"]) == n
    assert "| perfect oracle (expert" in art.file("report.md").read_text()
    assert art.file("learning_curve.png").stat().st_size > 1000
