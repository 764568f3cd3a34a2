"""A 200-point identification sweep: the local executor vs Ray on this machine, one run.

    python benchmarks/bench_sweep.py [--seeds 50] [--cycles 2] [--num-cpus 2]
                                     [--method wls]   (after pip install -e '.[sweep]')

Sweep: exact ISO motion (``[generate] source = "exact"``), 4 torque-noise levels x
``--seeds`` seeds, ``--method`` through ``ident.fit.driver.identify`` on every point, one
task per point (the Ray worst case: no batching). Both executors use the same persistent
compile cache (the hipsim default, ``HIPSIM_COMPILE_CACHE``), so neither pays compilation:

1. warm-up: a 2-point sweep of the same configuration, in this process (compiles, fills the
   cache);
2. ``local``: the sweep in this process, one point after another;
3. ``ray`` cold: a local Ray cluster of ``--num-cpus`` CPUs is started, then the same sweep
   (worker processes start and load the compiled programs from the cache): the wall time
   includes the cluster's start;
4. ``ray`` warm: the same sweep again into a new folder on the same cluster (workers up).

The tables of 2, 3 and 4 are checked equal bit for bit in every result column before the
times are printed. Overhead = ray / local - 1 (target <= 10 %, ``docs/sweep.md``). On a
shared machine the times move by tens of per cent between runs: compare the columns of one
run.

Threads: Ray starts its one-CPU workers with ``OMP_NUM_THREADS=1``; this process keeps the
caller's setting. On a loaded 2-core machine the BLAS threads of the host-side fitting cost
the in-process run up to 3.5x, so for the overhead of Ray itself run with
``OMP_NUM_THREADS=1 python benchmarks/bench_sweep.py --num-cpus 1`` (both sides one thread,
one point at a time); the header prints the setting.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np


def _spec(seeds: int, cycles: int, method: str, levels) -> str:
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
"""


def _same(a, b) -> bool:
    from experiments.sweep.tasks import NON_RESULT_COLUMNS, TIMING_PREFIX

    if a.column_names != b.column_names:
        return False
    for c in a.column_names:
        if c.startswith(TIMING_PREFIX) or c in NON_RESULT_COLUMNS:
            continue
        x, y = a.column(c).to_pylist(), b.column(c).to_pylist()
        if a.schema.field(c).type == "double":
            if not np.array_equal(np.array(x, float).view(np.uint64),
                                  np.array(y, float).view(np.uint64)):
                return False
        elif x != y:
            return False
    return True


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--num-cpus", type=int, default=2)
    ap.add_argument("--method", default="wls")
    args = ap.parse_args()

    import ray

    import ident  # noqa: F401  (hipsim's JAX settings)
    from experiments.sweep.runner import run_sweep
    from experiments.sweep.spec import parse_spec
    from ident.core.runtime import enable_compile_cache

    cache = enable_compile_cache()
    levels = (0.002, 0.005, 0.01, 0.02)
    spec = parse_spec(_spec(args.seeds, args.cycles, args.method, levels), "bench")
    warm = parse_spec(_spec(2, args.cycles, args.method, levels[:1]), "bench-warm-up")
    n = 4 * args.seeds
    quiet = {"say": lambda s: None, "report": False, "compile_cache": cache}
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep."))
    try:
        t0 = time.perf_counter()
        run_sweep(warm, tmp / "warm", **quiet)
        t_warm = time.perf_counter() - t0

        t0 = time.perf_counter()
        loc = run_sweep(spec, tmp / "local", **quiet)
        t_local = time.perf_counter() - t0

        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            ray.init(address="local", num_cpus=args.num_cpus, include_dashboard=False,
                     log_to_driver=False)
        t_init = time.perf_counter() - t0
        try:
            t0 = time.perf_counter()
            cold = run_sweep(spec, tmp / "ray1", executor="ray", **quiet)
            t_cold = time.perf_counter() - t0 + t_init
            t0 = time.perf_counter()
            hot = run_sweep(spec, tmp / "ray2", executor="ray", **quiet)
            t_hot = time.perf_counter() - t0
        finally:
            ray.shutdown()
        for r in (loc, cold, hot):
            if r.n_error or r.table.num_rows != n:
                raise SystemExit(f"sweep failed: {r.n_error} errors, {r.table.num_rows} rows")
        if not (_same(loc.table, cold.table) and _same(loc.table, hot.table)):
            raise SystemExit("the Ray tables differ from the local one")
        per = np.array(loc.table.column("time_point_s").to_pylist())
        import os

        print(f"{n}-point sweep ({args.method}, exact motion, {args.cycles} cycles, one task "
              f"per point), compile cache {cache}; OMP_NUM_THREADS="
              f"{os.environ.get('OMP_NUM_THREADS', '(unset)')}, Ray CPUs {args.num_cpus}")
        print(f"warm-up (compiles) {t_warm:.1f} s; per point (local) median "
              f"{1e3 * np.median(per):.1f} ms")
        print(f"{'executor':<34}{'wall [s]':>10}{'ratio to local':>16}")
        print(f"{'local (in-process)':<34}{t_local:>10.2f}{1.0:>16.3f}")
        print(f"{'ray, cluster start included':<34}{t_cold:>10.2f}{t_cold / t_local:>16.3f}"
              f"   (ray.init {t_init:.1f} s)")
        print(f"{'ray, cluster and workers up':<34}{t_hot:>10.2f}{t_hot / t_local:>16.3f}")
        print(f"overhead of Ray: {100 * (t_cold / t_local - 1):+.1f} % with the cluster's "
              f"start, {100 * (t_hot / t_local - 1):+.1f} % on a running cluster "
              "(target <= +10 %); tables bit-identical")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
