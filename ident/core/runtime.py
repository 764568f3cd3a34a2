"""JAX's process-wide settings, all in one place: float64, XLA options, devices, compile cache.

Free of JAX imports at module level: the XLA options must be in ``XLA_FLAGS`` before JAX
starts its CPU client. :func:`configure` runs when ``ident`` is imported.
"""

from __future__ import annotations

import os
from pathlib import Path

from ident.core.xla_options import configure_small_loops

__all__ = ["ENV_CACHE", "ENV_DEVICES", "compile_cache_dir", "configure",
           "configure_host_devices", "enable_compile_cache", "host_devices_flag",
           "import_in_background"]

ENV_DEVICES = "HIPSIM_HOST_DEVICES"
ENV_CACHE = "HIPSIM_COMPILE_CACHE"
_CACHE_OFF = ("", "0", "off", "no", "false", "none")
_FLAG = "--xla_force_host_platform_device_count"


def host_devices_flag(n: int | None = None) -> str:
    """The XLA flag that shows ``n`` CPU devices (default: the CPU count, at most 8)."""
    if n is None:
        n = min(os.cpu_count() or 1, 8)
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"host devices: expected an integer >= 1, got {n!r}")
    return f"{_FLAG}={n}"


def configure_host_devices(environ=None) -> int | None:
    """Add :func:`host_devices_flag` to ``XLA_FLAGS`` unless the user already chose.

    Call before JAX is imported (it has no effect afterwards). ``HIPSIM_HOST_DEVICES`` sets
    the count (1 keeps XLA's single device); an ``XLA_FLAGS`` that already names the count
    is left alone.

    Returns:
        The count written, or None when nothing was changed.

    Raises:
        ValueError: ``HIPSIM_HOST_DEVICES`` is not an integer >= 1.
    """
    env = os.environ if environ is None else environ
    flags = env.get("XLA_FLAGS", "")
    if _FLAG in flags:
        return None
    raw = env.get(ENV_DEVICES)
    if raw is None:
        n = None
    else:
        try:
            n = int(raw)
        except ValueError:
            raise ValueError(f"{ENV_DEVICES}={raw!r}: expected an integer >= 1") from None
    flag = host_devices_flag(n)
    env["XLA_FLAGS"] = f"{flags} {flag}".strip()
    return int(flag.rsplit("=", 1)[1])


def compile_cache_dir(environ=None) -> Path | None:
    """Where the ``hipsim`` commands keep compiled XLA programs, or None (cache off).

    ``HIPSIM_COMPILE_CACHE``: a folder, or ``off`` (also 0, no, false, none, empty). Default:
    ``$XDG_CACHE_HOME/hipsim/xla`` (``~/.cache/hipsim/xla``).
    """
    env = os.environ if environ is None else environ
    raw = env.get(ENV_CACHE)
    if raw is not None:
        return None if raw.strip().lower() in _CACHE_OFF else Path(raw).expanduser()
    base = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hipsim" / "xla"


def enable_compile_cache(environ=None) -> Path | None:
    """Turn on JAX's persistent compilation cache in :func:`compile_cache_dir`.

    Most of a cold ``hipsim`` command is XLA compiling the closed loop and the fits; with the
    cache a later process loads those programs instead (the cache is keyed on the program,
    the JAX version and the machine, so a stale entry is never used). Imports JAX.

    Returns:
        The folder in use, or None when the cache is off or the folder cannot be created
        (then the commands compile as usual).
    """
    d = compile_cache_dir(environ)
    if d is None:
        return None
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(d))
    # every program, however small: with a 0.5 s threshold a warm pipeline recompiled 125
    # programs (5.5 s of its 42 s, benchmarks/bench_pipeline.py); loading one takes
    # milliseconds
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return d


def configure() -> None:
    """hipsim's JAX settings: the XLA small-loop option (before JAX starts), then float64.

    Idempotent; called when ``ident`` is imported, so every entry point gets the same settings.
    """
    configure_small_loops()
    import jax

    jax.config.update("jax_enable_x64", True)


def import_in_background(*modules: str):
    """Import ``modules`` in a worker thread (``hipsim-import``) while the caller goes on.

    For a command that will need a slow import later on its critical path (``scipy.signal``
    takes 0.8-1.1 s: it imports most of scipy): the import's file reads and its extension
    modules' loading then overlap the caller's XLA compiles, which run outside the GIL. The
    caller's own ``import`` of the module waits for this one to finish. Call it after the
    caller's module-level imports (nothing else should import the same packages from a
    third thread meanwhile: Python resolves a concurrent circular import with a partly
    initialised module). An import that fails here is left for the caller's own import to
    report. Returns the thread (started; a daemon, so that a command that stops early on
    bad input does not wait for it).
    """
    import importlib
    import threading

    def load() -> None:
        for name in modules:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001  (the caller's own import reports it)
                pass

    t = threading.Thread(target=load, name="hipsim-import", daemon=True)
    t.start()
    return t
