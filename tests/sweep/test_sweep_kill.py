"""A sweep killed with SIGKILL mid-way resumes with every finished row once and none lost.

The driver's bookkeeping (one part per point, renamed into place; resume by point key) is
what is under test, so the task is a deterministic pure-Python stand-in that sleeps in the
subprocess (so that it is surely mid-sweep when it is killed) and not in the resumed and
reference runs here. The real task function is killed on Ray
in test_sweep_executors.py.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pyarrow.parquet as pq
import pytest

from experiments.sweep.runner import run_sweep

pytestmark = pytest.mark.slow

SPEC = """
name = "kill"
stages = ["generate"]
[grid]
seed = { range = [0, 8] }
torque_noise = [0.01, 0.02]
[generate]
source = "exact"
[run]
batch = 2
"""

TASK = """
import os
import time

def task(settings, points, cache, index):
    if index >= 2 and os.environ.get("SWEEP_KILL_TEST_SLEEP"):  # in the killed run only
        time.sleep(0.5)
    return [{"point": p["index"], "point_key": p["key"], "status": "ok", "error": "",
             "value": (p["axes"]["seed"] + 1) * p["axes"]["torque_noise"] / 3.0}
            for p in points]
"""


def _task():
    ns = {}
    exec(TASK, ns)  # the same function the subprocess runs
    return ns["task"]


def test_sigkill_midway_then_resume(tmp_path):
    spec = tmp_path / "kill.toml"
    spec.write_text(SPEC)
    out = tmp_path / "o"
    script = TASK + textwrap.dedent(f"""
        from experiments.sweep.runner import run_sweep
        run_sweep({str(spec)!r}, {str(out)!r}, task_fn=task, compile_cache=None,
                  report=False)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE,
                            env={**os.environ, "SWEEP_KILL_TEST_SLEEP": "1"})
    parts = out / "parts"
    t0 = time.monotonic()
    while len(list(parts.glob("p*.parquet"))) < 5:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() - t0 < 120, "the subprocess wrote no rows"
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    before = {p.name: p.read_bytes() for p in parts.glob("p*.parquet")}
    assert 5 <= len(before) < 16  # killed mid-way (the rest sleeps 0.5 s per task)
    quiet = {"say": lambda s: None, "report": False, "compile_cache": None}
    res = run_sweep(spec, out, task_fn=_task(), **quiet)
    assert res.mode == "resume" and res.n_skipped == len(before)
    assert res.n_run == 16 - len(before)
    for name, data in before.items():  # finished rows untouched
        assert (parts / name).read_bytes() == data
    ref = run_sweep(spec, tmp_path / "ref", task_fn=_task(), **quiet).table
    table = pq.read_table(out / "results.parquet")
    assert table.column("point").to_pylist() == list(range(16))
    assert table.column("value").to_pylist() == ref.column("value").to_pylist()
    assert table.column("point_key").to_pylist() == ref.column("point_key").to_pylist()
