"""Resumable parallel map of a stage's tasks over joblib (loky) workers.

Each task has a stable id derived from its parameters and its own seed spawned from the root
seed (``SeedSequence(root, spawn_key=(stage, task))``, never ``seed + i``), so results do not
depend on task order, worker count or resumption. A worker writes its rows as one parquet shard
per output table (temp file + rename, explicit schema), then a ``_done`` marker; it returns only
a small status. A task that raises is recorded in ``_failed`` and the others go on. A killed run
started again skips every task whose ``_done`` marker exists.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.artifacts.store import atomic_write_text

TASK_ID_FIELD = pa.field("task_id", pa.string())
FAILURE_SCHEMA = pa.schema([("task_id", pa.string()), ("exception", pa.string()),
                            ("message", pa.string()), ("traceback", pa.string())])

TaskFn = Callable[[dict, np.random.SeedSequence], dict]


class StageFailure(RuntimeError):
    """Too many tasks of a stage failed."""


def _digest_int(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big")


def task_id_of(params: dict, prefix: str = "") -> str:
    """Stable id from the task's parameters (canonical JSON)."""
    h = hashlib.sha256(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return f"{prefix}{h}" if not prefix else f"{prefix}-{h}"


def task_seed(root_seed: int, stage: str, task_id: str) -> np.random.SeedSequence:
    """The task's own seed: independent streams keyed by (stage, task id)."""
    return np.random.SeedSequence(entropy=root_seed, spawn_key=(_digest_int(stage), _digest_int(task_id)))


@dataclass(frozen=True)
class Task:
    task_id: str
    params: dict
    cost: float = 1.0  # relative run-time hint: the longest tasks are dispatched first (LPT), so
    #   the last worker does not finish alone on a long task; it never changes results or ids

    @classmethod
    def of(cls, params: dict, task_id: str | None = None, prefix: str = "") -> "Task":
        return cls(task_id or task_id_of(params, prefix), params)


@dataclass
class MapResult:
    n_tasks: int
    n_reused: int  # finished before this call (resumed)
    n_ran: int  # run in this call (successes)
    failures: list[dict] = field(default_factory=list)
    ran_ids: list[str] = field(default_factory=list)

    @property
    def n_failed(self) -> int:
        return len(self.failures)


def _with_task_id(schema: pa.Schema) -> pa.Schema:
    return schema if "task_id" in schema.names else pa.schema([TASK_ID_FIELD, *schema])


def _write_parquet_atomic(table: pa.Table, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def _run_one(fn: TaskFn, task: Task, seed: np.random.SeedSequence, shard_dir: str,
             schemas: dict[str, pa.Schema]) -> dict:
    """Worker body: run one task, write its shards, return a small status."""
    shard_dir = Path(shard_dir)
    t0 = time.perf_counter()
    try:
        result = fn(task.params, seed) or {}
        unknown = set(result) - set(schemas)
        if unknown:
            raise KeyError(f"task returned tables {sorted(unknown)} not declared in schemas {sorted(schemas)}")
        rows_out = {}
        for name, schema in schemas.items():
            full = _with_task_id(schema)
            rows = [dict(r, task_id=task.task_id) for r in result.get(name, [])]
            table = pa.Table.from_pylist(rows, schema=full)
            _write_parquet_atomic(table, shard_dir / name / f"{task.task_id}.parquet")
            rows_out[name] = table.num_rows
        status = {"task_id": task.task_id, "ok": True, "rows": rows_out,
                  "wall_s": time.perf_counter() - t0}
        atomic_write_text(shard_dir / "_done" / f"{task.task_id}.json", json.dumps(status))
        failed = shard_dir / "_failed" / f"{task.task_id}.json"
        if failed.exists():
            failed.unlink()
        return status
    except Exception as e:  # a failure is a recorded outcome, not a crash
        status = {"task_id": task.task_id, "ok": False, "exception": type(e).__name__,
                  "message": str(e), "traceback": traceback.format_exc(),
                  "wall_s": time.perf_counter() - t0}
        atomic_write_text(shard_dir / "_failed" / f"{task.task_id}.json", json.dumps(status))
        return status


def done_ids(shard_dir: Path) -> set[str]:
    d = Path(shard_dir) / "_done"
    return {p.stem for p in d.glob("*.json")} if d.is_dir() else set()


def map_shards(fn: TaskFn, tasks: Iterable[Task], shard_dir: Path, schemas: dict[str, pa.Schema], *,
               root_seed: int, stage: str, n_jobs: int = -1, max_failure_fraction: float = 0.0,
               desc: str | None = None, progress: bool = True) -> MapResult:
    """Run `fn(params, seed)` for every task not yet done; see the module docstring."""
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    tasks = list(tasks)
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"duplicate task ids in stage {stage!r}: {dup[:5]}")
    shard_dir = Path(shard_dir)
    shard_dir.mkdir(parents=True, exist_ok=True)
    finished = done_ids(shard_dir) & set(ids)
    todo = sorted((t for t in tasks if t.task_id not in finished), key=lambda t: -t.cost)  # stable
    result = MapResult(n_tasks=len(tasks), n_reused=len(finished), n_ran=0)
    bar = tqdm(total=len(tasks), initial=len(finished), desc=desc or stage, unit="task",
               disable=not progress, dynamic_ncols=True)
    try:
        if todo:
            jobs = (delayed(_run_one)(fn, t, task_seed(root_seed, stage, t.task_id), str(shard_dir), schemas)
                    for t in todo)
            runner = Parallel(n_jobs=n_jobs, backend="loky", return_as="generator_unordered", batch_size=1)
            for status in runner(jobs):
                if status["ok"]:
                    result.n_ran += 1
                    result.ran_ids.append(status["task_id"])
                else:
                    result.failures.append(status)
                bar.update(1)
                bar.set_postfix(done=result.n_reused + result.n_ran, failed=result.n_failed)
    finally:
        bar.close()
    if tasks and result.n_failed / len(tasks) > max_failure_fraction:
        lines = [f"  {f['task_id']}: {f['exception']}: {f['message'][:200]}" for f in result.failures[:10]]
        raise StageFailure(
            f"stage {stage!r}: {result.n_failed}/{len(tasks)} tasks failed (allowed fraction "
            f"{max_failure_fraction}); finished shards are kept, fix and re-run to resume.\n"
            + "\n".join(lines))
    return result


def collect_table(shard_dir: Path, name: str, schema: pa.Schema, task_ids: list[str]) -> pa.Table:
    """Concatenate the finished shards of table `name` in task order."""
    full = _with_task_id(schema)
    parts = []
    for tid in task_ids:
        f = Path(shard_dir) / name / f"{tid}.parquet"
        if f.is_file() and (Path(shard_dir) / "_done" / f"{tid}.json").is_file():
            parts.append(pq.read_table(f, schema=full))
    return pa.concat_tables(parts) if parts else full.empty_table()


def failures_table(result: MapResult) -> pa.Table:
    rows = [{k: f.get(k, "") for k in FAILURE_SCHEMA.names} for f in result.failures]
    return pa.Table.from_pylist(rows, schema=FAILURE_SCHEMA)
