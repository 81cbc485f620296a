"""After kill -9 of a stage's main process, its pool workers (idle ones included) exit."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CHILD = """
import sys, time
from pathlib import Path
import pyarrow.parquet as pq
from pipeline.parallel import Task, map_shards
from tests.toy_stages import DRAW_SCHEMA, draw_task
d = Path(sys.argv[1])
map_shards(draw_task, [Task(f"t{i}", {"i": i, "sleep": 0.3}) for i in range(4)], d, {"draws": DRAW_SCHEMA},
           root_seed=0, stage="x", n_jobs=2, progress=False)
pids = sorted({int(p) for f in (d / "draws").glob("*.parquet") for p in pq.read_table(f).column("pid").to_pylist()})
print(" ".join(map(str, pids)), flush=True)
time.sleep(600)  # the pool's workers are idle now
"""


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone as far as work goes
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_idle_pool_workers_exit_after_kill9_of_the_main_process(tmp_path):
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path / "shards")], cwd=REPO, stdout=subprocess.PIPE,
                         text=True)
    pids = [int(x) for x in p.stdout.readline().split()]
    assert pids and p.pid not in pids and all(_alive(q) for q in pids)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    deadline = time.time() + 30
    while time.time() < deadline and any(_alive(q) for q in pids):
        time.sleep(0.2)
    assert not any(_alive(q) for q in pids)
