"""The chunked, checkpointed enumeration (pipeline.gait.enumeration): the same classes and costs
as one PatternScorer solving them in order, and a rerun resumes without re-solving a chunk."""
import json

import numpy as np
import pytest

from pipeline.gait import enumeration
from pipeline.gait.enumeration import enumerate_checkpointed
from pipeline.gait.local_search import PatternScorer
from pipeline.gait.patterns import candidate_patterns
from pipeline.gait.search import GaitSearchConfig, gait_model, tie_broken

V, T, SEED = 1.2, 0.8, 3


def _setup():
    model = gait_model("half_cheetah")
    cfg = GaitSearchConfig(method="local", n_phases=3, knots_per_phase=3)
    pats = candidate_patterns(model.n_legs, cfg.n_phases, V, T, 0.0)[:5]
    return model, cfg, pats


def _costs(sc):
    return {k: (ok, round(float(r.cost), 9) if ok else None) for k, (_, r, ok) in sc.results.items()}


def test_chunks_give_the_one_process_enumeration_and_resume(tmp_path, monkeypatch):
    model, cfg, pats = _setup()
    ref = PatternScorer(model, "J1", V, T, 0.0, cfg, SEED)
    for P in pats:
        ref.score(P)
    assert any(ok for _, _, ok in ref.results.values())
    ck = tmp_path / "task.json"
    sc, info = enumerate_checkpointed(model, "J1", V, T, 0.0, cfg, SEED, pats, ck, chunk_size=2,
                                      log=lambda *a: None, extra={"x": (max, (1, 2))})
    assert info["chunks"] == 3 and info["chunks_resumed"] == 0 and info["extra"] == {"x": 2}
    assert _costs(sc) == _costs(ref)
    a, b = tie_broken(sc.verified(), model, 1e-3), tie_broken(ref.verified(), model, 1e-3)
    assert np.array_equal(a.gait_pattern, b.gait_pattern) and a.cost == pytest.approx(b.cost)

    # a run killed after two chunks: only the missing chunk is solved again
    state = json.loads(ck.read_text())
    del state["chunks"]["1"]
    ck.write_text(json.dumps(state))
    solved = []
    real = enumeration._solve_chunk

    def counting(*args):
        solved.append(len(args[-1]))
        return real(*args)

    monkeypatch.setattr(enumeration, "_solve_chunk", counting)
    sc2, info2 = enumerate_checkpointed(model, "J1", V, T, 0.0, cfg, SEED, pats, ck, chunk_size=2,
                                        log=lambda *a: None, extra={"x": (max, (1, 2))})
    assert solved == [2] and info2["chunks_resumed"] == 2
    assert _costs(sc2) == _costs(ref)
    # the polish of the merged classes runs on the checkpointed results
    assert sc2.polish(top=1, n_inits=1, max_iter=100) in (0, 1)


def test_checkpoint_of_another_task_is_refused(tmp_path):
    model, cfg, pats = _setup()
    ck = tmp_path / "task.json"
    ck.write_text(json.dumps({"task": {"model": "anymal"}, "chunks": {}}))
    with pytest.raises(ValueError, match="written for"):
        enumerate_checkpointed(model, "J1", V, T, 0.0, cfg, SEED, pats, ck, log=lambda *a: None)
    with pytest.raises(ValueError, match="chunk_size"):
        enumerate_checkpointed(model, "J1", V, T, 0.0, cfg, SEED, pats, tmp_path / "b.json", chunk_size=0)
