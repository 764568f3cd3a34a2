"""Host arrays onto the device without a compiled program.

``jnp.asarray`` of a numpy array compiles a small XLA program per shape and dtype (JAX's
``stage``): a cold ``hipsim identify`` compiled 24 of them (about 25 ms each with their
lowering and cache entries, 2026-12-24), and a warm one loaded them from the cache.
``jax.device_put`` copies the bytes instead: the same values, dtype (float64 stays float64:
hipsim runs with x64), weak type (none) and placement (the default device, uncommitted).
"""

from __future__ import annotations

import jax
import numpy as np

__all__ = ["to_device"]


def to_device(x, dtype=None) -> jax.Array:
    """``x`` (a numpy array or anything ``np.asarray`` takes; a JAX array is returned as it
    is when no ``dtype`` is asked for) as a JAX array on the default device, optionally cast
    on the host to ``dtype`` first. For host data only: Python scalars keep their weak type
    through ``jnp.asarray``, which this does not give."""
    if isinstance(x, jax.Array) and dtype is None:
        return x
    return jax.device_put(np.asarray(x) if dtype is None else np.asarray(x, dtype=dtype))
