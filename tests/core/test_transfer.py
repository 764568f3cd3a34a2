"""``ident.core.transfer.to_device``: host arrays onto the device without compiling a
program (``jnp.asarray`` compiles one per shape and dtype), with the same values and type."""

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.transfer import to_device

_COMPILES: list[float] = []
_ON = [False]


def _count(event, duration, **_kw):
    if _ON[0] and event == "/jax/core/compile/backend_compile_duration":
        _COMPILES.append(duration)


jax.monitoring.register_event_duration_secs_listener(_count)


def test_same_array_as_asarray_without_a_compile():
    rng = np.random.default_rng(7)
    host = [rng.normal(size=(13, 7)), rng.integers(0, 9, size=(5,)), np.array([True, False]),
            rng.normal(size=(4, 6))[:, ::2]]  # a strided view too
    _ON[0] = True
    try:
        got = [to_device(h) for h in host]
        cast = to_device(host[1], np.float64)
    finally:
        _ON[0] = False
    assert _COMPILES == []  # jnp.asarray compiles a 'stage' program for each new shape
    for g, h in zip(got, host, strict=True):
        want = jnp.asarray(h)
        assert jax.typeof(g) == jax.typeof(want) and g.committed == want.committed
        assert np.array_equal(np.asarray(g), h)
    assert cast.dtype == jnp.float64 and np.array_equal(np.asarray(cast), host[1])
    x = jnp.arange(3.0)
    assert to_device(x) is x  # a JAX array stays as it is
