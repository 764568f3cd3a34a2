"""Where the tasks run: in this process (``local``) or on a Ray cluster (``ray``).

Both executors call the same task function on the same batches and hand each finished
task's rows to ``on_done`` in the driver, which alone writes the result parts; the order in
which tasks finish does not matter (the table is sorted by point). A task that dies (an
exception escaping the task function, a Ray worker that crashed) is run again once and then
recorded as error rows. ``local`` never imports Ray.

Ray workers are separate processes that the raylet starts (never forked from the driver, so
JAX starts clean in each); they share the driver's persistent compile cache folder.
"""

from __future__ import annotations

import socket
import warnings
from collections.abc import Callable
from urllib.parse import urlsplit

from experiments.sweep.spec import Task

__all__ = ["EXECUTORS", "run_local", "run_ray", "check_address", "error_rows"]

EXECUTORS = ("local", "ray")
OnDone = Callable[[Task, list], None]


def _payload(task: Task) -> list[dict]:
    return [{"index": p.index, "key": p.key, "axes": dict(p.axes)} for p in task.points]


def error_rows(settings: dict, task: Task, message: str, attempts: int) -> list[dict]:
    """Rows recording that a whole task failed (status "error")."""
    from experiments.sweep.tasks import base_row

    return [{**base_row(settings, p, task.index), "status": "error", "error": message[:2000],
             "attempts": attempts} for p in _payload(task)]


def run_local(tasks: list[Task], settings: dict, on_done: OnDone, *,
              task_fn: Callable | None = None, compile_cache: str | None = None) -> None:
    """Run the tasks one after another in this process."""
    from experiments.sweep.tasks import run_task

    fn = run_task if task_fn is None else task_fn
    tries = 1 + int(settings.get("retries", 1))
    for task in tasks:
        for attempt in range(1, tries + 1):
            try:
                rows = fn(settings, _payload(task), compile_cache, task.index)
            except Exception as err:  # the task itself died: once more, then recorded
                if attempt < tries:
                    continue
                rows = error_rows(settings, task, f"{type(err).__name__}: {err}", attempt)
            on_done(task, rows)
            break


def check_address(address: str) -> None:
    """Refuse a Ray address that does not answer, before any task is submitted.

    ``auto`` (a cluster started on this machine with ``ray start``) is left to Ray; otherwise
    ``host:port`` or ``ray://host:port`` must accept a TCP connection within 5 s.

    Raises:
        ValueError: a malformed address, or one that does not answer.
    """
    if address == "auto":
        return
    url = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = url.hostname, url.port
    except ValueError:
        host, port = None, None
    if not host or not port:
        raise ValueError(f"--address {address!r}: expected HOST:PORT, ray://HOST:PORT or auto")
    try:
        with socket.create_connection((host, port), timeout=5.0):
            pass
    except OSError as err:
        raise ValueError(f"--address {address!r}: the Ray cluster does not answer "
                         f"({err}); start it with 'ray start --head' or check the address"
                         ) from None


def _init_ray(address: str | None, num_cpus: int | None):
    try:
        import ray
    except ImportError:
        raise ValueError("--executor ray: Ray is not installed; pip install 'hipsim[sweep]'"
                         ) from None
    if ray.is_initialized():
        return ray, False
    kw = {"include_dashboard": False, "log_to_driver": False}
    with warnings.catch_warnings():
        # ray.init forks helper processes that exec at once; JAX warns about any fork
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        if address is not None:
            try:
                ray.init(address=address, **kw)
            except (ConnectionError, RuntimeError) as err:
                raise ValueError(f"--address {address!r}: cannot join the Ray cluster: "
                                 f"{err}") from None
            return ray, True
        ray.init(address="local", num_cpus=num_cpus, **kw)  # a new cluster, never a stale one
    return ray, True


def run_ray(tasks: list[Task], settings: dict, on_done: OnDone, *, address: str | None = None,
            num_cpus: int | None = None, task_fn: Callable | None = None,
            compile_cache: str | None = None) -> None:
    """Run the tasks as Ray tasks, one CPU each, and collect them as they finish.

    Args:
        address: an existing cluster (``ray.init(address=...)``); None starts a local one
            (``num_cpus`` CPUs, default all) unless Ray is already initialised in this
            process, and shuts it down at the end.
        task_fn: the task function (default :func:`experiments.sweep.tasks.run_task`).
    """
    from experiments.sweep.tasks import run_task

    if address is not None:
        check_address(address)
    ray, owned = _init_ray(address, num_cpus)
    try:
        fn = ray.remote(num_cpus=1, max_retries=0)(run_task if task_fn is None else task_fn)
        tries = 1 + int(settings.get("retries", 1))
        sref = ray.put(settings)
        pending = {}

        def submit(task, attempt):
            ref = fn.remote(sref, _payload(task), compile_cache, task.index)
            pending[ref] = (task, attempt)

        for t in tasks:
            submit(t, 1)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            task, attempt = pending.pop(ready[0])
            try:
                rows = ray.get(ready[0])
            except ray.exceptions.RayError as err:  # the task died, or its worker did
                if attempt < tries:
                    submit(task, attempt + 1)
                    continue
                rows = error_rows(settings, task, f"{type(err).__name__}: {err}", attempt)
            on_done(task, rows)
    finally:
        if owned:
            ray.shutdown()
