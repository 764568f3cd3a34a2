"""A 200-point identification sweep: the local executor vs Ray on this machine, one run.

    python benchmarks/bench_sweep.py [--seeds 50] [--cycles 2] [--num-cpus 2] [--method wls]
                                     [--batch 1] [--no-cli]   (after pip install -e '.[sweep]')

Sweep: exact ISO motion (``[generate] source = "exact"``), 4 torque-noise levels x
``--seeds`` seeds, ``--method`` through ``ident.fit.driver.identify`` on every point, ``--batch``
points per task (default 1: one task per point, Ray's worst case). Every run uses the same
persistent compile cache (the hipsim default, ``HIPSIM_COMPILE_CACHE``), so none compiles:

1. warm-up: a 2-point sweep of the same configuration, in this process (compiles, fills the
   cache, traces the programs of this process);
2. ``local``: the sweep in this process (warm), one task after another;
3. ``ray``, cluster started by the sweep (``run_sweep(executor="ray")`` with Ray not yet
   initialised: ``ray.init``, the workers' start (Python, JAX, tracing), the sweep and
   ``ray.shutdown`` all inside the time), the driver running tasks too while the cluster
   starts (the default, ``driver_tasks``);
4. the same with ``driver_tasks=False`` (only the Ray workers compute);
5. ``ray`` on a running cluster: one sweep to start the workers, then the same sweep again
   into a new folder (timed);
6. unless ``--no-cli``: the whole command, ``python -m experiments.cli sweep SPEC --out DIR
   --no-report`` with ``--executor local`` and with ``--executor ray --num-cpus N``, each a
   fresh process (Python, JAX and, for Ray, the cluster start included; the cache warm).

The tables of every run are checked equal bit for bit in every result column before the
times are printed. Ratio = wall / wall of the local run it is compared with (target for
Ray <= 1.10, ``docs/sweep.md``). On a shared machine the times move by tens of per cent
between runs: the header prints the load average before and after; compare the rows of one
run.

Threads: Ray starts its one-CPU workers with ``OMP_NUM_THREADS=1``; this process keeps the
caller's setting. On a loaded 2-core machine the BLAS threads of the host-side fitting cost
the in-process run up to 3.5x, so run with ``OMP_NUM_THREADS=1`` for both sides on one
thread; the header prints the setting.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np


def _spec(seeds: int, cycles: int, method: str, levels, batch: int = 1) -> str:
    return f"""
name = "bench_sweep"
stages = ["generate", "identify"]
[grid]
method = ["{method}"]
torque_noise = [{", ".join(repr(x) for x in levels)}]
torque_gain_error = [0.0]
cycles = [{cycles}]
seed = {{ range = [0, {seeds}] }}
[generate]
source = "exact"
[run]
batch = {batch}
"""


def _same(a, b) -> bool:
    from experiments.sweep.tasks import NON_RESULT_COLUMNS, TIMING_PREFIX

    if a.column_names != b.column_names:
        return False
    for c in a.column_names:
        if c.startswith(TIMING_PREFIX) or c in NON_RESULT_COLUMNS or c == "task":
            continue
        x, y = a.column(c).to_pylist(), b.column(c).to_pylist()
        if a.schema.field(c).type == "double":
            if not np.array_equal(np.array(x, float).view(np.uint64),
                                  np.array(y, float).view(np.uint64)):
                return False
        elif x != y:
            return False
    return True


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--num-cpus", type=int, default=2)
    ap.add_argument("--method", default="wls")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--no-cli", action="store_true", help="skip the whole-command runs (6.)")
    args = ap.parse_args()

    import ray

    import ident  # noqa: F401  (hipsim's JAX settings)
    from experiments.sweep.executors import _init_ray
    from experiments.sweep.runner import run_sweep
    from experiments.sweep.spec import parse_spec
    from experiments.sweep.store import read_results
    from ident.core.runtime import enable_compile_cache

    load0 = _load()
    cache = enable_compile_cache()
    levels = (0.002, 0.005, 0.01, 0.02)
    text = _spec(args.seeds, args.cycles, args.method, levels, args.batch)
    spec = parse_spec(text, "bench")
    warm = parse_spec(_spec(2, args.cycles, args.method, levels[:1]), "bench-warm-up")
    n = 4 * args.seeds
    quiet = {"say": lambda s: None, "report": False, "compile_cache": cache}
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep."))
    rows = []  # (label, wall, reference wall, tasks run by the driver)

    def driver_points(res) -> int:
        return sum(p == os.getpid() for p in res.table.column("pid").to_pylist())

    try:
        t0 = time.perf_counter()
        run_sweep(warm, tmp / "warm", **quiet)
        t_warm = time.perf_counter() - t0

        t0 = time.perf_counter()
        loc = run_sweep(spec, tmp / "local", **quiet)
        t_local = time.perf_counter() - t0
        rows.append(("local (in-process, warm)", t_local, t_local, n))
        tables = [loc.table]
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            for label, dt in (("ray, cluster started, driver helps", None),
                              ("ray, cluster started, workers only", False)):
                t0 = time.perf_counter()
                res = run_sweep(spec, tmp / f"ray-{dt}", executor="ray",
                                num_cpus=args.num_cpus, driver_tasks=dt, **quiet)
                rows.append((label, time.perf_counter() - t0, t_local, driver_points(res)))
                tables.append(res.table)
            _init_ray(None, args.num_cpus)
            try:
                t0 = time.perf_counter()
                first = run_sweep(spec, tmp / "ray-up1", executor="ray", **quiet)
                rows.append(("ray, running cluster, 1st sweep", time.perf_counter() - t0,
                             t_local, driver_points(first)))
                t0 = time.perf_counter()
                hot = run_sweep(spec, tmp / "ray-up2", executor="ray", **quiet)
                rows.append(("ray, running cluster, 2nd sweep", time.perf_counter() - t0,
                             t_local, driver_points(hot)))
                tables += [first.table, hot.table]
            finally:
                ray.shutdown()
        if not args.no_cli:
            path = tmp / "bench.toml"
            path.write_text(text)
            walls = {}
            for ex in ("local", "ray"):
                cmd = [sys.executable, "-m", "experiments.cli", "sweep", str(path), "--out",
                       str(tmp / f"cli-{ex}"), "--no-report", "--executor", ex]
                if ex == "ray":
                    cmd += ["--num-cpus", str(args.num_cpus)]
                t0 = time.perf_counter()
                proc = subprocess.run(cmd, capture_output=True, text=True,
                                      env={**os.environ, "HIPSIM_COMPILE_CACHE": str(cache)})
                walls[ex] = time.perf_counter() - t0
                if proc.returncode != 0:
                    raise SystemExit(f"hipsim sweep --executor {ex} failed:\n{proc.stderr}")
                tables.append(read_results(tmp / f"cli-{ex}"))
            rows.append(("command, --executor local", walls["local"], walls["local"], n))
            rows.append(("command, --executor ray", walls["ray"], walls["local"], -1))
        for t in tables:
            bad = sum(s != "ok" for s in t.column("status").to_pylist())
            if bad or t.num_rows != n:
                raise SystemExit(f"sweep failed: {bad} errors, {t.num_rows} rows")
        if not all(_same(tables[0], t) for t in tables[1:]):
            raise SystemExit("the tables differ")
        per = np.array(loc.table.column("time_point_s").to_pylist())
        print(f"{n}-point sweep ({args.method}, exact motion, {args.cycles} cycles, "
              f"{args.batch} point(s) per task), compile cache {cache}; OMP_NUM_THREADS="
              f"{os.environ.get('OMP_NUM_THREADS', '(unset)')}, Ray CPUs {args.num_cpus}, "
              f"{os.cpu_count()} cores; load average before {load0}, after {_load()}")
        print(f"warm-up (compiles) {t_warm:.1f} s; per point (local) median "
              f"{1e3 * np.median(per):.1f} ms")
        print(f"{'run':<38}{'wall [s]':>9}{'ratio':>8}{'points on the driver':>22}")
        for label, wall, ref, nd in rows:
            nd_s = "" if nd < 0 else str(nd)
            print(f"{label:<38}{wall:>9.2f}{wall / ref:>8.3f}{nd_s:>22}")
        print("ratios: in-process rows to the warm local run, command rows to the local "
              "command; target for Ray <= 1.10; tables bit-identical")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
