"""Fixed-size chunking of jitted per-sample functions on host arrays.

:func:`map_chunks` feeds a jitted function fixed-size row chunks (the last one padded on the
host), so every N uses one compiled program. See docs/model.md, section "Numerics".
"""

from __future__ import annotations

import jax
import numpy as np

__all__ = ["CHUNK", "map_chunks", "padded_chunks"]

CHUNK = 4096
"""Rows per call: large enough that the per-call dispatch stays small against the work of
one chunk of the kinematics or the regressor."""


def padded_chunks(arrays, chunk: int = CHUNK):
    """Yield ``(s0, m, parts)`` over rows ``s0 .. s0 + m`` of the (N, ...) ``arrays``.

    Every ``parts`` has exactly ``chunk`` rows: the last chunk is padded on the host by
    repeating its final row (no device op of a new shape); the caller keeps the first ``m``
    rows of each result (or weights the padded ones by zero).
    """
    n = int(arrays[0].shape[0])
    for s0 in range(0, n, chunk):
        parts = [a[s0:s0 + chunk] for a in arrays]
        m = int(parts[0].shape[0])
        if m < chunk:
            parts = [np.concatenate([a, np.repeat(a[-1:], chunk - m, axis=0)]) for a in parts]
        yield s0, m, parts


def map_chunks(fn, *arrays, chunk: int = CHUNK):
    """``fn(*arrays)`` computed ``chunk`` rows at a time; per-sample outputs along axis 0.

    Args:
        fn: jitted function of (chunk, ...) arrays whose every output leaf has the chunk's
            rows along axis 0.
        *arrays: (N, ...) arrays, N >= 1.
        chunk: rows per call.

    Returns:
        ``fn``'s output pytree with NumPy leaves of N rows (the padded rows dropped, dtypes
        kept).

    Raises:
        ValueError: no samples.
    """
    arrays = [np.asarray(a) for a in arrays]
    n = int(arrays[0].shape[0])
    if n == 0:
        raise ValueError("map_chunks: no samples")
    outs, treedef = None, None
    for s0, m, part in padded_chunks(arrays, chunk):
        leaves, treedef = jax.tree_util.tree_flatten(jax.device_get(fn(*part)))
        if outs is None:
            outs = [np.empty((n,) + v.shape[1:], dtype=v.dtype) for v in leaves]
        for o, v in zip(outs, leaves, strict=True):
            o[s0:s0 + m] = v[:m]
    return jax.tree_util.tree_unflatten(treedef, outs)
