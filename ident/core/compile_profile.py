"""Where a process's time goes before its computation: JAX tracing, lowering, XLA compiling
and compile-cache loading, per jitted function, from JAX's own monitoring events.

``HIPSIM_COMPILE_PROFILE=FILE`` makes every ``hipsim`` command record these events and write
them, at exit, as JSON lines to ``FILE`` (one object per event: ``event`` (trace / lower /
compile / cache_load), ``fun`` (the jitted function's name; empty for a cache load, whose
enclosing ``compile`` event names the program), ``start`` [s since the epoch],
``duration`` [s], ``thread`` (the name of the Python thread that recorded it: the
warm-ups' lanes are ``hipsim-<lane>_0``); then one ``{"event": "mark", "name": ...,
"start": ...}`` per :func:`mark`). ``benchmarks/bench_pipeline.py`` reads them into its stage table.

``compile`` is XLA's backend compile, or the load of the compiled program when the persistent
cache holds it (then a ``cache_load`` event, with the load's time, falls inside it).
"""

from __future__ import annotations

import atexit
import json
import os
import threading
import time

__all__ = ["ENV_PROFILE", "install", "mark", "events", "summarise"]

ENV_PROFILE = "HIPSIM_COMPILE_PROFILE"

_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "compile",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_load",
}
_LOG: list[dict] = []
_INSTALLED: list[str] = []


def _listener(event: str, duration: float, **kwargs) -> None:
    kind = _EVENTS.get(event)
    if kind is None:
        return
    now = time.time()
    _LOG.append({"event": kind, "fun": str(kwargs.get("fun_name", "")),
                 "start": now - float(duration), "duration": float(duration),
                 "thread": threading.current_thread().name})


def install(path: str | None = None) -> bool:
    """Start recording (idempotent); with ``path`` (default ``$HIPSIM_COMPILE_PROFILE``) the
    events are written there at exit. Imports JAX. Returns whether recording is on."""
    path = path if path is not None else os.environ.get(ENV_PROFILE)
    if not path:
        return False
    if not _INSTALLED:
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(_listener)
        atexit.register(_write)
    _INSTALLED[:] = [path]
    return True


def mark(name: str) -> None:
    """Note that stage ``name`` starts now (a no-op unless recording)."""
    if _INSTALLED:
        _LOG.append({"event": "mark", "name": str(name), "start": time.time()})


def events() -> list[dict]:
    """The events recorded so far (copies)."""
    return [dict(e) for e in _LOG]


def _write() -> None:
    if not _INSTALLED:
        return
    from ident.core.atomic import atomic_write_text

    atomic_write_text(_INSTALLED[0], "".join(json.dumps(e) + "\n" for e in _LOG),
                      overwrite=True)


def summarise(evts: list[dict], t_end: float | None = None) -> dict[str, dict[str, float]]:
    """Seconds of trace / lower / compile (XLA) / cache_load and the number of programs
    compiled (``n_compiled``) and loaded (``n_loaded``), per stage (the stage is the last
    ``mark`` before an event; ``"(before)"`` ahead of the first). ``compile`` excludes the
    cache loads; a stage also gets ``wall`` (the sum of its spans, each up to the next
    mark or ``t_end``) when ``t_end`` is given. Stages come in the order of their first
    mark; events before the first mark are ``"(before)"`` (at the front)."""
    marks = sorted((e["start"], e["name"]) for e in evts if e["event"] == "mark")
    out: dict[str, dict[str, float]] = {}

    def stage_of(t: float) -> str:
        name = "(before)"
        for t0, n in marks:
            if t >= t0:
                name = n
        return name

    def row(name: str) -> dict[str, float]:
        return out.setdefault(name, {"trace": 0.0, "lower": 0.0, "compile": 0.0,
                                     "cache_load": 0.0, "n_compiled": 0, "n_loaded": 0})

    # stages in the order they first start; a repeated one is summed
    for n in ["(before)"] + [n for _t, n in marks]:
        row(n)
    timed = sorted((e for e in evts if e["event"] != "mark"), key=lambda e: e["start"])
    loads = [e for e in timed if e["event"] == "cache_load"]
    for e in timed:
        r = row(stage_of(e["start"]))
        if e["event"] == "compile":
            # a compile event that contains a cache load of its own thread is a load, not an
            # XLA compile (another thread's load may fall inside a long compile)
            inner = [c for c in loads if c.get("thread") == e.get("thread")
                     and e["start"] - 1e-3 <= c["start"] <= e["start"] + e["duration"] + 1e-3]
            if inner:
                r["n_loaded"] += 1
                r["cache_load"] += e["duration"]
            else:
                r["n_compiled"] += 1
                r["compile"] += e["duration"]
        elif e["event"] in ("trace", "lower"):
            r[e["event"]] += e["duration"]
    if t_end is not None and marks:
        bounds = [t for t, _ in marks] + [t_end]
        for (t0, n), t1 in zip(marks, bounds[1:], strict=True):
            row(n)["wall"] = row(n).get("wall", 0.0) + (t1 - t0)
    if not any(out["(before)"].values()):
        del out["(before)"]
    return out
