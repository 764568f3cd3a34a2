"""Batches of closed-loop runs split across the CPU cores.

:func:`batch_map` gives each local device its own slice of a batch under ``shard_map`` (with
one device it is exactly ``vmap``); ``docs/true-rig.md`` says when splitting pays.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

__all__ = ["batch_map"]

def _shard_map(f, mesh, spec):
    """``shard_map`` without the replication check (the closed loop's carries vary per lane)."""
    try:
        from jax import shard_map
    except ImportError:  # JAX < 0.7
        from jax.experimental.shard_map import shard_map

        return shard_map(f, mesh=mesh, in_specs=spec, out_specs=spec, check_rep=False)
    return shard_map(f, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)


def batch_map(fn: Callable, *args, devices=None):
    """``jax.vmap(fn)(*args)`` with the batch split across devices (traceable, jit-able).

    Args:
        fn: function of one batch element of each argument; returns any pytree.
        *args: pytrees whose leaves share the leading (batch) axis B.
        devices: the devices to split over (default: all local devices); with one device,
            or B = 1, this is plain ``vmap``.

    Returns:
        The stacked results, leading axis B, the same values as ``vmap`` (each device runs
        the same per-element arithmetic on its slice; a batch that does not divide evenly
        is padded with copies of its last element, whose results are dropped).
    """
    devs = list(jax.local_devices() if devices is None else devices)
    leaves = jax.tree.leaves(args)
    if not leaves:
        raise ValueError("batch_map: no batched argument")
    b = int(np.shape(leaves[0])[0])
    if len(devs) == 1 or b == 1:
        return jax.vmap(fn)(*args)
    n = min(len(devs), b)
    pad = (-b) % n
    if pad:
        args = jax.tree.map(
            lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)], axis=0), args)
    mesh = Mesh(np.array(devs[:n]), ("batch",))
    spec = PartitionSpec("batch")
    mapped = _shard_map(lambda *a: jax.vmap(fn)(*a), mesh, spec)
    out = mapped(*args)
    return jax.tree.map(lambda x: x[:b], out) if pad else out
