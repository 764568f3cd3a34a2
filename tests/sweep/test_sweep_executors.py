"""The real task function on both executors: a real local Ray cluster started here (no mock).

One small identification sweep (exact motion, 1 cycle; LS vmapped per batch and WLS per
point) is run by ``hipsim sweep`` (local executor, in a subprocess) as the reference; on Ray
it must give the same table bit for bit in every result column, also when a Ray worker is
killed mid-sweep (one Ray run serves both tests), and resuming must then run nothing and
duplicate nothing. The subprocess
and the Ray workers share one compile cache, so the programs are compiled once; this test
process computes nothing itself (it only drives and writes the parts).
"""

import os
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from experiments.sweep.runner import run_sweep
from experiments.sweep.spec import load_spec
from experiments.sweep.tasks import NON_RESULT_COLUMNS, TIMING_PREFIX

# ray.init forks its helper processes (each then execs): JAX warns about any fork
pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")]

SPEC = """
name = "exec"
stages = ["generate", "identify"]
[grid]
method = ["ls", "wls"]
torque_noise = [0.01]
torque_gain_error = [0.0]
cycles = [1]
seed = { range = [0, 4] }
[generate]
source = "exact"
[run]
batch = 2
"""
QUIET = {"say": lambda s: None, "report": False}


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("spec") / "exec.toml"
    p.write_text(SPEC)
    return p


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A compile cache shared by the Ray workers and the subprocess (not this process)."""
    return str(tmp_path_factory.mktemp("xla"))


@pytest.fixture(scope="module")
def reference(spec_file, cache, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "o"
    env = {**os.environ, "HIPSIM_COMPILE_CACHE": cache}
    proc = subprocess.run([sys.executable, "-m", "experiments.cli", "sweep", str(spec_file),
                           "--out", str(out), "--no-report"], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 8 and set(table.column("status").to_pylist()) == {"ok"}
    assert load_spec(spec_file).hash == table.column("spec_hash")[0].as_py()
    return table


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def assert_same_results(a, b):
    """Every result column equal bit for bit (NaN where NaN); timings and pids may differ."""
    assert a.column_names == b.column_names
    for c in a.column_names:
        if c.startswith(TIMING_PREFIX) or c in NON_RESULT_COLUMNS:
            continue
        x, y = a.column(c).to_pylist(), b.column(c).to_pylist()
        if a.schema.field(c).type == "double":
            xa, ya = np.array(x, float), np.array(y, float)
            assert np.array_equal(xa.view(np.uint64), ya.view(np.uint64)), c
        else:
            assert x == y, c


@pytest.fixture(scope="module")
def killed_run(spec_file, ray_cluster, cache, tmp_path_factory):
    """The sweep on Ray, one worker killed (SIGKILL) inside its task on the first try."""
    tmp = tmp_path_factory.mktemp("ray")
    marker = tmp / "kill-once"
    marker.write_text("")
    marker_s = str(marker)

    def killing_task(settings, points, compile_cache, index):  # pickled by value to workers
        import os
        import signal

        from experiments.sweep.tasks import run_task

        if index == 2 and os.path.exists(marker_s):
            os.unlink(marker_s)
            os.kill(os.getpid(), signal.SIGKILL)  # this worker dies mid-task
        return run_task(settings, points, compile_cache, index)

    res = run_sweep(spec_file, tmp / "o", executor="ray", compile_cache=cache,
                    task_fn=killing_task, **QUIET)
    return res, marker


def test_ray_gives_the_same_table_bit_for_bit(reference, killed_run):
    res, _ = killed_run
    assert res.n_error == 0
    assert os.getpid() not in set(res.table.column("pid").to_pylist())  # run on workers
    assert_same_results(reference, res.table)
    # the numbers are not trivially equal: LS and WLS differ, seeds differ
    est = np.array(res.table.column("est__c_f").to_pylist())
    assert len(set(est.tolist())) == 8


def test_a_killed_ray_worker_loses_and_duplicates_nothing(spec_file, reference, killed_run,
                                                          cache):
    res, marker = killed_run
    assert not marker.exists()  # the kill happened
    assert res.n_run == 8 and res.n_error == 0
    assert res.table.column("point").to_pylist() == list(range(8))
    assert_same_results(reference, res.table)
    again = run_sweep(spec_file, res.out, executor="ray", compile_cache=cache, **QUIET)
    assert again.n_run == 0 and again.n_skipped == 8
    assert_same_results(reference, again.table)


def _where_task(driver_pid, marks, wait_for_workers):
    """A pure-Python task: on a worker it leaves a mark; on the driver it waits for two marks
    (the workers are up) or, with ``wait_for_workers`` False, returns at once while the
    workers sleep 1 s per task."""
    def task(settings, points, cache, index):  # pickled by value to the workers
        import os
        import pathlib
        import time

        m = pathlib.Path(marks)
        if os.getpid() != driver_pid:
            time.sleep(0.0 if wait_for_workers else 1.0)
            (m / str(index)).write_text("")
        elif wait_for_workers:
            t0 = time.monotonic()
            while len(list(m.iterdir())) < 2 and time.monotonic() - t0 < 60:
                time.sleep(0.02)
            time.sleep(0.3)  # the driver's loop sees the workers' rows
        return [{"point": p["index"], "point_key": p["key"], "status": "ok", "error": "",
                 "value": 1000.0 * p["axes"]["seed"] + p["axes"]["torque_noise"],
                 "pid": os.getpid()} for p in points]
    return task


FAKE = """
name = "driver"
stages = ["generate", "identify"]
[grid]
seed = { range = [0, 8] }
torque_noise = [0.01]
[generate]
source = "exact"
"""


@pytest.mark.parametrize("wait_for_workers", [True, False], ids=["workers-up", "workers-slow"])
def test_driver_tasks_share_the_work_without_duplicates(ray_cluster, tmp_path,
                                                        wait_for_workers):
    """The driver runs tasks too (driver_tasks=True): every point once, the same values.

    workers-up: the driver's first task ends once the workers have returned two, so it
    takes no other and Ray runs the rest. workers-slow: the driver runs what Ray was not
    given, then again what Ray was given; the Ray copies that finish later are dropped."""
    from experiments.sweep.spec import parse_spec

    spec = parse_spec(FAKE)
    (tmp_path / "marks").mkdir()
    fn = _where_task(os.getpid(), str(tmp_path / "marks"), wait_for_workers)
    q = {**QUIET, "compile_cache": None, "task_fn": fn}
    local = run_sweep(spec, tmp_path / "local", **{**q, "task_fn": _where_task(
        os.getpid(), str(tmp_path), False)})
    res = run_sweep(spec, tmp_path / "ray", executor="ray", driver_tasks=True, **q)
    assert res.n_run == 8 and res.n_error == 0
    assert res.table.column("point").to_pylist() == list(range(8))
    assert res.table.column("value").to_pylist() == local.table.column("value").to_pylist()
    on_driver = sum(p == os.getpid() for p in res.table.column("pid").to_pylist())
    assert on_driver == (1 if wait_for_workers else 8)
    assert len(list((tmp_path / "ray" / "parts").glob("p*.parquet"))) == 8
