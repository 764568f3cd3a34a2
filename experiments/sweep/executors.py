"""Where the tasks run: in this process (``local``) or on a Ray cluster (``ray``).

Both executors call the same task function on the same batches and hand each finished
task's rows to ``on_done`` in the driver, which alone writes the result parts; the order in
which tasks finish does not matter (the table is sorted by point). A task that dies (an
exception escaping the task function, a Ray worker that crashed) is run again once and then
recorded as error rows. ``local`` never imports Ray.

Ray workers are separate processes that the raylet starts (never forked from the driver, so
JAX starts clean in each); they share the driver's persistent compile cache folder. A cluster
that ``run_ray`` starts itself runs its workers at the driver's priority (Ray's default nices
them to 15, which on a shared machine starves them behind every other job), and while it and
its workers start, the driver runs tasks itself (``driver_tasks``): on a short sweep the
start-up is otherwise idle time as long as the sweep.
"""

from __future__ import annotations

import collections
import queue
import socket
import threading
import warnings
from collections.abc import Callable
from urllib.parse import urlsplit

from experiments.sweep.spec import Task

__all__ = ["EXECUTORS", "run_local", "run_ray", "check_address", "error_rows"]

EXECUTORS = ("local", "ray")
WORKER_NICENESS = 0
"""Nice value of the workers of a cluster that :func:`run_ray` starts (Ray's own default: 15)."""
OnDone = Callable[[Task, list], None]


def _payload(task: Task) -> list[dict]:
    return [{"index": p.index, "key": p.key, "axes": dict(p.axes)} for p in task.points]


def error_rows(settings: dict, task: Task, message: str, attempts: int) -> list[dict]:
    """Rows recording that a whole task failed (status "error")."""
    from experiments.sweep.tasks import base_row

    return [{**base_row(settings, p, task.index), "status": "error", "error": message[:2000],
             "attempts": attempts} for p in _payload(task)]


def _run_here(fn: Callable, settings: dict, task: Task, compile_cache: str | None,
              tries: int) -> list[dict]:
    """One task in this process: run again once if it dies, then recorded as error rows."""
    for attempt in range(1, tries + 1):
        try:
            return fn(settings, _payload(task), compile_cache, task.index)
        except Exception as err:  # the task itself died: once more, then recorded
            if attempt == tries:
                return error_rows(settings, task, f"{type(err).__name__}: {err}", attempt)
    raise AssertionError("unreachable")  # pragma: no cover


def run_local(tasks: list[Task], settings: dict, on_done: OnDone, *,
              task_fn: Callable | None = None, compile_cache: str | None = None) -> None:
    """Run the tasks one after another in this process."""
    from experiments.sweep.tasks import run_task

    fn = run_task if task_fn is None else task_fn
    tries = 1 + int(settings.get("retries", 1))
    for task in tasks:
        on_done(task, _run_here(fn, settings, task, compile_cache, tries))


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
        # a new cluster, never a stale one; its workers at the driver's priority, not nice 15
        ray.init(address="local", num_cpus=num_cpus,
                 _system_config={"worker_niceness": WORKER_NICENESS},
                 **kw)
    return ray, True


def run_ray(tasks: list[Task], settings: dict, on_done: OnDone, *, address: str | None = None,
            num_cpus: int | None = None, task_fn: Callable | None = None,
            compile_cache: str | None = None, driver_tasks: bool | None = None) -> None:
    """Run the tasks as Ray tasks, one CPU each, and collect them as they finish.

    Args:
        address: an existing cluster (``ray.init(address=...)``); None starts a local one
            (``num_cpus`` CPUs, default all) unless Ray is already initialised in this
            process, and shuts it down at the end.
        task_fn: the task function (default :func:`experiments.sweep.tasks.run_task`).
        driver_tasks: also run tasks in this process, on a thread, while the cluster starts
            and its workers import JAX and trace their programs: the driver takes tasks from
            the end of the list (Ray is given at most two per CPU ahead), and when none is
            left it runs the ones handed to Ray most recently again (the rows of whichever
            copy finishes first are kept; a task is a pure function of its points, so both
            are the same); it takes no new task once the cluster has returned as many tasks
            as it has CPUs (its workers are up). None (default): only when the cluster is
            started here (no ``address``, Ray not yet initialised), where its start-up is
            otherwise idle time. The ``pid`` column says where each row was computed.
    """
    from experiments.sweep.tasks import run_task

    if address is not None:
        check_address(address)
    if not tasks:
        return  # nothing to run (a resumed sweep that is complete): no cluster started
    fn_py = run_task if task_fn is None else task_fn
    tries = 1 + int(settings.get("retries", 1))
    if driver_tasks is None:
        try:
            import ray as _ray
        except ImportError:
            _ray = None
        driver_tasks = address is None and _ray is not None and not _ray.is_initialized()
    todo = collections.deque(tasks)  # given to no one yet
    sent: dict[int, Task] = {}  # handed to Ray, no result back yet (the driver may rerun them)
    taken: set[int] = set()  # started by the driver
    finished: set[int] = set()  # rows written
    lock = threading.Lock()
    here = queue.SimpleQueue()  # (task, rows) finished by the driver's thread
    stop = threading.Event()

    def helper():  # the driver's share, one task at a time
        while not stop.is_set():
            with lock:
                if todo:
                    task = todo.pop()
                else:
                    again = [t for i, t in reversed(sent.items()) if i not in taken]
                    if not again:
                        return
                    task = again[0]
                taken.add(task.index)
            here.put((task, _run_here(fn_py, settings, task, compile_cache, tries)))

    def accept(task, rows) -> None:
        with lock:
            if task.index in finished:
                return  # the other copy was first
            finished.add(task.index)
            sent.pop(task.index, None)
        on_done(task, rows)

    def drain() -> None:
        while True:
            try:
                accept(*here.get_nowait())
            except queue.Empty:
                return

    thread = None
    if driver_tasks and todo:
        thread = threading.Thread(target=helper, name="sweep-driver-tasks", daemon=True)
        thread.start()  # before ray.init: the driver computes while the cluster starts
    owned = False
    pending = {}  # Ray reference -> (task, attempt)
    try:
        ray, owned = _init_ray(address, num_cpus)
        fn = ray.remote(num_cpus=1, max_retries=0)(fn_py)
        n_cpu = max(1, int(ray.cluster_resources().get("CPU", 1)))
        ahead = 2 * n_cpu if thread is not None else len(todo) + 1
        sref = ray.put(settings)
        n_back = 0

        def submit(task, attempt):
            ref = fn.remote(sref, _payload(task), compile_cache, task.index)
            pending[ref] = (task, attempt)
            with lock:
                sent[task.index] = task

        def refill():
            while len(pending) < ahead:
                with lock:
                    if not todo:
                        return
                    task = todo.popleft()
                submit(task, 1)

        refill()
        while len(finished) < len(tasks):
            drain()
            busy = thread is not None and thread.is_alive()
            if not pending:
                if not busy:
                    break  # pragma: no cover - every task ends with rows
                thread.join(timeout=0.05)
                refill()  # the driver stopped taking tasks with some left
                continue
            ready, _ = ray.wait(list(pending), num_returns=1,
                                timeout=0.05 if busy else None)
            for ref in ready:
                task, attempt = pending.pop(ref)
                if task.index in finished:
                    continue  # the driver's copy was first
                try:
                    rows = ray.get(ref)
                except ray.exceptions.RayError as err:  # the task died, or its worker did
                    if attempt < tries:
                        submit(task, attempt + 1)
                        continue
                    rows = error_rows(settings, task, f"{type(err).__name__}: {err}",
                                      attempt)
                accept(task, rows)
                n_back += 1
                if n_back >= n_cpu:
                    stop.set()  # the workers are up: the driver takes no new task
            refill()
        drain()
    finally:
        stop.set()  # on an error the driver's current task is abandoned (a daemon thread)
        drain()  # what it finished is written: no finished row is lost
        if pending and not owned:
            for ref in pending:  # copies the driver finished first
                ray.cancel(ref)
        if owned:
            ray.shutdown()
