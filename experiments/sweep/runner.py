"""One sweep from spec to table: check everything, run the missing points, consolidate, report.

:func:`run_sweep` is what ``hipsim sweep`` and the studies call. All the checks that can fail
(the spec, the output folder, the executor and its address) run before the first task.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from experiments.sweep.executors import EXECUTORS, check_address, run_local, run_ray
from experiments.sweep.spec import SweepSpec, batches, expand, load_spec
from experiments.sweep.store import ResultStore

__all__ = ["SweepOutcome", "run_sweep"]


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes:
        out: the folder; table: the consolidated result table (pyarrow).
        n_points: points of the spec; n_skipped: already done before this run;
        n_run: rows written by this run; n_error: rows with status "error" in the table;
        n_left: points still to run after this run (``max_points``, or failed tasks).
        wall_s: [s] wall time of this run (checks to report); mode: "new", "resume" or
        "replace".
    """

    out: Path
    table: object
    n_points: int
    n_skipped: int
    n_run: int
    n_error: int
    wall_s: float
    mode: str
    n_left: int = 0


def run_sweep(spec: SweepSpec | str | Path, out, *, executor: str = "local",
              address: str | None = None, force: bool = False, retry_failed: bool = False,
              num_cpus: int | None = None, report: bool = True,
              task_fn: Callable | None = None, compile_cache: str | None | bool = True,
              say: Callable[[str], None] | None = None,
              progress: bool = True, max_points: int | None = None,
              driver_tasks: bool | None = None) -> SweepOutcome:
    """Run a sweep into ``out``, resuming what an earlier run of the same spec left.

    Args:
        spec: a :class:`SweepSpec`, or the path of a TOML spec.
        out: the output folder (``experiments.sweep.store``).
        executor: "local" (in-process) or "ray".
        address: with "ray", an existing cluster; None starts a local one.
        force: discard another spec's results in ``out``.
        retry_failed: run the points recorded with status "error" again.
        num_cpus: CPUs of a local Ray cluster started here (default: all).
        report: write summary.md and the plots.
        task_fn: the task function (tests); default :func:`experiments.sweep.tasks.run_task`.
        compile_cache: the persistent compile cache shared by every worker: True (the
            ``hipsim`` default folder, ``HIPSIM_COMPILE_CACHE``), a folder, or None/False.
        say: status lines (default: stderr).
        progress: a tqdm bar on stderr when it is a terminal.
        max_points: run at most this many of the pending points, in spec order, now (a
            trial run of a large study, or one slice of it; the next run resumes). A task
            that batches several points runs whole, so the last task may take the count a
            little past it. None: every pending point.
        driver_tasks: with "ray", also run tasks in this process while the cluster starts
            (:func:`experiments.sweep.executors.run_ray`); None: only when the cluster is
            started here.

    Raises:
        SpecError (a ValueError): bad spec. FileExistsError: ``out`` holds another spec's
        results (without ``force``) or is not a sweep folder. ValueError: unknown executor,
        Ray missing, a Ray address that does not answer.
    """
    t_all = time.perf_counter()
    if max_points is not None and (isinstance(max_points, bool)
                                   or not isinstance(max_points, int) or max_points < 1):
        raise ValueError(f"--max-points: expected an integer >= 1, got {max_points!r}")
    say = say or (lambda s: print(s, file=sys.stderr))
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    if executor not in EXECUTORS:
        raise ValueError(f"--executor: expected one of {', '.join(EXECUTORS)}, got "
                         f"{executor!r}")
    if address is not None and executor != "ray":
        raise ValueError("--address: only with --executor ray")
    points = expand(spec)
    tasks = batches(spec, points)
    store = ResultStore(out, spec)
    mode = store.check(force)
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ValueError("--executor ray: Ray is not installed; pip install "
                             "'hipsim[sweep]'") from None
        if address is not None:
            check_address(address)
    cache = _cache_dir(compile_cache)
    store.open(mode, spec.text, len(points))
    try:
        if retry_failed:
            store.forget(store.failed_keys())
        done = store.done()
        todo = [t for t in tasks if any(p.key not in done for p in t.points)]
        n_skip = sum(p.key in done for p in points)
        n_todo = len(points) - n_skip
        now = f"{n_todo} to run"
        if max_points is not None and n_todo > max_points:
            todo = _first_points(todo, done, max_points)
            n_now = sum(p.key not in done for t in todo for p in t.points)
            now = (f"{n_now} of the {n_todo} pending to run now (--max-points {max_points}; "
                   "run again to resume)")
            n_todo = n_now
        say(f"sweep {spec.name!r}: {len(points)} points in {len(tasks)} tasks, {n_skip} "
            f"already done, {now} ({executor})")
        written = [0]
        bar = _bar(n_todo) if progress else None
        t_run = time.perf_counter()

        def on_done(task, rows):
            for p, row in zip(task.points, rows, strict=True):
                if p.key in done:
                    continue  # a resumed batch: its finished points keep their rows
                if store.write_row(p, row):
                    written[0] += 1
                    if bar is not None:
                        bar.update(1)
                    if row.get("status") != "ok":
                        say(f"point {p.index} {p.axes}: {row.get('error')}")

        settings = spec.settings()
        if executor == "local":
            run_local(todo, settings, on_done, task_fn=task_fn, compile_cache=cache)
        else:
            run_ray(todo, settings, on_done, address=address, num_cpus=num_cpus,
                    task_fn=task_fn, compile_cache=cache, driver_tasks=driver_tasks)
        if bar is not None:
            bar.close()
        run_s = time.perf_counter() - t_run
        table = store.consolidate()
        n_left = len(points) - len(store.done())
        n_err = sum(s != "ok" for s in table.column("status").to_pylist()) if (
            "status" in table.column_names) else 0
        wall = time.perf_counter() - t_all
        if report:
            from experiments.sweep.report import write_report

            write_report(spec, table, Path(out), wall_s=wall, run_s=run_s, executor=executor,
                         n_points=len(points))
    finally:
        store.close()
    left = f", {n_left} left (run again to resume)" if n_left else ""
    say(f"sweep {spec.name!r}: {written[0]} points run, {n_err} with errors{left}, "
        f"{time.perf_counter() - t_all:.1f} s; table {Path(out) / 'results.parquet'}")
    return SweepOutcome(out=Path(out), table=table, n_points=len(points), n_skipped=n_skip,
                        n_run=written[0], n_error=n_err, wall_s=time.perf_counter() - t_all,
                        mode=mode, n_left=n_left)


def _first_points(todo: list, done, n: int) -> list:
    """The leading tasks of ``todo`` that hold the first ``n`` pending points (whole tasks)."""
    out, count = [], 0
    for t in todo:
        if count >= n:
            break
        out.append(t)
        count += sum(p.key not in done for p in t.points)
    return out


def _cache_dir(compile_cache) -> str | None:
    if compile_cache is True:
        from ident.core.runtime import compile_cache_dir

        d = compile_cache_dir()
        return None if d is None else str(d)
    return str(compile_cache) if compile_cache else None


def _bar(n: int):
    if not sys.stderr.isatty() or n == 0:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=n, unit="point", file=sys.stderr)

