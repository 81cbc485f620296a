"""The exhaustive reference of the gait search, split into chunks that run in parallel and resume.

The enumeration solves every pruned pattern class once through the parametric NLP
(local_search.PatternScorer) from a random guess that depends only on the task seed and the
class, so the classes can be solved in any order and in any process with the same result. The
3-D reference (6396 classes, 32-90 min per task on one core) is cut into chunks of
`chunk_size` classes, solved by joblib workers; the parent appends each finished chunk's
classes (key, solved pattern, verified flag, cost, gait pattern) to a JSON checkpoint, written
atomically, so a killed run resumes after the chunks already there. The merged classes then
feed PatternScorer.polish (the cheapest classes re-solved from more guesses) and
search.tie_broken, as the one-process enumeration does.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pipeline.formulations.gait import GaitSolveResult
from pipeline.gait.local_search import PatternScorer


def _solve_chunk(model_name: str, objective: str, v: float, T: float, slope: float, cfg, seed: int,
                 patterns: list) -> dict:
    from pipeline.gait.search import gait_model
    t0 = time.perf_counter()
    sc = PatternScorer(gait_model(model_name), objective, v, T, slope, cfg, seed)
    for P in patterns:
        sc.score(np.asarray(P, int))
    classes = []
    for k in sc.order:
        P, r, ok = sc.results[k]
        c = {"key": _bits(k), "verified": bool(ok)}
        if ok:  # what polish and tie_broken read; an unverified class needs only its key
            c.update(pattern=_bits(P), cost=float(r.cost), gait_pattern=_bits(r.gait_pattern))
        classes.append(c)
    return {"classes": classes, "wall_time": time.perf_counter() - t0}


def _bits(a) -> str:
    """A 0/1 contact matrix (or a class key) as digits, rows separated by '|' (compact JSON)."""
    a = np.asarray(a, int)
    return "|".join("".join(str(int(x)) for x in row) for row in np.atleast_2d(a))


def _unbits(v) -> np.ndarray:
    """Inverse of _bits; also reads the nested lists of earlier checkpoints."""
    if isinstance(v, str):
        return np.array([[int(ch) for ch in row] for row in v.split("|")], int)
    return np.asarray(v, int)


def _tagged(tag, fn, *args):
    return tag, fn(*args)


def _as_result(c: dict) -> GaitSolveResult:
    """A checkpointed verified class as the result object tie_broken and polish read."""
    return GaitSolveResult(status="checkpoint", success=True, cost=float(c["cost"]),
                           gait_pattern=_unbits(c["gait_pattern"]), phase_durations=None,
                           x=np.zeros(0), trajectory={}, wall_time=0.0, iterations=0)


def enumerate_checkpointed(model, objective: str, v: float, T: float, slope: float, cfg, seed: int,
                           patterns: list, checkpoint: str | Path, chunk_size: int = 100,
                           n_jobs: int = 1, log=print, extra: dict | None = None) -> tuple[PatternScorer, dict]:
    """Every class of `patterns` solved (chunks in parallel, resumed from `checkpoint`); returns
    a PatternScorer holding the classes (verified ones as result objects, for polish and
    tie_broken) and {'solve_time_s': summed chunk solve time, 'chunks', 'chunks_resumed',
    'extra'}. `extra`: name -> (function, args) run beside the chunks (e.g. the local search
    being compared), its JSON-able output checkpointed under that name like a chunk."""
    from joblib import Parallel, delayed

    from pipeline.artifacts.store import atomic_write_text

    if chunk_size < 1:
        raise ValueError(f"chunk_size: got {chunk_size}; allowed: >= 1")
    path = Path(checkpoint)
    chunks = [patterns[i:i + chunk_size] for i in range(0, len(patterns), chunk_size)]
    ident = {"model": model.name, "objective": objective, "v": v, "T": T, "slope": slope, "seed": seed,
             "n_patterns": len(patterns), "chunk_size": chunk_size}
    state = {"task": ident, "chunks": {}}
    if path.exists():
        state = json.loads(path.read_text())
        if state.get("task") != ident:
            raise ValueError(f"checkpoint {path}: written for {state.get('task')}, not {ident}; "
                             "delete it or give another path")
    state.setdefault("extra", {})
    todo = [i for i in range(len(chunks)) if str(i) not in state["chunks"]]
    extra_todo = {n: job for n, job in (extra or {}).items() if n not in state["extra"]}
    resumed = len(chunks) - len(todo)
    if todo:
        log(f"  enumeration: {len(todo)} of {len(chunks)} chunks to solve ({resumed} from {path.name}), "
            f"{n_jobs} worker(s)")
    jobs = [delayed(_tagged)(("extra", n), fn, *args) for n, (fn, args) in extra_todo.items()]
    jobs += [delayed(_tagged)(("chunk", str(i)), _solve_chunk, model.name, objective, v, T, slope, cfg, seed,
                              [np.asarray(P, int).tolist() for P in chunks[i]]) for i in todo]
    done = 0
    for (kind, name), out in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(jobs):
        state["chunks" if kind == "chunk" else "extra"][name] = out
        atomic_write_text(path, json.dumps(state))
        done += kind == "chunk"
        if kind == "chunk" and (done % 8 == 0 or done == len(todo)):
            log(f"  enumeration: {resumed + done}/{len(chunks)} chunks")
    sc = PatternScorer(model, objective, v, T, slope, cfg, seed)
    for i in range(len(chunks)):
        for c in state["chunks"][str(i)]["classes"]:
            k = tuple(int(x) for x in _unbits(c["key"]).ravel())
            if k in sc.results:
                continue
            ok = bool(c["verified"])
            r = _as_result(c) if ok else GaitSolveResult(
                status="checkpoint", success=False, cost=float("inf"), gait_pattern=None,
                phase_durations=None, x=np.zeros(0), trajectory={}, wall_time=0.0, iterations=0)
            P = _unbits(c["pattern"]) if ok else np.asarray(k, int).reshape(model.n_legs, -1)  # the class's canonical form
            sc.results[k] = (P, r, ok)
            sc.order.append(k)
    solve_time = float(sum(state["chunks"][str(i)]["wall_time"] for i in range(len(chunks))))
    return sc, {"solve_time_s": solve_time, "chunks": len(chunks), "chunks_resumed": resumed,
                "extra": state["extra"]}
