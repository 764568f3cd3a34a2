"""XLA:CPU options that hipsim sets before JAX starts its CPU client: small loops as one kernel.

Raises ``xla_cpu_small_while_loop_byte_threshold`` in ``XLA_FLAGS`` when ``ident`` is imported
(no JAX import here); ``HIPSIM_XLA_SMALL_LOOP_BYTES`` (bytes, or ``off``) overrides it. See
docs/model.md, section "Numerics", "ident.core.xla_options".
"""

from __future__ import annotations

import os
import re
import warnings

__all__ = ["DEFAULT_SMALL_LOOP_BYTES", "ENV_SMALL_LOOPS", "SMALL_LOOP_OPTION", "backend_started",
           "configure_small_loops", "small_loop_flags", "small_loop_threshold"]

SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
ENV_SMALL_LOOPS = "HIPSIM_XLA_SMALL_LOOP_BYTES"
DEFAULT_SMALL_LOOP_BYTES = 100_000
"""[bytes] hoisting threshold hipsim sets: above the plant's sub-step loop and the
kinematics' Newton loops (a few kB each, parameters included), below a closed-loop chunk or
an identification chunk (hundreds of kB and more), whose loops stay as they are."""

_EXTRA = "--xla_backend_extra_options="


def small_loop_flags(flags: str, nbytes: int) -> str:
    """``flags`` (an ``XLA_FLAGS`` value) with the hoisting threshold set to ``nbytes``.

    An existing ``--xla_backend_extra_options=`` list gets the option appended (options
    there are comma-separated ``key=value`` pairs); otherwise the flag is added.
    """
    if not (isinstance(nbytes, int) and nbytes >= 0):
        raise ValueError(f"{SMALL_LOOP_OPTION}: expected an integer >= 0, got {nbytes!r}")
    entry = f"{SMALL_LOOP_OPTION}={nbytes}"
    m = re.search(re.escape(_EXTRA) + r"(\S*)", flags)
    if m is None:
        return f"{flags} {_EXTRA}{entry}".strip()
    value = f"{m.group(1)},{entry}" if m.group(1) else entry
    return flags[:m.start()] + _EXTRA + value + flags[m.end():]


def small_loop_threshold(environ=None) -> int | None:
    """The threshold [bytes] hipsim would set, from ``HIPSIM_XLA_SMALL_LOOP_BYTES``.

    Returns:
        :data:`DEFAULT_SMALL_LOOP_BYTES` when the variable is unset, its integer value, or
        None for ``off``.

    Raises:
        ValueError: the variable is neither an integer >= 0 nor ``off``.
    """
    env = os.environ if environ is None else environ
    raw = env.get(ENV_SMALL_LOOPS)
    if raw is None:
        return DEFAULT_SMALL_LOOP_BYTES
    if raw.strip().lower() == "off":
        return None
    try:
        n = int(raw)
    except ValueError:
        n = -1
    if n < 0:
        raise ValueError(f"{ENV_SMALL_LOOPS}={raw!r}: expected an integer >= 0 (bytes) or "
                         f"'off'")
    return n


def backend_started() -> bool:
    """Whether JAX has already created its backends (then ``XLA_FLAGS`` is read already)."""
    import sys

    xb = sys.modules.get("jax._src.xla_bridge")
    probe = getattr(xb, "backends_are_initialized", None)
    try:
        return bool(probe()) if probe is not None else False
    except Exception:  # a JAX without the probe or with another signature: cannot tell
        return False


def configure_small_loops(environ=None) -> int | None:
    """Set the XLA:CPU small-loop threshold in ``XLA_FLAGS`` unless the user already chose.

    Args:
        environ: the mapping to read and update (default ``os.environ``).

    Returns:
        The threshold written [bytes], or None when nothing was changed (``off``, the option
        already in ``XLA_FLAGS``, or JAX's backend already started, which also warns).

    Raises:
        ValueError: ``HIPSIM_XLA_SMALL_LOOP_BYTES`` is malformed.
    """
    env = os.environ if environ is None else environ
    n = small_loop_threshold(env)
    flags = env.get("XLA_FLAGS", "")
    if n is None or SMALL_LOOP_OPTION in flags:
        return None
    if environ is None and backend_started():
        warnings.warn(
            "hipsim: JAX's backend started before ident/ctrl was imported, so XLA:CPU keeps "
            f"its default {SMALL_LOOP_OPTION} and the closed-loop simulation runs several "
            "times slower (benchmarks/bench_sim.py); import ident (or ctrl) before running "
            "JAX code, or set "
            f"XLA_FLAGS='{_EXTRA}{SMALL_LOOP_OPTION}={n}' before starting Python "
            f"({ENV_SMALL_LOOPS}=off silences this)", RuntimeWarning, stacklevel=3)
        return None
    env["XLA_FLAGS"] = small_loop_flags(flags, n)
    return n
