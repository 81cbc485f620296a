"""Resumable parallel map of a stage's tasks over joblib (loky) workers.

Each task has a stable id derived from its parameters and its own seed spawned from the root
seed (``SeedSequence(root, spawn_key=(stage, task))``, never ``seed + i``), so results do not
depend on task order, worker count or resumption. A worker writes its rows as one parquet shard
per output table (temp file + rename, explicit schema), then a ``_done`` marker; it returns only
a small status. A task that raises is recorded in ``_failed`` and the others go on. A killed run
started again skips every task whose ``_done`` marker exists.

Scheduling: each of the n workers runs a loop that claims tasks one at a time (an exclusive
create of a claim file), so the load stays balanced. Tasks may carry an `affinity` key (tasks
that share per-process caches, e.g. one horizon shape's built NLP): a worker keeps to one key
while that key has unclaimed tasks, then prefers keys it has run before, then a key no other
worker is on (largest remaining cost first), and only then joins another worker's key. So each
key is set up by as few workers as possible instead of by every worker.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import threading
import time
import uuid
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.artifacts.store import atomic_write_text, fsync_file, sha256_file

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
    affinity: str = ""  # tasks with the same key share a per-process cache (see the module
    #   docstring); a scheduling hint only, like `cost`

    @classmethod
    def of(cls, params: dict, task_id: str | None = None, prefix: str = "", **hints) -> "Task":
        return cls(task_id or task_id_of(params, prefix), params, **hints)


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


def _write_parquet_atomic(table: pa.Table, path: Path) -> dict:
    """Temp file, fsync, rename: the bytes are on disk before the `_done` marker vouches for
    them (a crash after the marker can then never leave a marked, truncated shard). Returns the
    shard's size and sha256 for the marker."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    fsync_file(tmp)
    os.replace(tmp, path)
    return {"size": path.stat().st_size, "sha256": sha256_file(path)}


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
        rows_out, shards = {}, {}
        for name, schema in schemas.items():
            full = _with_task_id(schema)
            rows = [dict(r, task_id=task.task_id) for r in result.get(name, [])]
            table = pa.Table.from_pylist(rows, schema=full)
            shards[name] = _write_parquet_atomic(table, shard_dir / name / f"{task.task_id}.parquet")
            rows_out[name] = table.num_rows
        status = {"task_id": task.task_id, "ok": True, "rows": rows_out, "shards": shards,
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


def shard_problem(shard_dir: Path, task_id: str, schemas: dict[str, pa.Schema]) -> str | None:
    """Why the finished task's shards cannot be reused (None: intact). The `_done` marker holds
    each shard's size and sha256; markers written before it had them get a parquet read."""
    shard_dir = Path(shard_dir)
    try:
        marker = json.loads((shard_dir / "_done" / f"{task_id}.json").read_text())
    except (OSError, ValueError) as e:
        return f"unreadable _done marker ({type(e).__name__})"
    for name, schema in schemas.items():
        f = shard_dir / name / f"{task_id}.parquet"
        if not f.is_file():
            return f"{name} shard missing"
        meta = (marker.get("shards") or {}).get(name)
        if meta is not None:
            if f.stat().st_size != meta["size"]:
                return f"{name} shard size {f.stat().st_size} != {meta['size']}"
            if sha256_file(f) != meta["sha256"]:
                return f"{name} shard sha256 mismatch"
        else:
            try:
                pq.read_table(f, schema=_with_task_id(schema))
            except Exception as e:  # noqa: BLE001 - any read failure means damaged
                return f"{name} shard unreadable ({type(e).__name__})"
    return None


def _discard(shard_dir: Path, task_id: str, schemas: dict[str, pa.Schema]) -> None:
    (Path(shard_dir) / "_done" / f"{task_id}.json").unlink(missing_ok=True)
    for name in schemas:
        (Path(shard_dir) / name / f"{task_id}.parquet").unlink(missing_ok=True)


# --- affinity scheduling -------------------------------------------------------------------------
_HELD_AFFINITY: set[str] = set()  # affinity keys this process has run tasks of (its caches are warm)


def choose_affinity(remaining: dict[str, float], held: set[str], active_elsewhere: set[str],
                    current: str | None) -> str | None:
    """The key a free worker takes its next task from. `remaining`: unclaimed cost per key that
    still has unclaimed tasks, in task (LPT) order. Keep the current key; else a key this process
    has run (warm caches), the costliest first; else the costliest key no other worker is on (LPT
    over keys); else join the costliest (idling is worse than one more cache set-up)."""
    if current in remaining:
        return current
    for pool in ([k for k in remaining if k in held], [k for k in remaining if k not in active_elsewhere],
                 list(remaining)):
        if pool:
            return max(pool, key=lambda k: remaining[k])  # ties: the first in task order
    return None


def partition_tasks(tasks: list[Task], i: int, n: int) -> list[Task]:
    """Tasks of partition `i` of `n` (cluster array jobs), by affinity key: with fewer keys than
    partitions each key gets partitions in proportion to its cost (largest remainders, at least
    one) and its tasks are dealt over them; otherwise whole keys go to the least loaded partition
    (costliest first). So a job builds the per-key caches (one variant's NLPs) of few keys.
    Deterministic: every job and the collect run agree without talking to each other."""
    groups: dict[str, list[Task]] = {}
    for t in tasks:
        groups.setdefault(t.affinity, []).append(t)
    cost = {k: sum(t.cost for t in g) for k, g in groups.items()}
    keys = sorted(groups, key=lambda k: (-cost[k], list(groups).index(k)))
    owner: dict[str, int] = {}
    if n >= len(keys):
        total = sum(cost.values()) or 1.0
        share = {k: max(1, int(n * cost[k] / total)) for k in keys}
        while sum(share.values()) > n:  # a key never gets fewer than one partition
            k = max((k for k in keys if share[k] > 1), key=lambda k: share[k] - n * cost[k] / total)
            share[k] -= 1
        rest = sorted(keys, key=lambda k: -(n * cost[k] / total - share[k]))
        for j in range(n - sum(share.values())):
            share[rest[j % len(rest)]] += 1
        first, mine = 0, []
        for k in keys:
            parts = list(range(first, first + share[k]))
            first += share[k]
            mine += [t for j, t in enumerate(groups[k]) if parts[j % len(parts)] == i]
        mine_ids = {t.task_id for t in mine}
        return [t for t in tasks if t.task_id in mine_ids]
    load = [0.0] * n
    for k in keys:
        p = min(range(n), key=lambda j: (load[j], j))
        owner[k] = p
        load[p] += cost[k]
    return [t for t in tasks if owner[t.affinity] == i]


def _claim(claim_dir: Path, task_id: str) -> bool:
    try:
        os.close(os.open(claim_dir / f"{task_id}.claim", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        return True
    except FileExistsError:
        return False
    except FileNotFoundError:  # the call's claim folder is gone: the stage was stopped
        return False


def _active_elsewhere(claim_dir: Path, worker: int) -> set[str]:
    keys = set()
    for f in claim_dir.glob("_worker-*.json"):
        if f.name != f"_worker-{worker}.json":
            try:
                keys.add(json.loads(f.read_text())["affinity"])
            except (OSError, ValueError, KeyError):  # being replaced right now
                pass
    return keys


_WATCHDOG: list = []


def _exit_with_parent(parent_pid: int | None) -> None:
    """In a pool worker: a daemon thread ends the process once the stage's main process is gone
    (kill -9 included), so idle pool workers do not outlive it (loky keeps them 300 s)."""
    if parent_pid is None or _WATCHDOG or os.getpid() == parent_pid:
        return

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(0)

    th = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    th.start()
    _WATCHDOG.append(th)


def _worker_loop(fn: TaskFn, tasks: list[Task], shard_dir: str, schemas: dict[str, pa.Schema],
                 root_seed: int, stage: str, claim_dir: str, worker: int, n_workers: int,
                 parent_pid: int | None = None, on_status: Callable[[dict], None] | None = None) -> list[dict]:
    """One worker: claim and run tasks until none is left (see `choose_affinity`). Stops when
    its parent (`parent_pid`) is gone or the call's claim folder was removed, so a killed stage
    leaves no orphan claiming work that a resumed run would redo."""
    claim_dir = Path(claim_dir)
    _exit_with_parent(parent_pid)
    groups: dict[str, list[Task]] = {}
    for t in tasks:
        groups.setdefault(t.affinity, []).append(t)
    keys = sorted(groups, key=lambda k: -sum(t.cost for t in groups[k]))  # stable: task order on ties
    # tasks of a key are tried in order, so those before next_[k] are known to be claimed
    next_ = {k: 0 for k in keys}
    left = {k: sum(t.cost for t in groups[k]) for k in keys}  # cost of the tasks from next_[k] on
    statuses, current = [], None
    while (parent_pid is None or os.getppid() == parent_pid) and claim_dir.is_dir():
        remaining = {k: left[k] for k in keys if next_[k] < len(groups[k])}
        first = keys[worker % len(keys)]
        if current is None and first in remaining and first not in _HELD_AFFINITY:
            key = first  # first pick: the workers spread over the costliest keys
        else:
            others = _active_elsewhere(claim_dir, worker) if n_workers > 1 else set()
            key = choose_affinity(remaining, _HELD_AFFINITY, others, current)
        if key is None:
            break
        if key != current and n_workers > 1 and claim_dir.is_dir():  # (never re-create the folder)
            atomic_write_text(claim_dir / f"_worker-{worker}.json", json.dumps({"affinity": key}))
        current = key
        task = None
        while next_[key] < len(groups[key]) and task is None:
            t = groups[key][next_[key]]
            next_[key] += 1
            left[key] -= t.cost
            if _claim(claim_dir, t.task_id):
                task = t
        if task is None:  # another worker claimed the rest of this key meanwhile
            continue
        status = _run_one(fn, task, task_seed(root_seed, stage, task.task_id), shard_dir, schemas)
        _HELD_AFFINITY.add(key)
        # progress marker for the parent (which cannot see this process's return value yet)
        try:
            os.close(os.open(claim_dir / f"{task.task_id}.{'ok' if status['ok'] else 'fail'}",
                             os.O_CREAT | os.O_WRONLY))
        except FileNotFoundError:  # stopped meanwhile; the task's own shards are written
            pass
        statuses.append(status)
        if on_status is not None:
            on_status(status)
    return statuses


def map_shards(fn: TaskFn, tasks: Iterable[Task], shard_dir: Path, schemas: dict[str, pa.Schema], *,
               root_seed: int, stage: str, n_jobs: int = -1, max_failure_fraction: float = 0.0,
               desc: str | None = None, progress: bool = True) -> MapResult:
    """Run `fn(params, seed)` for every task not yet done; see the module docstring."""
    import shutil

    from joblib import Parallel, delayed, effective_n_jobs
    from pipeline.progress import progress_bar

    tasks = list(tasks)
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"duplicate task ids in stage {stage!r}: {dup[:5]}")
    shard_dir = Path(shard_dir)
    shard_dir.mkdir(parents=True, exist_ok=True)
    finished = done_ids(shard_dir) & set(ids)
    damaged = {tid: why for tid in sorted(finished) if (why := shard_problem(shard_dir, tid, schemas))}
    if damaged:  # re-run them: a finished shard is reused only when its bytes are the ones written
        for tid in damaged:
            _discard(shard_dir, tid, schemas)
        finished -= set(damaged)
        shown = ", ".join(f"{t} ({w})" for t, w in list(damaged.items())[:10])
        print(f"[pipeline] {stage}: {len(damaged)} damaged finished task(s) will be re-run: {shown}"
              + (" ..." if len(damaged) > 10 else ""), file=sys.stderr, flush=True)
    todo = sorted((t for t in tasks if t.task_id not in finished), key=lambda t: -t.cost)  # stable
    result = MapResult(n_tasks=len(tasks), n_reused=len(finished), n_ran=0)
    bar = progress_bar(total=len(tasks), initial=len(finished), desc=desc or stage, unit="task",
               disable=not progress, dynamic_ncols=True)
    # claims of this call only: a killed call's folder is stale and ignored, and partitions of
    # one stage running at once on a shared file system never share a task
    claim_dir = shard_dir / "_claims" / f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    statuses: list[dict] = []

    def show(n_ended: int, n_failed: int) -> None:
        if len(finished) + n_ended == bar.n:  # nothing new: no line in non-tty logs
            return
        bar.set_postfix(done=len(finished) + n_ended - n_failed, failed=n_failed, refresh=False)
        bar.update(len(finished) + n_ended - bar.n)

    try:
        if todo:
            claim_dir.mkdir(parents=True)
            n = max(1, min(effective_n_jobs(n_jobs), len(todo)))
            args = (fn, todo, str(shard_dir), schemas, root_seed, stage, str(claim_dir))
            if n == 1:  # in this process, as joblib runs n_jobs=1
                def record(status: dict) -> None:
                    statuses.append(status)
                    show(len(statuses), sum(not s["ok"] for s in statuses))

                _worker_loop(*args, 0, 1, None, on_status=record)
            else:
                out: dict = {}

                def launch():
                    try:
                        out["lists"] = Parallel(n_jobs=n, backend="loky")(
                            delayed(_worker_loop)(*args, w, n, os.getpid()) for w in range(n))
                    except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
                        out["error"] = e

                th = threading.Thread(target=launch, daemon=True)
                th.start()
                while th.is_alive():
                    th.join(0.5)
                    ended = [f for f in os.listdir(claim_dir) if f.endswith((".ok", ".fail"))]
                    show(len(ended), sum(f.endswith(".fail") for f in ended))
                if "error" in out:
                    raise out["error"]
                statuses = [s for lst in out["lists"] for s in lst]
            for status in statuses:
                if status["ok"]:
                    result.n_ran += 1
                    result.ran_ids.append(status["task_id"])
                else:
                    result.failures.append(status)
    finally:
        bar.close()
        shutil.rmtree(claim_dir, ignore_errors=True)
    if tasks and (result.n_failed / len(tasks) > max_failure_fraction or result.n_failed == len(tasks)):
        lines = [f"  {f['task_id']}: {f['exception']}: {f['message'][:200]}" for f in result.failures[:10]]
        raise StageFailure(
            f"stage {stage!r}: {result.n_failed}/{len(tasks)} tasks failed (allowed fraction "
            f"{max_failure_fraction}{'; every task failing is never allowed' if result.n_failed == len(tasks) else ''}"
            f"); finished shards are kept, fix and re-run to resume.\n"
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


TASK_TIMES_SCHEMA = pa.schema([
    ("task_id", pa.string()), ("ok", pa.bool_()),
    ("wall_s", pa.float64()),  # the task's wall time in its worker [s], shard writing included
    ("affinity", pa.string()), ("cost", pa.float64())])  # the scheduling hints it ran with


def task_times_table(shard_dir: Path, tasks: list[Task]) -> pa.Table:
    """Per-task wall time of every finished or failed task, from its marker (reused tasks keep
    the time of the run that did them): what the cluster dry run estimates core-hours from."""
    rows = []
    for t in tasks:
        for kind, ok in (("_done", True), ("_failed", False)):
            f = Path(shard_dir) / kind / f"{t.task_id}.json"
            try:
                wall = float(json.loads(f.read_text()).get("wall_s", float("nan")))
            except (OSError, ValueError):
                continue
            rows.append({"task_id": t.task_id, "ok": ok, "wall_s": wall, "affinity": t.affinity,
                         "cost": float(t.cost)})
            break
    return pa.Table.from_pylist(rows, schema=TASK_TIMES_SCHEMA)


def failures_table(result: MapResult) -> pa.Table:
    rows = [{k: f.get(k, "") for k in FAILURE_SCHEMA.names} for f in result.failures]
    return pa.Table.from_pylist(rows, schema=FAILURE_SCHEMA)
