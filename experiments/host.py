"""How many CPU devices XLA shows: one per core, so batches of runs use every core.

Kept free of JAX imports: :func:`configure_host_devices` must run before JAX starts its CPU
client (``XLA_FLAGS`` is read once, then). ``benchmarks/bench_sim.py`` calls it first thing;
:func:`ctrl.parallel.batch_map` then splits batches across the devices (see there for why
the ``hipsim`` commands do not).
"""

from __future__ import annotations

import os

__all__ = ["ENV_DEVICES", "host_devices_flag", "configure_host_devices"]

ENV_DEVICES = "HIPSIM_HOST_DEVICES"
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
