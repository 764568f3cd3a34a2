"""XLA:CPU options that hipsim sets before JAX starts its CPU client: small loops as one kernel.

XLA:CPU runs a compiled program as a sequence of kernels ("thunks"), one per fused group of
operations, with a fixed cost per kernel. The rig simulation is a long sequential loop
whose body is a few hundred scalar operations (:func:`ctrl.rig.plant.plant_integrate` evaluates
the dynamics 4 to 24 times per 1 ms control period), so that per-kernel cost, not the
arithmetic, would set its speed. XLA:CPU's *small while loop hoisting* compiles a while loop
whose bytes accessed (XLA's cost estimate) stay below ``xla_cpu_small_while_loop_byte_threshold``
as one native function instead. XLA's default threshold, 1024 bytes, is smaller than
the plant's sub-step loop (its operands include the parameter pytree); hipsim raises it to
:data:`DEFAULT_SMALL_LOOP_BYTES`. That makes one closed-loop run about 2.6x faster
(``benchmarks/bench_sim.py`` prints the ratio against a child process with the option off)
and leaves the large chunked loops of identification, whose operands are whole data
chunks, as they were (``benchmarks/bench_identify.py``: the same time either way).

XLA reads ``XLA_FLAGS`` once, when JAX first needs a backend, so this module has no JAX
import and :func:`configure_small_loops` runs when ``ident`` is imported (``ident`` and
``ctrl`` import it before they compute anything). Changing the option changes how XLA
orders a few floating-point operations: results agree to rounding (a closed-loop run's
torques within 5e-13 N m of up to 0.86 N m), not bit for bit, with runs made with another
setting.

Environment:
    ``HIPSIM_XLA_SMALL_LOOP_BYTES``: an integer >= 0, the threshold [bytes] to set (0 turns
    the hoisting off), or ``off`` to leave ``XLA_FLAGS`` untouched (XLA's own default).
    An ``XLA_FLAGS`` that already names the option is always left as it is.
"""

from __future__ import annotations

import os
import re
import warnings

__all__ = ["DEFAULT_SMALL_LOOP_BYTES", "ENV_SMALL_LOOPS", "SMALL_LOOP_OPTION",
           "configure_small_loops", "small_loop_flags", "small_loop_threshold"]

SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
ENV_SMALL_LOOPS = "HIPSIM_XLA_SMALL_LOOP_BYTES"
DEFAULT_SMALL_LOOP_BYTES = 100_000
"""[bytes] hoisting threshold hipsim sets: above the plant's sub-step loop and the
kinematics' Newton loops (a few kB each, parameters included), below a closed-loop chunk or
an identification chunk (hundreds of kB and more). 1e4 to 1e5 measured the same for one
run; 1e6 and above also hoist the chunk loops, which made one run 10-30 % slower."""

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


def _backend_started() -> bool:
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
    if environ is None and _backend_started():
        warnings.warn(
            "hipsim: JAX's backend started before ident/ctrl was imported, so XLA:CPU keeps "
            f"its default {SMALL_LOOP_OPTION} and the closed-loop simulation runs about "
            "2.6x slower; import ident (or ctrl) before running JAX code, or set "
            f"XLA_FLAGS='{_EXTRA}{SMALL_LOOP_OPTION}={n}' before starting Python "
            f"({ENV_SMALL_LOOPS}=off silences this)", RuntimeWarning, stacklevel=3)
        return None
    env["XLA_FLAGS"] = small_loop_flags(flags, n)
    return n
